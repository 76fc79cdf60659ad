"""The independent feasibility check (rcu/planning/feasibility.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rcu.planning.feasibility import PROGRESS_TOL_M, check, doubles_back
from skynet.mission import parse_mission

BASE = {
    "site": {"name": "t", "origin": [-33.87, 151.19, 20.0], "bounds_min": [0.0, 0.0, 0.0],
             "bounds_max": [100.0, 100.0, 30.0]},
    "mission": {"start": [10.0, 10.0, 10.0], "target": [90.0, 10.0, 10.0], "altitude": [5.0, 15.0],
                "ground_speed_mps": 2.0},
    "obstacle": [{"name": "pier", "center": [50.0, 30.0], "radius": 2.0, "height": 20.0}],
    "formation": {"offsets": [[0.0, 1.5, 0.0], [0.0, -1.5, 0.0]], "uav_radius": 0.5, "comm_range": 20.0},
    "planner": {"algorithm": "theta-pso", "particles": 10, "waypoints": 2, "iterations": 5, "seed": 1},
}


def _line(a, b, n=401):
    return np.linspace(np.asarray(a, float), np.asarray(b, float), n)


@pytest.fixture
def m():
    return parse_mission(BASE)


def test_clear_paths_are_feasible(m):
    t = np.linspace(0, 40, 401)
    f = check(m, t, {1: _line([10, 11.5, 10], [90, 11.5, 10]), 2: _line([10, 8.5, 10], [90, 8.5, 10])})
    assert f.feasible and f.worst is None
    assert f.margins["separation"] == pytest.approx(3.0 - 1.0)
    assert f.margins["comm_range"] == pytest.approx(20.0 - 3.0)
    assert f.margins["obstacle"] > 10


def test_catches_a_deliberately_colliding_path(m):
    t = np.linspace(0, 40, 401)
    p1 = _line([10, 30, 10], [90, 30, 10])                   # straight through the pier's axis
    p2 = p1 + [0, -3.0, 0]
    f = check(m, t, {1: p1, 2: p2})
    assert not f.feasible
    assert f.worst.check == "obstacle" and f.worst.uavs == (1,)
    assert f.worst.amount_m == pytest.approx(-(2.0 + 0.5), abs=0.05)   # 2 m inside + r_Q
    assert f.worst.t_s == pytest.approx(20.0, abs=0.2)
    assert "pier" in f.worst.detail


def test_grazing_between_samples_is_caught(m):
    # Two samples straddle the pier: only the midpoint between them is close.
    t = np.array([0.0, 1.0])
    f = check(m, t, {1: np.array([[48.0, 27.8, 10.0], [52.0, 27.8, 10.0]]),
                     2: np.array([[48.0, 24.0, 10.0], [52.0, 24.0, 10.0]])})
    assert not f.feasible and f.worst.check == "obstacle"
    assert f.worst.amount_m == pytest.approx(2.2 - 2.0 - 0.5)


def test_passing_over_the_top_is_clear_only_with_r_q(m):
    t = np.linspace(0, 1, 401)
    low = check(m, t, {1: _line([45, 30, 20.3], [55, 30, 20.3]), 2: _line([45, 26, 20.3], [55, 26, 20.3])})
    assert not low.feasible and low.margins["obstacle"] == pytest.approx(-0.2, abs=1e-9)
    high = check(m, t, {1: _line([45, 30, 20.6], [55, 30, 20.6]), 2: _line([45, 26, 20.6], [55, 26, 20.6])})
    assert high.margins["obstacle"] == pytest.approx(0.1, abs=1e-9)


def test_separation_comm_range_bounds_altitude(m):
    t = np.linspace(0, 10, 401)
    a = _line([10, 10, 10], [20, 10, 10])
    close = check(m, t, {1: a, 2: a + [0.6, 0, 0]})
    assert close.worst.check == "separation" and close.worst.amount_m == pytest.approx(-0.4)
    far = check(m, t, {1: a, 2: a + [0, 25.0, 0]})
    assert far.worst.check == "comm_range" and far.worst.amount_m == pytest.approx(-5.0)
    # (flown towards the target: flying away from it would also breach "progress")
    out = check(m, t, {1: _line([-2, 10, 10], [1, 10, 10]), 2: _line([1, 10, 10], [4, 10, 10])})
    assert out.worst.check == "bounds" and out.worst.amount_m == pytest.approx(-2.0)
    high = check(m, t, {1: a + [0, 1.5, 8.0], 2: a + [0, -1.5, 8.0]})
    assert high.worst.check == "altitude" and high.worst.amount_m == pytest.approx(-3.0)


def test_mismatched_samples_raise(m):
    with pytest.raises(ValueError):
        check(m, np.linspace(0, 1, 5), {1: np.zeros((4, 3)), 2: np.zeros((5, 3))})


def _pair(centroid):
    """The two UAVs of BASE (offsets +-1.5 m in y) around a centroid path (T, 3)."""
    return {1: centroid + [0.0, 1.5, 0.0], 2: centroid - [0.0, 1.5, 0.0]}


def test_overshooting_the_target_and_returning_is_flagged(m):
    # Start (10, 10) -> target (90, 10): fly 8 m past the target's projection and back to it.
    c = np.vstack([_line([10, 10, 10], [98, 10, 10]), _line([98, 10, 10], [90, 10, 10], 41)[1:]])
    assert doubles_back(c, m.start, m.target)
    f = check(m, np.arange(len(c)) * 0.1, _pair(c))
    assert not f.feasible and f.worst.check == "progress"
    # 8 m beyond the target's projection, 8 m back from the best progress: both exceed the tolerance by 7 m
    assert f.margins["progress"] == pytest.approx(PROGRESS_TOL_M - 8.0)


def test_doubling_back_midway_is_flagged_and_sideways_detours_are_not(m):
    back = np.vstack([_line([10, 10, 10], [60, 10, 10]), _line([60, 10, 10], [55, 20, 10], 51)[1:],
                      _line([55, 20, 10], [90, 10, 10])[1:]])
    assert doubles_back(back, m.start, m.target)               # 5 m back along start->target, tolerance 1 m
    side = np.vstack([_line([10, 10, 10], [50, 10, 10]), _line([50, 10, 10], [50, 40, 10])[1:],
                      _line([50, 40, 10], [90, 10, 10])[1:]])
    assert not doubles_back(side, m.start, m.target)           # a lateral leg keeps the progress
    f = check(m, np.arange(len(side)) * 0.1, _pair(side))
    assert f.margins["progress"] == pytest.approx(PROGRESS_TOL_M)
