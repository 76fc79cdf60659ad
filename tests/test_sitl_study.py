"""The attitude study (thesis 3.6): the claims, asserted as numbers, and the CLI contract."""

import json
import math
import subprocess
import sys

import pytest

from sitl.study import SCENARIOS, run_study


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """One run of `skynet attitude-study --json` (the contract), shared by every test here."""
    out_dir = tmp_path_factory.mktemp("study")
    out = subprocess.run([sys.executable, "-m", "skynet.cli", "attitude-study", "--json", "--out", str(out_dir)],
                         capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout), out_dir


@pytest.fixture(scope="module")
def study(cli_run):
    """The JSON result with never-settled (null) settling times read as infinity."""
    obj = json.loads(json.dumps(cli_run[0]))
    for ctrls in obj["scenarios"].values():
        for m in ctrls.values():
            m["settling_s"] = {k: (math.inf if v is None else v) for k, v in m["settling_s"].items()}
    return obj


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
    assert worst["adtsm"] < worst["smc"] and worst["adtsm"] < worst["pid"]


def test_cli_json_contract(cli_run):
    obj, out_dir = cli_run
    assert set(obj) == {"scenarios"} and set(obj["scenarios"]) == set(SCENARIOS)
    for ctrls in obj["scenarios"].values():
        assert set(ctrls) == {"adtsm", "aqcsm", "smc", "atsm", "pid"}
        for m in ctrls.values():
            assert set(m) == {"settling_s", "overshoot_pct", "sse_deg", "chatter", "gain_range"}
            assert set(m["settling_s"]) == {"roll", "pitch", "yaw"}
    for name in ("attitude_nominal", "attitude_disturbance", "attitude_parametric", "torque_nominal",
                 "adaptive_gains"):
        assert (out_dir / f"{name}.png").stat().st_size > 10_000


def test_in_process_study_matches_the_cli_for_one_case(study):
    ours = run_study(controllers=("adtsm",), scenarios=("nominal",))[0]["scenarios"]["nominal"]["adtsm"]
    assert ours["settling_s"] == pytest.approx(study["scenarios"]["nominal"]["adtsm"]["settling_s"])
