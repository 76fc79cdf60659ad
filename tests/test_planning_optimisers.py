"""Optimisers (rcu/planning/optimisers/): mapping (5.1), budget, history, reproducibility."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rcu.planning.optimisers import ALGORITHMS, iterations_to_converge, optimise, theta_to_x

bounds = st.tuples(st.floats(-1e3, 1e3), st.floats(1e-3, 1e3)).map(lambda t: (t[0], t[0] + t[1]))


@given(theta=arrays(float, 8, elements=st.floats(-50, 50)), b=bounds)
def test_theta_mapping_always_in_bounds(theta, b):
    lo, hi = b
    x = theta_to_x(theta, np.full(8, lo), np.full(8, hi))
    assert np.all(x >= lo - 1e-9 * (1 + abs(lo))) and np.all(x <= hi + 1e-9 * (1 + abs(hi)))


def test_theta_mapping_endpoints():
    np.testing.assert_allclose(theta_to_x([-np.pi / 2, 0.0, np.pi / 2], -2.0, 6.0), [-2.0, 2.0, 6.0])


class Counted:
    """A shifted sphere that records every evaluated point."""

    def __init__(self, centre):
        self.centre = np.asarray(centre, float)
        self.calls = 0
        self.evals = 0
        self.points = []

    def __call__(self, X):
        X = np.asarray(X, float)
        assert X.ndim == 2
        self.calls += 1
        self.evals += len(X)
        self.points.append(X.copy())
        return np.sum((X - self.centre) ** 2, axis=1)


@pytest.mark.parametrize("alg", list(ALGORITHMS))
def test_budget_bounds_history_and_convergence(alg):
    d, n, iters = 6, 20, 60
    lo, hi = np.full(d, -5.0), np.full(d, 5.0)
    f = Counted(np.linspace(-2, 3, d))
    rng = np.random.default_rng(1)
    x0 = rng.uniform(lo, hi, (n, d))
    res = optimise(alg, f, lo, hi, x0, iters, rng)
    assert res.evaluations == n * (iters + 1)
    assert f.evals <= n * (iters + 1) + n            # DE may evaluate x0 once more for the history
    pts = np.vstack(f.points)
    assert np.all(pts >= lo - 1e-9) and np.all(pts <= hi + 1e-9)
    assert len(res.history) == iters + 1
    assert np.all(np.diff(res.history) <= 0)
    assert res.cost == pytest.approx(res.history[-1])
    assert res.cost < 0.1 * res.initial_cost
    assert res.cost == pytest.approx(float(f(res.x[None])[0]))


@pytest.mark.parametrize("alg", list(ALGORITHMS))
def test_same_seed_same_result(alg):
    d, n = 4, 12
    lo, hi = np.full(d, -5.0), np.full(d, 5.0)
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(42)
        x0 = rng.uniform(lo, hi, (n, d))
        runs.append(optimise(alg, Counted(np.ones(d)), lo, hi, x0, 20, rng))
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    np.testing.assert_array_equal(runs[0].history, runs[1].history)


def test_iterations_to_converge_definition():
    assert iterations_to_converge([10.0, 5.0, 1.0005, 1.0]) == 2
    assert iterations_to_converge([3.0, 3.0]) == 0
    assert iterations_to_converge([9.0, 2.0, 1.5, 1.0]) == 3


def test_unknown_algorithm():
    with pytest.raises(ValueError):
        optimise("simplex", Counted([0.0]), [0.0], [1.0], np.zeros((4, 1)), 1, np.random.default_rng())
