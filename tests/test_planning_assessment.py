"""Task assessment and camera triggers (rcu/planning/assessment.py, eqs. 4.1-4.3)
on hand-made trajectories past hand-made surfaces."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from rcu.planning.assessment import assess, camera_geometry, footprint_m
from skynet.mission import parse_mission

CAMERA = {"resolution_px": [4000, 3000], "focal_length_mm": 2.92, "sensor_size_mm": [6.17, 4.55],
          "smallest_feature_m": 0.002, "overlap": 0.6}
# A 6 m x 2 m wall facing south (normal -y) at y = 32, z 9-11, and one facing
# north at y = 28: a UAV flying east along y = 30 passes both 2 m away.
SOUTH_WALL = {"name": "wall south", "polygon": [[40.0, 32.0, 9.0], [46.0, 32.0, 9.0], [46.0, 32.0, 11.0],
                                                 [40.0, 32.0, 11.0]], "normal": [0.0, -1.0, 0.0]}
NORTH_WALL = {"name": "wall north", "polygon": [[40.0, 28.0, 9.0], [46.0, 28.0, 9.0], [46.0, 28.0, 11.0],
                                                 [40.0, 28.0, 11.0]], "normal": [0.0, 1.0, 0.0]}
BASE = {
    "site": {"name": "t", "origin": [-33.87, 151.19, 20.0], "bounds_min": [0.0, 0.0, 0.0],
             "bounds_max": [100.0, 100.0, 30.0]},
    "mission": {"start": [10.0, 30.0, 10.0], "target": [90.0, 30.0, 10.0], "altitude": [5.0, 15.0],
                "ground_speed_mps": 2.0},
    "obstacle": [{"name": "far", "center": [50.0, 80.0], "radius": 2.0, "height": 20.0}],
    "formation": {"offsets": [[0.0, 1.5, 0.0], [0.0, -1.5, 0.0]], "uav_radius": 0.5, "comm_range": 20.0},
    "planner": {"algorithm": "theta-pso", "particles": 10, "waypoints": 2, "iterations": 5, "seed": 1},
    "inspection": {"standoff": [1.0, 5.0], "surface": [SOUTH_WALL]},
    "camera": CAMERA,
}


def mission(**changes):
    d = copy.deepcopy(BASE)
    for k, v in changes.items():
        d[k] = v
    return parse_mission(d)


def track(a, b, speed=2.0, step=0.25):
    """Samples [t, x, y, z, vx, vy, vz] every ``step`` m from a to b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = int(np.ceil(np.linalg.norm(b - a) / step)) + 1
    p = np.linspace(a, b, n)
    t = np.linspace(0.0, np.linalg.norm(b - a) / speed, n)
    v = np.broadcast_to((b - a) / np.linalg.norm(b - a) * speed, p.shape)
    return np.column_stack([t, p, v])


def test_camera_geometry_is_eqs_4_1_to_4_3():
    geo = camera_geometry(mission().camera)
    assert geo.a_fov_m == pytest.approx((4.0, 3.0))                             # ½ r_c s_f
    assert geo.d_f_m == pytest.approx(min(4.0 * 2.92 / 6.17, 3.0 * 2.92 / 4.55))
    assert geo.g_m == pytest.approx((1.6, 1.2))                                 # (1 - o_p) a_fov
    np.testing.assert_allclose(footprint_m(mission().camera, geo.d_f_m)[0], geo.d_f_m * 6.17 / 2.92)


def test_a_pass_along_a_wall_triggers_with_the_overlap_and_covers_it():
    m = mission()
    trig, summary = assess(m, {1: track([30, 30, 10], [56, 30, 10])})
    t = trig[1]
    a_w = 2.0 * 6.17 / 2.92                                                      # footprint at 2 m
    xs = np.array([x.pos_enu_m[0] for x in t])
    gaps = np.diff(xs)
    assert np.all(gaps >= 0.4 * a_w - 1e-9) and np.all(gaps < 0.4 * a_w + 0.25 + 1e-9)
    assert xs[0] == pytest.approx(40.0 - a_w / 2, abs=0.25)                     # first footprint touches the wall
    assert xs[-1] >= 46.0 - a_w / 2
    assert all(x.yaw_rad == pytest.approx(math.pi / 2) and x.pitch_rad == 0.0 for x in t)   # camera looks north
    assert all(x.distance_m == pytest.approx(2.0) for x in t)
    s = summary["surfaces"][0]
    assert s["uav"] == 1 and s["triggers"] == len(t) and s["coverage"] == pytest.approx(1.0)


def test_approaching_head_on_triggers_as_the_footprint_shrinks():
    m = mission()
    trig, _ = assess(m, {1: track([43, 20, 10], [43, 31, 10])})
    d = [x.distance_m for x in trig[1]]
    assert d[0] == pytest.approx(5.0, abs=0.26) and d[-1] < 2.0
    assert all(b / a <= 0.6 + 0.05 for a, b in zip(d, d[1:]))                 # nested footprints overlap by o_p
    assert all(a / b > 0.6 - 0.1 for a, b in zip(d, d[1:]))


def test_outside_the_standoff_or_behind_an_obstacle_gives_no_triggers():
    far = mission(inspection={"standoff": [1.0, 1.5], "surface": [SOUTH_WALL]})
    trig, summary = assess(far, {1: track([30, 30, 10], [56, 30, 10])})
    assert trig[1] == [] and summary["surfaces"][0]["uav"] is None and summary["warnings"]
    # a pole between the UAV and the middle of the wall blocks the view
    pole = [{"name": "pole", "center": [43.0, 31.0], "radius": 0.4, "height": 20.0}]
    hover = {1: track([42.9, 30, 10], [43.1, 30, 10], step=0.05)}
    assert assess(mission(), hover)[0][1]
    assert assess(mission(obstacle=pole), hover)[0][1] == []
    assert assess(mission(obstacle=[dict(pole[0], height=8.0)]), hover)[0][1]      # ... unless it is below the view


def test_each_surface_goes_to_the_closest_uav_and_yaw_conflicts_are_avoided():
    m = mission(inspection={"standoff": [1.0, 5.0], "surface": [SOUTH_WALL, NORTH_WALL]})
    # UAV 1 nearer the south wall, UAV 2 nearer the north wall
    trig, summary = assess(m, {1: track([30, 30.5, 10], [56, 30.5, 10]), 2: track([30, 29.5, 10], [56, 29.5, 10])})
    by = {s["name"]: s["uav"] for s in summary["surfaces"]}
    assert by == {"wall south": 1, "wall north": 2}
    assert {x.surface for x in trig[1]} == {"wall south"} and {x.surface for x in trig[2]} == {"wall north"}
    # one UAV between both walls cannot look both ways at once: the second wall's triggers are dropped
    trig1, summary1 = assess(m, {1: track([30, 30, 10], [56, 30, 10])})
    assert {x.surface for x in trig1[1]} == {"wall south"}
    assert any("dropped" in w for w in summary1["warnings"])


def test_a_near_uav_that_resolves_the_smallest_feature_beats_a_far_one_seeing_more():
    m = mission()
    near, far = track([30, 31.0, 10], [56, 31.0, 10]), track([30, 27.0, 10], [56, 27.0, 10])   # d = 1 m, 5 m
    trig, summary = assess(m, {1: far, 2: near})
    s = summary["surfaces"][0]
    assert s["uav"] == 2 and trig[1] == []
    assert 0.7 < s["coverage"] < 0.9                       # a level camera 1 m away sees +-0.78 m of the 2 m wall
    assert s["distance_m"] == pytest.approx([1.0, 1.0])
