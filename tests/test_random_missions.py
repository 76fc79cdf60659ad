"""Generated missions fly end to end: `skynet mission random` then `skynet loopback`.

Three fixed seeds (short legs, so the three flights take about a minute each
at --speedup 2 on this 2-core machine), chosen to cover an alignment IWP
through a narrow pier gap with surfaces and given take-off positions, a
shrink IWP from the default take-off row, and a wide gap the triangle passes
whole with surfaces. Each flight is judged on the SITLs' ground truth (the
summary's truth-based figures): completed, no separation below 2 r_Q, no
clearance breach, every captured photo received; no photos is no failure
when the mission has no surfaces to photograph.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

from skynet.mission import load_mission

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
#: (seed, UAVs): the pairs bench/missions.py flies for these seeds (K cycles 2, 3, 4).
CASES = [(1, 2), (7, 2), (11, 3)]
#: Seconds one flight may take: about 60 s measured at --speedup 2 (start-up ~15 s, take-off,
#: transfer, ~20 s of formation flight, landing); four times that for a loaded machine.
FLIGHT_TIMEOUT_S = 240


@pytest.mark.parametrize("seed,k", CASES)
def test_generated_mission_flies(seed, k, tmp_path):
    mission = tmp_path / f"random-{seed}-k{k}.toml"
    gen = subprocess.run([sys.executable, "-m", "skynet", "mission", "random", "--seed", str(seed), "--uavs", str(k),
                          "--out", str(mission)], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert gen.returncode == 0, gen.stderr
    m = load_mission(mission)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "skynet", "loopback", str(mission), "--speedup", "2", "--json",
                           "--no-report", "--out", str(out), "--timeout", str(FLIGHT_TIMEOUT_S - 30)],
                          capture_output=True, text=True, cwd=ROOT, timeout=FLIGHT_TIMEOUT_S)
    assert proc.stdout.strip(), proc.stderr[-3000:]
    s = json.loads(proc.stdout.strip().splitlines()[-1])
    assert s["completed"], proc.stderr[-3000:]
    assert s["uavs"] == k
    assert s["separation_source"] == "simulation truth"
    # 6.1: two hulls of radius r_Q touch at 2 r_Q
    assert s["min_separation_m"] >= 2 * m.formation.uav_radius, s
    # the summary's clearance is hull (r_Q) to cylinder on the truth: below 0 is a collision
    assert s["min_obstacle_clearance_m"] >= 0.0, s
    assert s["photos_received"] == s["photos_captured"], s
    if m.inspection is None:
        assert s["photos_captured"] == 0          # nothing to photograph: no trigger planned
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert all(code == 0 for code in s["exit_codes"].values()), s["exit_codes"]
