"""θ-PSO, the planner's default optimiser: angle-encoded PSO, eqs. (5.1)-(5.4)."""

from __future__ import annotations

import numpy as np

from .base import Cost, Progress, Run, linear_inertia, safe_cost


def theta_to_x(theta, lo, hi) -> np.ndarray:
    """The mapping f of (5.1)/(5.4): x = ½[(x_max - x_min) sin θ + x_max + x_min]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return 0.5 * ((hi - lo) * np.sin(np.asarray(theta, float)) + hi + lo)


def theta_pso(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
              inertia=(0.9, 0.4), c1: float = 1.5, c2: float = 1.5, progress: Progress | None = None) -> Run:
    """Angle-encoded PSO (5.1): particles move in phase angle θ ∈ [-π/2, π/2]^D;
    positions are x = ½[(x_max - x_min) sin θ + x_max + x_min]. Inertia ``w``
    falls linearly from ``inertia[0]`` to ``inertia[1]``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    half = np.pi / 2
    theta = np.arcsin(np.clip((2 * np.asarray(x0, float) - hi - lo) / (hi - lo), -1, 1))
    dtheta = np.zeros_like(theta)

    def pos(th):
        return theta_to_x(th, lo, hi)                                # (5.1), third line

    cost = safe_cost(f(pos(theta)))
    pbest, pcost = theta.copy(), cost.copy()
    g = int(np.argmin(pcost))
    hist = [pcost[g]]
    n, d = theta.shape
    for k in range(iterations):
        w = linear_inertia(inertia, k, iterations)
        r1, r2 = rng.random((n, d)), rng.random((n, d))
        dtheta = w * dtheta + c1 * r1 * (pbest - theta) + c2 * r2 * (pbest[g] - theta)   # (5.1)
        dtheta = np.clip(dtheta, -half, half)
        theta = np.clip(theta + dtheta, -half, half)
        cost = safe_cost(f(pos(theta)))
        better = cost < pcost
        pbest[better], pcost[better] = theta[better], cost[better]
        g = int(np.argmin(pcost))
        hist.append(pcost[g])
        if progress:
            progress(k + 1, iterations, float(pcost[g]))
    return Run(pos(pbest[g]), float(pcost[g]), hist, n * (iterations + 1))
