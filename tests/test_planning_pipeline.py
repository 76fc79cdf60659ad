"""The planning pipeline on the shipped missions, the Plan API and plan.json."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from rcu.planning import iwp as iwp_mod
from rcu.planning import plan_mission
from skynet.mission import load_mission
from skynet.plan import Plan
from skynet import formation as fm

MISSIONS = pathlib.Path(__file__).resolve().parents[1] / "deploy" / "missions"


@pytest.fixture(scope="module")
def ch5():
    m = load_mission(MISSIONS / "bridge-ch5.toml")
    return m, plan_mission(m)


@pytest.fixture(scope="module")
def ch6():
    m = load_mission(MISSIONS / "bridge-ch6.toml")
    return m, plan_mission(m)


def test_ch5_plans_feasibly_with_shipped_settings(ch5):
    m, plan = ch5
    assert (m.planner.particles, m.planner.waypoints, m.planner.iterations) == (100, 10, 300)
    assert plan.algorithm == "theta-pso"
    assert plan.feasible, plan.feasibility
    assert plan.feasibility["worst_violation"] is None
    assert plan.evaluations == 100 * 301
    straight = float(np.linalg.norm(m.target - m.start))
    assert straight <= plan.costs["J1"] < 1.2 * straight
    assert plan.costs["J"] < plan.costs["initial"]
    assert plan.costs["J"] <= plan.costs["optimiser_J"]     # the pattern search (refine.py) never costs more
    assert plan.iwps == ()                                  # chapter 5: rigid formation
    np.testing.assert_allclose(plan.waypoints[0], m.start)
    np.testing.assert_allclose(plan.waypoints[-1], m.target)


def test_ch6_plans_feasibly_with_alignment_at_the_narrow_passage(ch6):
    m, plan = ch6
    assert plan.feasible, plan.feasibility
    shapes = [(r.shape, set(r.obstacles)) for r in plan.iwps]
    assert ("alignment", {"4", "5"}) in shapes
    cand = [c for c in iwp_mod.find_iwps(m) if set(c.obstacles) == {"4", "5"}][0]
    assert iwp_mod.crossed(cand, plan.centroid[:, 1:3])     # the centroid flies through the gap
    r = plan.iwps[0]
    t1, t2, t3, t4 = r.t
    assert 0 < t1 < t2 < t3 < t4 < plan.duration_s
    # Mid-passage, the members fly single file: all on the centroid's track (x_F = 0).
    tm = 0.5 * (t2 + t3)
    pos_c, _, yaw, _ = plan.centroid_reference(tm)
    for uid in plan.uav_ids:
        off = plan.offset(uid, tm)
        assert abs(off[0]) < 1e-9
        e_f = fm.error_formation(plan.reference(uid, tm)[0] - pos_c, fm.yaw_rotation(yaw))
        assert abs(e_f[0]) < 0.05
    # Outside [t1, t4] the nominal triangle is flown.
    for uid in plan.uav_ids:
        np.testing.assert_allclose(plan.offset(uid, 0.5 * t1), plan.uav(uid).offset)
        np.testing.assert_allclose(plan.offset(uid, t4 + 0.1), plan.uav(uid).offset)
    # The ΔV increments of section 6.2.4 are reported for every UAV.
    assert set(r.delta_v_mps) == set(plan.uav_ids)


def test_ch6_initialisation_untangles_crossing_transfers(ch6):
    m, plan = ch6
    init = plan.initialisation
    assert init["naive_crossings"] > 0 and init["crossings"] == 0
    assert init["transfer_obstacle_margin_m"] > 0
    slots = sorted(u.slot for u in plan.uavs)
    assert slots == [0, 1, 2]
    for u in plan.uavs:
        np.testing.assert_allclose(u.transfer[0, 1:4], u.takeoff)
        np.testing.assert_allclose(u.transfer[-1, 1:4], u.samples[0, 1:4], atol=1e-9)


def test_samples_dense_and_consistent_with_offsets(ch6):
    _, plan = ch6
    for u in plan.uavs:
        s = u.samples
        assert s.shape[1] == 7
        assert np.all(np.diff(s[:, 0]) > 0)
        assert np.linalg.norm(np.diff(s[:, 1:4], axis=0), axis=1).max() <= 0.5
        # (5.18)/(6.8): sample = centroid + R_OF offset(t), at the sample times.
        for i in range(0, len(s), 37):
            t = s[i, 0]
            pc, _, yaw, _ = plan.centroid_reference(t)
            want = pc + fm.yaw_rotation(yaw) @ plan.offset(u.uav_id, t)
            np.testing.assert_allclose(s[i, 1:4], want, atol=1e-6)
        # Velocities integrate to positions (4.10 incl. ω × r and dΔT/dt).
        mid_v = 0.5 * (s[1:, 4:7] + s[:-1, 4:7])
        np.testing.assert_allclose(np.cumsum(mid_v * np.diff(s[:, 0])[:, None], axis=0)[-1],
                                   s[-1, 1:4] - s[0, 1:4], atol=0.3)


def test_reference_interpolates_and_clamps(ch5):
    _, plan = ch5
    u = plan.uavs[0]
    i = len(u.samples) // 2
    a, b = u.samples[i], u.samples[i + 1]
    pos, vel = plan.reference(u.uav_id, 0.5 * (a[0] + b[0]))
    np.testing.assert_allclose(pos, 0.5 * (a[1:4] + b[1:4]))
    np.testing.assert_allclose(vel, 0.5 * (a[4:7] + b[4:7]))
    pos, vel = plan.reference(u.uav_id, plan.duration_s + 100)
    np.testing.assert_allclose(pos, u.samples[-1, 1:4])
    assert np.all(vel == 0)
    assert plan.duration_s == pytest.approx(u.samples[-1, 0])
    with pytest.raises(KeyError):
        plan.uav(99)


def test_camera_triggers_face_the_surface(ch6):
    m, plan = ch6
    triggers = [t for u in plan.uavs for t in u.triggers]
    assert triggers
    lo, hi = m.inspection.standoff
    for t in triggers:
        assert lo <= t.distance_m <= hi
        assert 0 <= t.t_s <= plan.duration_s
    west = [t for t in triggers if t.surface == "pier 5 west face"]
    assert west and all(abs(t.yaw_rad - 0.0) < 1e-9 for t in west)   # normal -x: camera looks east
    assert plan.assessment["d_f_m"] == pytest.approx(0.5 * 4000 * 0.002 * 2.92 / 6.17)   # (4.1), (4.2)


def test_json_round_trip_is_lossless(ch6):
    _, plan = ch6
    text = plan.to_json()
    back = Plan.from_json(text)
    assert back.to_json() == text
    np.testing.assert_array_equal(back.uavs[1].samples, plan.uavs[1].samples)
    assert back.iwps[0].offsets == plan.iwps[0].offsets
    assert back.reference(2, 3.3)[0].tolist() == plan.reference(2, 3.3)[0].tolist()
    with pytest.raises(ValueError):
        Plan.from_json('{"schema": "other"}')


def test_same_seed_same_plan_and_different_seed_differs():
    m = load_mission(MISSIONS / "bridge-ch6.toml")
    a = plan_mission(m, seed=7, iterations=30)
    b = plan_mission(m, seed=7, iterations=30)
    c = plan_mission(m, seed=8, iterations=30)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    np.testing.assert_array_equal(a.history, b.history)
    for ua, ub in zip(a.uavs, b.uavs):
        np.testing.assert_array_equal(ua.samples, ub.samples)
    assert not np.array_equal(a.waypoints, c.waypoints)
    assert a.seed == 7 and a.evaluations == 100 * 31


@pytest.mark.parametrize("alg", ["pso", "ga", "tlbo", "de"])
def test_every_algorithm_runs_the_pipeline(alg):
    m = load_mission(MISSIONS / "bridge-ch6.toml")
    plan = plan_mission(m, algorithm=alg, particles=20, iterations=10)
    assert plan.algorithm == alg
    assert plan.evaluations == 20 * 11
    assert len(plan.history) == 11
    assert "feasible" in plan.feasibility
