"""The shipped agent config loads; mistakes name the key."""

import pathlib
import shutil
import subprocess
import sys

import pytest

from agent import config
from skynet.config import ConfigError

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_example_config_loads():
    cfg = config.load(ROOT / "deploy/etc/agent-uav1.toml")
    assert cfg.uav_id == 1 and cfg.autopilot.url.startswith("tcp:")
    assert cfg.failsafe.after_hold is config.AfterHold.CONTINUE


def test_bad_values_are_named(tmp_path):
    p = tmp_path / "a.toml"
    p.write_text('uav_id = 1\nsite = "b"\nmission = "m"\n[autopilot]\nbackend = "dji"\n')
    with pytest.raises(ConfigError, match=r"autopilot.backend.*'pymavlink', 'mavsdk'"):
        config.load(p)
    p.write_text('uav_id = 0\nsite = "b"\nmission = "m"\n')
    with pytest.raises(ConfigError, match="uav_id 0"):
        config.load(p)
    p.write_text('uav_id = 1\nsite = "b"\nmission = "m"\n[mesh]\nlisten = ["127.0.0.1:7447"]\n')
    with pytest.raises(ConfigError, match="mesh"):
        config.load(p)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not found")
def test_agent_unit_verifies(tmp_path):
    unit = (ROOT / "deploy" / "systemd" / "skynet-agent@.service").read_text()
    assert "Type=notify" in unit and "WatchdogSec=" in unit and "Restart=on-failure" in unit
    exe = pathlib.Path(sys.executable).parent / "skynet"
    if not exe.exists():
        pytest.skip(f"{exe} not installed")
    copy = tmp_path / "skynet-agent@1.service"
    copy.write_text(unit.replace("/opt/skynet/.venv/bin/skynet", str(exe)))
    r = subprocess.run(["systemd-analyze", "verify", str(copy)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
