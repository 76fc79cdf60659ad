"""IWPs (rcu/planning/iwp.py, eqs. 6.1-6.3): location, shape choice, and a shrink pass."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from rcu.planning import plan_mission
from rcu.planning.iwp import choose_shape, crossed, find_iwps, lateral_half_width
from skynet.mission import parse_mission

# Two piers leave a 4.4 m gap across the straight start-target line (x = 30): too narrow
# for the triangle (2 (r_Q + r_F) = 5.47 m), wide enough for a shrunk one.
BASE = {
    "site": {"name": "t", "origin": [-33.87, 151.19, 20.0], "bounds_min": [0.0, 0.0, 0.0],
             "bounds_max": [60.0, 80.0, 25.0]},
    "mission": {"start": [30.0, 10.0, 10.0], "target": [30.0, 70.0, 10.0], "altitude": [6.0, 14.0],
                "ground_speed_mps": 3.0},
    "obstacle": [{"name": "west", "center": [25.0, 40.0], "radius": 2.8, "height": 20.0},
                 {"name": "east", "center": [35.0, 40.0], "radius": 2.8, "height": 20.0}],
    "formation": {"offsets": [[0.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [2.0, -1.0, 0.0]], "uav_radius": 0.5,
                  "comm_range": 40.0},
    "planner": {"algorithm": "theta-pso", "particles": 60, "waypoints": 4, "iterations": 80, "seed": 2},
    "reconfiguration": {"shapes": ["shrink", "alignment", "rotation"]},
}


def _mission(**changes):
    d = copy.deepcopy(BASE)
    for path, v in changes.items():
        t = d
        keys = path.split(".")
        for k in keys[:-1]:
            t = t[int(k)] if k.isdigit() else t[k]
        t[keys[-1]] = v
    return parse_mission(d)


def test_iwp_is_the_midpoint_of_the_gap_eq_6_3():
    m = _mission()
    (c,) = find_iwps(m)
    assert c.xy == pytest.approx((30.0, 40.0))
    assert c.gap_m == pytest.approx(4.4)
    assert c.segment == (pytest.approx((27.8, 40.0)), pytest.approx((32.2, 40.0)))
    assert c.shape == "shrink"
    assert set(c.obstacles) == {"west", "east"}


def test_wide_gaps_low_obstacles_and_disabled_shapes_give_no_iwp():
    assert find_iwps(_mission(**{"obstacle.1.center": [45.0, 40.0]})) == []      # gap 16 m: the triangle fits
    assert find_iwps(_mission(**{"obstacle.0.height": 4.0})) == []               # fly over the west pier
    assert find_iwps(_mission(**{"reconfiguration.shapes": []})) == []
    assert find_iwps(_mission(**{"reconfiguration.corridor_m": 1.0,
                                 "obstacle.0.center": [15.0, 40.0], "obstacle.1.center": [25.0, 40.0]})) == []


def test_shape_preference_follows_the_gap():
    m = _mission()
    shape, off = choose_shape(m, 4.4)           # room for a shrunk triangle
    assert shape == "shrink"
    assert 2 * (0.5 + lateral_half_width(off) + 0.3) <= 4.4
    factor = off[0, 1] / 2.0
    assert 0.5 <= factor < 1
    np.testing.assert_allclose(off, factor * np.asarray(BASE["formation"]["offsets"]))
    assert choose_shape(m, 2.5)[0] == "alignment"   # only a single file fits
    assert choose_shape(m, 1.0) is None              # not even one UAV
    rot = _mission(**{"reconfiguration.shapes": ["rotation"]})
    shape, off = choose_shape(rot, 2.5)
    assert shape == "rotation" and np.ptp(off[:, 2]) == pytest.approx(4.0)   # vertical triangle
    assert lateral_half_width(off) == pytest.approx(0.0, abs=1e-12)


def test_planner_shrinks_through_the_gap_and_back():
    m = _mission()
    plan = plan_mission(m)
    assert [r.shape for r in plan.iwps] == ["shrink"]
    assert crossed(find_iwps(m)[0], plan.centroid[:, 1:3])
    assert plan.feasible, plan.feasibility
    r = plan.iwps[0]
    mid = 0.5 * (r.t[1] + r.t[2])
    for uid in plan.uav_ids:
        nominal = np.asarray(plan.uav(uid).offset)
        np.testing.assert_allclose(plan.offset(uid, mid), r.offsets[uid])
        assert np.linalg.norm(plan.offset(uid, mid)) < np.linalg.norm(nominal)
        np.testing.assert_allclose(plan.offset(uid, plan.duration_s), nominal)
    # Shrinking shortens the outer members' paths over [t1, t2]: ΔV < 0 there.
    assert min(v[0] for v in r.delta_v_mps.values()) < 0
