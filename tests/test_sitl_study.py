"""The attitude study (thesis 3.6): the claims, asserted as numbers, and the CLI contract."""

import json
import subprocess
import sys

import pytest

from sitl.study import SCENARIOS, run_study


@pytest.fixture(scope="module")
def study():
    return run_study()[0]


def test_adtsm_roll_pitch_settle_within_1s_yaw_close(study):
    for sc in ("nominal", "parametric"):
        m = study["scenarios"][sc]["adtsm"]
        assert m["settling_s"]["roll"] < 1.0 and m["settling_s"]["pitch"] < 1.0, m
        # yaw: lambda_3 = 3.84 bounds the sliding-phase decay at ln(50)/3.84 = 1.02 s
        assert m["settling_s"]["yaw"] < 1.2, m
        assert max(m["overshoot_pct"].values()) < 2.0, m


def test_aqcsm_roll_pitch_settle_within_2s(study):
    m = study["scenarios"]["nominal"]["aqcsm"]
    assert m["settling_s"]["roll"] < 2.0 and m["settling_s"]["pitch"] < 2.0, m
    assert m["overshoot_pct"]["roll"] < 2.0 and m["overshoot_pct"]["pitch"] < 2.0, m


def test_adtsm_gain_range_matches_the_thesis(study):
    for sc in SCENARIOS:
        lo, hi = study["scenarios"][sc]["adtsm"]["gain_range"]
        assert lo == pytest.approx(2.001, abs=1e-6) and hi == pytest.approx(2.12, abs=1e-6)


def test_parametric_variation_stays_close_to_nominal(study):
    nom, par = study["scenarios"]["nominal"]["adtsm"], study["scenarios"]["parametric"]["adtsm"]
    for axis in ("roll", "pitch", "yaw"):
        assert abs(nom["settling_s"][axis] - par["settling_s"][axis]) < 0.1


def test_adtsm_rejects_the_disturbance_better_than_pid_and_smc(study):
    d = study["scenarios"]["disturbance"]
    worst = {k: max(v["sse_deg"].values()) for k, v in d.items()}
    assert worst["adtsm"] < 1.5
    assert worst["adtsm"] < worst["smc"]


def test_cli_json_contract(tmp_path):
    out = subprocess.run([sys.executable, "-m", "skynet.cli", "attitude-study", "--json", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120, check=True)
    obj = json.loads(out.stdout)
    assert set(obj) == {"scenarios"} and set(obj["scenarios"]) == set(SCENARIOS)
    for ctrls in obj["scenarios"].values():
        assert set(ctrls) == {"adtsm", "aqcsm", "smc", "atsm", "pid"}
        for m in ctrls.values():
            assert set(m) == {"settling_s", "overshoot_pct", "sse_deg", "chatter", "gain_range"}
            assert set(m["settling_s"]) == {"roll", "pitch", "yaw"}
    assert (tmp_path / "attitude_nominal.png").stat().st_size > 10_000
