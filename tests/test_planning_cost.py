"""Cost terms J1, J2, J3, JR (rcu/planning/cost.py) against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rcu.planning.cost import CostModel, altitude_cost, path_length


def _model(**kw) -> CostModel:
    base = dict(start=np.array([0.0, 0.0, 10.0]), target=np.array([20.0, 0.0, 10.0]),
                lo=np.array([-50.0, -50.0, 0.0]), hi=np.array([50.0, 50.0, 40.0]), waypoints=1,
                centers=np.zeros((0, 2)), radii=np.zeros(0), heights=np.zeros(0),
                r_q=0.5, r_f=1.0, z_band=(5.0, 15.0), beta=(1.0, 100.0, 1.0), beta_r=0.0, segments_per_leg=1)
    base.update(kw)
    return CostModel(**base)


def test_straight_line_length_and_zero_penalties():
    cm = _model(segments_per_leg=7)
    x = cm.encode(np.array([[[10.0, 0.0, 10.0]]]))
    t = cm.terms(x)
    assert t["J1"][0] == pytest.approx(20.0)
    assert t["J2"][0] == 0.0 and t["J3"][0] == 0.0 and t["JR"][0] == 0.0
    assert t["J"][0] == pytest.approx(20.0)


def test_length_of_a_bent_path():
    cm = _model()
    x = cm.encode(np.array([[[10.0, 10.0, 10.0]]]))
    assert cm.terms(x)["J1"][0] == pytest.approx(2 * math.sqrt(200))
    assert path_length([[0, 0, 0], [3, 4, 0], [3, 4, 12]]) == pytest.approx(17.0)


def test_segment_through_an_obstacle():
    # Midpoints (5, 0, 10) and (15, 0, 10); r^S = r_Q + r_F + r_k = 0.5 + 1 + 1 = 2.5.
    x = np.array([[10.0, 0.0, 10.0]])
    through = _model(centers=np.array([[5.0, 0.0]]), radii=np.array([1.0]), heights=np.array([20.0]))
    assert through.terms(x)["J2"][0] == pytest.approx(0.5, rel=1e-5)     # V = 1 on one of 2 segments
    grazing = _model(centers=np.array([[5.0, 1.25]]), radii=np.array([1.0]), heights=np.array([20.0]))
    assert grazing.terms(x)["J2"][0] == pytest.approx(0.25, rel=1e-5)    # V = 1 - 1.25/2.5 = 0.5
    # Above the top (z = 10, top 8): distance to the axis' top point sqrt(1.25² + 2²).
    over = _model(centers=np.array([[5.0, 1.25]]), radii=np.array([1.0]), heights=np.array([8.0]))
    want = 0.5 * (1 - math.hypot(1.25, 2.0) / 2.5)
    assert over.terms(x)["J2"][0] == pytest.approx(want, rel=1e-4)
    clear = _model(centers=np.array([[5.0, 2.6]]), radii=np.array([1.0]), heights=np.array([20.0]))
    assert clear.terms(x)["J2"][0] == 0.0
    # Averaged over K obstacles (5.13): a second, distant obstacle halves J2.
    two = _model(centers=np.array([[5.0, 0.0], [40.0, 40.0]]), radii=np.array([1.0, 1.0]),
                 heights=np.array([20.0, 20.0]))
    assert two.terms(x)["J2"][0] == pytest.approx(0.25, rel=1e-5)
    assert two.terms(x)["J"][0] == pytest.approx(20.0 + 100 * 0.25, rel=1e-5)


def test_altitude_band_edges():
    z = np.array([5.0, 15.0, 10.0])
    assert altitude_cost(z, 5.0, 15.0) == 0.0                    # both edges are inside
    assert altitude_cost(np.array([15.5, 4.0, 10.0]), 5.0, 15.0) == pytest.approx(0.5 + 1.0)
    assert altitude_cost(np.array([0.01]), 5.0, 15.0) == pytest.approx(4.99)
    assert math.isinf(altitude_cost(np.array([10.0, 0.0]), 5.0, 15.0))   # z <= 0
    assert math.isinf(altitude_cost(np.array([-3.0]), 5.0, 15.0))
    cm = _model(segments_per_leg=2)
    x = cm.encode(np.array([[[10.0, 0.0, 18.0]]]))
    # Midpoints at z = 12, 16, 16, 12 -> δ = 0, 1, 1, 0.
    assert cm.terms(x)["J3"][0] == pytest.approx(2.0)
    low = cm.encode(np.array([[[10.0, 0.0, -10.0]]]))
    assert math.isinf(cm(low)[0])


def test_reconfiguration_term_is_mean_distance_to_iwps():
    cm = _model(iwp_xy=np.array([[10.0, 5.0]]), iwp_zone_m=np.array([0.0]), iwp_r_f=np.array([0.0]),
                iwp_axis=np.array([[1.0, 0.0]]), iwp_half_gap=np.array([1.0]), beta_r=2.0)
    x = cm.encode(np.array([[[10.0, 0.0, 10.0]]]))
    # Nodes l = 1..L: (10, 0) and (20, 0) -> distances 5 and sqrt(125).
    want = (5.0 + math.sqrt(125.0)) / 2
    t = cm.terms(x)
    assert t["JR"][0] == pytest.approx(want)
    assert t["J"][0] == pytest.approx(20.0 + 2.0 * want)


def test_swarm_call_equals_one_by_one():
    rng = np.random.default_rng(0)
    cm = _model(waypoints=4, segments_per_leg=5, centers=rng.uniform(-20, 20, (6, 2)),
                radii=rng.uniform(1, 3, 6), heights=rng.uniform(5, 30, 6))
    X = rng.uniform(-30, 30, (17, cm.dim))
    X[:, 8:] = rng.uniform(1, 30, (17, 4))
    whole = cm(X)
    single = np.array([cm(X[i:i + 1])[0] for i in range(len(X))])
    np.testing.assert_allclose(whole, single, rtol=1e-12)
    assert whole.shape == (17,)


def test_encode_decode_layout_is_eq_5_4():
    cm = _model(waypoints=3)
    x = np.arange(9.0)
    w = cm.decode(x)
    np.testing.assert_array_equal(w[:, 0], [0, 1, 2])     # x_1..x_v first
    np.testing.assert_array_equal(w[:, 2], [6, 7, 8])     # then y, then z
    np.testing.assert_array_equal(cm.encode(w), x)
