"""The pattern search on an optimiser's best path (rcu/planning/refine.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rcu.planning import refine
from rcu.planning.cost import CostModel


def _model(**kw) -> CostModel:
    base = dict(start=np.array([0.0, 0.0, 10.0]), target=np.array([40.0, 0.0, 10.0]),
                lo=np.array([-20.0, -20.0, 0.0]), hi=np.array([60.0, 20.0, 30.0]), waypoints=4,
                centers=np.zeros((0, 2)), radii=np.zeros(0), heights=np.zeros(0),
                r_q=0.5, r_f=1.0, z_band=(5.0, 15.0), segments_per_leg=5)
    base.update(kw)
    return CostModel(**base)


def test_a_bent_path_straightens_to_the_line():
    cm = _model()
    wps = np.array([[8.0, 3.0, 12.0], [16.0, -4.0, 9.0], [24.0, 5.0, 11.0], [32.0, -2.0, 10.0]])
    x0 = cm.encode(wps)
    r = refine.refine(cm, x0, max_evaluations=100_000)
    assert r.initial_cost == pytest.approx(float(cm(x0[None])[0]))
    assert r.cost == pytest.approx(float(cm(r.x[None])[0]))
    assert r.cost == pytest.approx(40.0, abs=0.02)                 # J1 (5.7) of the straight line
    assert r.evaluations <= 100_000 + 1 and r.calls > 0


def test_never_dearer_in_the_box_and_deterministic():
    cm = _model(centers=np.array([[20.0, 0.0]]), radii=np.array([3.0]), heights=np.array([30.0]),
                beta=(1.0, 1e5, 1.0))
    rng = np.random.default_rng(3)
    for _ in range(5):
        x0 = rng.uniform(cm.lo_vec, cm.hi_vec)
        a, b = refine.refine(cm, x0), refine.refine(cm, x0)
        assert a.cost <= a.initial_cost
        assert np.all(a.x >= cm.lo_vec) and np.all(a.x <= cm.hi_vec)
        np.testing.assert_array_equal(a.x, b.x)
        assert a.evaluations <= refine.MAX_EVALUATIONS + 6 * 3 * 4 + 2   # one batch may run past the cap


def test_waypoints_gathered_at_an_iwp_travel_there_together():
    # J_R (6.5) pulls every segment node towards the IWP at (30, 0); two waypoints sit on top
    # of each other at x = 10, where a move of either alone makes the path turn back.
    iwp = dict(iwp_xy=np.array([[30.0, 0.0]]), iwp_zone_m=np.array([5.0]), iwp_r_f=np.array([0.5]),
               iwp_axis=np.array([[0.0, 1.0]]), iwp_half_gap=np.array([2.0]), beta_r=0.1)
    cm = _model(waypoints=2, **iwp)
    x0 = cm.encode(np.array([[10.0, 0.0, 10.0], [10.0, 0.0, 10.0]]))
    r = refine.refine(cm, x0, max_evaluations=100_000)
    w = cm.decode(r.x)
    np.testing.assert_allclose(w[:, :2], [[30.0, 0.0], [30.0, 0.0]], atol=0.05)
    assert r.cost < r.initial_cost


def test_frames_are_unit_along_across_up():
    cm = _model(waypoints=2)
    f = refine.frames(cm, np.array([[10.0, 10.0, 10.0], [30.0, 10.0, 10.0]]))
    np.testing.assert_allclose(np.linalg.norm(f, axis=-1), 1.0)
    np.testing.assert_allclose(np.einsum("vi,vi->v", f[:, 0], f[:, 1]), 0.0, atol=1e-12)
    np.testing.assert_allclose(f[:, 2], [[0, 0, 1], [0, 0, 1]])
    # the second waypoint's predecessor is (10, 10), its successor the target (40, 0)
    np.testing.assert_allclose(f[1, 0], np.array([30.0, -10.0, 0.0]) / np.sqrt(1000.0))
    np.testing.assert_allclose(f[1, 1], np.array([10.0, 30.0, 0.0]) / np.sqrt(1000.0))
