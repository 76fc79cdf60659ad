"""`skynet loopback --autopilot-flavour px4` flies the bridge mission with PX4-dialect SITLs.

Three `skynet sitl --autopilot px4` (PX4 modes, OFFBOARD rules, PX4 parameter names, UDP toward the
agent as on PX4 SITL's onboard link) and three agents on the MAVSDK backend: the mission completes,
every photo reaches the RCU (our SITL's camera answers MAV_CMD_IMAGE_START_CAPTURE), and the vehicles
never came closer than 2 r_Q on the simulation's ground truth.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

from loopback.configs import external_autopilot_url

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_autopilot_url_template():
    # the default: ArduPilot SITL instance I on TCP 5760 + 10 I, as before the flag existed
    assert external_autopilot_url(2) == "tcp:127.0.0.1:5770"
    assert external_autopilot_url(3, "udpin://0.0.0.0:{port}", 14540, 1) == "udpin://0.0.0.0:14542"
    assert external_autopilot_url(1, "tcp:10.0.0.{i}:5760") == "tcp:10.0.0.0:5760"
    with pytest.raises(ValueError, match="autopilot-url"):
        external_autopilot_url(1, "tcp:{host}:{port}")


@pytest.mark.slow
@pytest.mark.timeout(900)


def test_px4_loopback_mission(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "skynet", "loopback", str(ROOT / "deploy/missions/bridge-ch6.toml"),
                           "--speedup", "2", "--autopilot-flavour", "px4", "--out", str(out), "--json",
                           "--no-report"], capture_output=True, text=True, timeout=840)
    assert proc.stdout.strip(), proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["completed"], proc.stderr[-3000:]
    assert summary["uavs"] == 3
    assert summary["separation_source"] == "simulation truth"
    assert summary["min_separation_m"] >= 2 * summary["r_q_m"]
    assert summary["photos_captured"] > 0
    assert summary["photos_received"] == summary["photos_captured"]
    assert proc.returncode == 0, proc.stderr[-3000:]
    # the agents flew through MAVSDK over UDP, and every one of them entered OFFBOARD
    for uid in (1, 2, 3):
        cfg = (out / "config" / f"agent-uav{uid}.toml").read_text()
        assert 'backend = "mavsdk"' in cfg and "udpin://" in cfg
        assert "OFFBOARD entered" in (out / "logs" / f"agent-uav{uid}.stderr").read_text()
