"""The default take-off layout of a mission without [formation] takeoff (skynet/takeoff_layout.py)."""

from __future__ import annotations

import itertools
import pathlib
import re

import numpy as np
import pytest

from rcu.planning.pipeline import plan_mission
from skynet.mission import MissionError, load_mission
from skynet.takeoff_layout import TAKEOFF_MARGIN_M, default_takeoffs, row_spacing_m

ROOT = pathlib.Path(__file__).resolve().parents[1]
CH6 = ROOT / "deploy" / "missions" / "bridge-ch6.toml"


def without_takeoff(tmp: pathlib.Path) -> pathlib.Path:
    text = re.sub(r"^takeoff\s*=\s*\[\[.*?\]\]\s*$", "", CH6.read_text(), flags=re.M | re.S)
    assert "takeoff =" not in text
    path = tmp / "no-takeoff.toml"
    path.write_text(text)
    return path


def test_a_mission_without_takeoffs_gets_a_valid_row_and_flies_a_plan(tmp_path):
    m = load_mission(without_takeoff(tmp_path))
    tk = m.takeoff
    n, r_q = len(m.formation.offsets), m.formation.uav_radius
    assert tk.shape == (n, 3) and np.all(tk[:, 2] == 0.0)
    # eq. 6.1 on the ground: neighbours 2 r_Q apart plus the take-off margin
    assert min(np.linalg.norm(a - b) for a, b in itertools.combinations(tk, 2)) >= 2 * r_q + TAKEOFF_MARGIN_M - 1e-9
    lo, hi = m.bounds
    assert np.all(tk[:, :2] >= lo[:2]) and np.all(tk[:, :2] <= hi[:2])
    for o in m.obstacles:
        d = np.linalg.norm(tk[:, :2] - np.asarray(o.center), axis=1)
        assert np.all(d >= o.radius + r_q + TAKEOFF_MARGIN_M - 1e-9), o.name
    plan = plan_mission(m.replace_planner(particles=20, iterations=20))
    for uid in plan.uav_ids:
        u = plan.uav(uid)
        assert u.takeoff is not None and len(u.transfer) > 0      # each UAV takes off and transfers


def test_the_row_moves_away_from_an_obstacle_behind_the_start():
    start, target = np.array([0.0, 0.0, 5.0]), np.array([0.0, 50.0, 5.0])
    lo, hi = np.array([-50.0, -50.0, 0.0]), np.array([50.0, 60.0, 20.0])
    free = default_takeoffs(start, target, 3, 0.5, lo, hi, np.zeros((0, 2)), np.zeros(0))
    assert free is not None and np.allclose(free[:, 1], -6.0)      # 6 m behind, across the heading
    blocked = default_takeoffs(start, target, 3, 0.5, lo, hi, np.array([[0.0, -6.0]]), np.array([3.0]))
    assert blocked is not None and not np.allclose(blocked[:, 1], -6.0)
    assert np.allclose(np.diff(np.sort(blocked[:, 0])), row_spacing_m(0.5))


def test_no_room_is_refused_at_load_naming_the_key(tmp_path):
    text = without_takeoff(tmp_path).read_text()
    # a corridor 5 m wide along the leg: a row of three 3 m apart (6 m) fits nowhere across it
    text = re.sub(r"bounds_min\s*=\s*\[[^\]]*\]", "bounds_min = [44.0, 0.0, 0.0]", text, count=1)
    text = re.sub(r"bounds_max\s*=\s*\[[^\]]*\]", "bounds_max = [49.0, 141.0, 20.0]", text, count=1)
    bad = tmp_path / "cramped.toml"
    bad.write_text(text)
    with pytest.raises(MissionError, match="formation.takeoff"):
        load_mission(bad)
