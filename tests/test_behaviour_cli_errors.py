"""Bad input to the process commands: exit 2 (the CLI's "bad input" code), and a message that
names the file and the key, before anything starts (each is a real `python -m skynet` process)."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent
SOLO = ROOT / "data" / "mission-solo.toml"
AGENT = 'uav_id = 1\nsite = "solo"\nmission = "solo-backends"\n[autopilot]\nurl = "tcp:127.0.0.1:1"\n'


def skynet(*argv: str | pathlib.Path, cwd: pathlib.Path) -> subprocess.CompletedProcess:
    # 60 s: a Python start-up and a config load; nothing here connects or plans
    return subprocess.run([sys.executable, "-m", "skynet", *map(str, argv)], capture_output=True, text=True,
                          timeout=60, cwd=cwd)


def assert_bad_input(r: subprocess.CompletedProcess, *named: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    for text in named:
        assert text in r.stderr, (text, r.stderr)


@pytest.fixture(scope="module")
def solo_plan(tmp_path_factory) -> pathlib.Path:
    from rcu.planning.pipeline import plan_mission
    from skynet.mission import load_mission

    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(plan_mission(load_mission(SOLO)).to_json())
    return path


AGENT_CASES = [
    ("bad value", AGENT + '[failsafe]\nafter_hold = "fly-home"\n', "failsafe.after_hold"),
    ("unknown key", AGENT + "[flight]\nspeed = 3\n", "flight.speed"),
    ("malformed", AGENT + "[mesh\n", "not valid TOML"),
]


@pytest.mark.parametrize("label,text,key", AGENT_CASES, ids=[c[0] for c in AGENT_CASES])
def test_agent_bad_config_exits_2_naming_file_and_key(tmp_path, label, text, key):
    cfg = tmp_path / "uav1.toml"
    cfg.write_text(text)
    assert_bad_input(skynet("agent", "--config", cfg, cwd=tmp_path), str(cfg.name), key)


def test_agent_missing_config_exits_2(tmp_path):
    assert_bad_input(skynet("agent", "--config", tmp_path / "none.toml", cwd=tmp_path), "none.toml", "not found")


def test_agent_bad_plan_file_exits_2_naming_it(tmp_path, solo_plan):
    cfg = tmp_path / "uav1.toml"
    for name, content in (("junk.json", '{"nope": 1}'), ("cut.json", solo_plan.read_text()[:200])):
        plan = tmp_path / name
        plan.write_text(content)
        cfg.write_text(f'plan_file = "{plan}"\n' + AGENT)
        assert_bad_input(skynet("agent", "--config", cfg, cwd=tmp_path), name, "plan_file")
    # a missing plan, and one with no UAV of this id: --plan overrides the config's
    assert_bad_input(skynet("agent", "--config", cfg, "--plan", tmp_path / "gone.json", cwd=tmp_path),
                     "gone.json", "plan_file", "not found")
    doc = json.loads(solo_plan.read_text())
    doc["uavs"][0]["id"] = 7
    other = tmp_path / "uav7-only.json"
    other.write_text(json.dumps(doc))
    assert_bad_input(skynet("agent", "--config", cfg, "--plan", other, cwd=tmp_path), "uav7-only.json",
                     "plan_file", "no UAV 1")


def test_loopback_bad_mission_exits_2_naming_the_file(tmp_path):
    assert_bad_input(skynet("loopback", tmp_path / "none.toml", "--out", tmp_path / "r1", cwd=tmp_path),
                     "none.toml", "not found")
    bad = tmp_path / "bad.toml"
    bad.write_text(SOLO.read_text().replace("ground_speed_mps = 2.0", 'ground_speed_mps = "fast"'))
    assert_bad_input(skynet("loopback", bad, "--out", tmp_path / "r2", cwd=tmp_path), "bad.toml",
                     "mission.ground_speed_mps")
    assert not (tmp_path / "r2" / "summary.json").exists()   # nothing was started


def test_gateway_and_rcu_bad_config_exit_2_naming_file_and_key(tmp_path):
    gw = tmp_path / "site.toml"
    gw.write_text('site = "s"\n[linkmon]\nrate_hz = -1\n')
    assert_bad_input(skynet("gateway", "--config", gw, cwd=tmp_path), "site.toml", "rate_hz")
    gw.write_text('site = "s"\n[mesh]\nlisten = ["tcp/127.0.0.1:7447"]\nbogus = 1\n')
    assert_bad_input(skynet("gateway", "--config", gw, cwd=tmp_path), "site.toml", "bogus")
    rcu = tmp_path / "rcu.toml"
    rcu.write_text('site = "s"\nbogus = 1\n')
    assert_bad_input(skynet("rcu", "--config", rcu, cwd=tmp_path), "rcu.toml", "bogus", "unknown key")
