"""Mission files (skynet/mission.py) and ``skynet plan`` (rcu/planning/cli.py)."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

from skynet.mission import MissionError, load_mission
from skynet.cli import main

MISSIONS = pathlib.Path(__file__).resolve().parents[1] / "deploy" / "missions"
CH6 = MISSIONS / "bridge-ch6.toml"

JSON_FIELDS = {"algorithm", "seed", "cost", "initial_cost", "iterations_to_converge", "evaluations", "elapsed_s",
               "length_m", "violation", "altitude_cost", "feasible", "worst_violation", "centroid_path",
               "uav_paths", "iwps"}

GOOD = """
[site]
name = "yard"
origin = [-33.87, 151.19, 20.0]
bounds_min = [0.0, 0.0, 0.0]
bounds_max = [60.0, 60.0, 30.0]
[mission]
start = [10.0, 10.0, 10.0]
target = [50.0, 50.0, 12.0]
altitude = [5.0, 15.0]
ground_speed_mps = 2.0
[[obstacle]]
name = "mast"
center = [30.0, 30.0]
radius = 2.0
height = 25.0
[formation]
offsets = [[0.0, 1.5, 0.0], [-1.5, -1.0, 0.0], [1.5, -1.0, 0.0]]
uav_radius = 0.4
comm_range = 30.0
[planner]
algorithm = "theta-pso"
particles = 20
waypoints = 3
iterations = 20
seed = 3
"""


def _write(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_missions_load():
    for f in ("bridge-ch5.toml", "bridge-ch6.toml"):
        m = load_mission(MISSIONS / f)
        assert len(m.formation.offsets) == 3 and m.site.origin[0] < 0
    m5 = load_mission(MISSIONS / "bridge-ch5.toml")
    assert len(m5.obstacles) == 10 and m5.bounds[1].tolist() == [101.0, 141.0, 40.0]
    assert m5.leg.start == (40.0, 8.0, 30.0) and m5.leg.target == (64.0, 108.0, 34.0)
    m6 = load_mission(CH6)
    assert [o.name for o in m6.obstacles] == [str(i) for i in range(1, 13)]
    assert m6.leg.altitude == (7.0, 15.0) and m6.inspection.standoff == (1.0, 5.0)
    assert (m6.planner.particles, m6.planner.waypoints, m6.planner.iterations) == (100, 7, 150)


BAD = [
    ("missing key", GOOD.replace("ground_speed_mps = 2.0\n", ""), "mission.ground_speed_mps", "missing"),
    ("malformed", GOOD.replace("[formation]", "[formation"), "", "TOML"),
    ("wrong type", GOOD.replace("radius = 2.0", 'radius = "big"'), "obstacle[0].radius", "number"),
    ("unknown key", GOOD.replace("seed = 3", "seed = 3\nsped = 4"), "planner.sped", "unknown"),
    ("start in obstacle", GOOD.replace("start = [10.0, 10.0, 10.0]", "start = [30.5, 30.0, 10.0]"),
     "mission.start", "inside obstacle 'mast'"),
    ("target out of bounds", GOOD.replace("target = [50.0, 50.0, 12.0]", "target = [70.0, 50.0, 12.0]"),
     "mission.target", "out of bounds"),
    ("members overlap", GOOD.replace("[-1.5, -1.0, 0.0], [1.5", "[0.2, 1.5, 0.0], [1.5"),
     "formation.offsets", "impossible formation"),
    ("beyond comm range", GOOD.replace("comm_range = 30.0", "comm_range = 2.0"),
     "formation.offsets", "comm_range"),
    ("bad algorithm", GOOD.replace('algorithm = "theta-pso"', 'algorithm = "simplex"'),
     "planner.algorithm", "unknown algorithm"),
]


@pytest.mark.parametrize("label,text,key,problem", BAD, ids=[b[0] for b in BAD])
def test_bad_mission_files_exit_2_naming_file_key_problem(tmp_path, capsys, label, text, key, problem):
    path = _write(tmp_path, text)
    with pytest.raises(MissionError) as exc:
        load_mission(path)
    assert exc.value.key == key and isinstance(exc.value, ValueError)
    rc = main(["plan", str(path), "--out", str(tmp_path / "out"), "--json"])
    err = capsys.readouterr()
    assert rc == 2
    assert err.out == ""
    assert str(path) in err.err and key in err.err and problem in err.err


def test_missing_file_and_bad_override_exit_2(tmp_path, capsys):
    assert main(["plan", str(tmp_path / "nope.toml")]) == 2
    assert "file not found" in capsys.readouterr().err
    path = _write(tmp_path, GOOD)
    assert main(["plan", str(path), "--particles", "1", "--json"]) == 2
    assert "planner.particles" in capsys.readouterr().err


def test_json_output_and_files(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["plan", str(CH6), "--iterations", "40", "--seed", "1", "--out", str(out), "--json"])
    cap = capsys.readouterr()
    doc = json.loads(cap.out)                     # exactly one JSON object on stdout
    assert set(doc) == JSON_FIELDS
    # bridge-ch6 with seed 1 and 40 iterations plans a feasible path (the shipped mission flies it)
    assert rc == 0 and doc["feasible"] is True and doc["worst_violation"] is None
    assert doc["algorithm"] == "theta-pso" and doc["seed"] == 1 and doc["evaluations"] == 100 * 41
    assert doc["centroid_path"][0] == [46.4, 44.0, 10.0]
    assert set(doc["uav_paths"]) == {"1", "2", "3"}
    for rows in doc["uav_paths"].values():
        assert all(len(r) == 4 for r in rows)
        d = [sum((a - b) ** 2 for a, b in zip(r1[1:], r0[1:])) ** 0.5 for r0, r1 in zip(rows, rows[1:])]
        assert max(d) <= 0.5
    assert all(set(i) == {"position", "shape"} for i in doc["iwps"])
    assert "%|" not in cap.err                    # no progress bar with --json
    for name in ("plan.json", "uav1.waypoints", "uav2.waypoints", "uav3.waypoints",
                 "top.png", "3d.png", "convergence.png"):
        assert (out / name).stat().st_size > 0
    wpl = (out / "uav1.waypoints").read_text().splitlines()
    assert wpl[0] == "QGC WPL 110"
    cols = wpl[4].split("\t")
    assert len(cols) == 12 and cols[3] == "16"
    assert -33.88 < float(cols[8]) < -33.87 and 151.19 < float(cols[9]) < 151.20


def test_infeasible_plan_exits_3_and_still_prints(tmp_path, capsys):
    # Three tall cylinders close the whole site between start and target: no path avoids them.
    text = GOOD.replace("start = [10.0, 10.0, 10.0]", "start = [5.0, 5.0, 10.0]") \
               .replace("target = [50.0, 50.0, 12.0]", "target = [55.0, 55.0, 12.0]") \
               .replace("radius = 2.0\nheight = 25.0", "radius = 12.0\nheight = 29.0")
    text += ('\n[[obstacle]]\nname = "w2"\ncenter = [12.0, 48.0]\nradius = 14.0\nheight = 29.0\n'
             '\n[[obstacle]]\nname = "w3"\ncenter = [48.0, 12.0]\nradius = 14.0\nheight = 29.0\n')
    path = _write(tmp_path, text)
    rc = main(["plan", str(path), "--out", str(tmp_path / "o"), "--json", "--no-plots"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 3
    assert doc["feasible"] is False and doc["worst_violation"]["check"] == "obstacle"
    assert doc["worst_violation"]["amount_m"] < 0
    assert not (tmp_path / "o" / "top.png").exists() and (tmp_path / "o" / "plan.json").exists()


def test_human_output_with_progress_bar_in_a_real_process(tmp_path):
    path = _write(tmp_path, GOOD)
    r = subprocess.run([sys.executable, "-m", "skynet.cli", "plan", str(path), "--out", str(tmp_path / "o"),
                        "--no-plots"], capture_output=True, text=True, timeout=120)
    # GOOD's one mast leaves the yard open: the plan is feasible, exit 0 (the infeasible exit 3 is above)
    assert r.returncode == 0, r.stderr
    assert "theta-pso seed 3" in r.stdout and "written to" in r.stdout
    assert "it/s" in r.stderr or "%" in r.stderr        # tqdm on stderr
