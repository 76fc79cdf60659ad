"""Conventional PSO in position space, eq. (5.5): the baseline θ-PSO improves on."""

from __future__ import annotations

import numpy as np

from .base import Cost, Progress, Run, linear_inertia, safe_cost


def pso(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
        inertia=(0.9, 0.4), c1: float = 1.5, c2: float = 1.5, vmax_frac: float = 0.2,
        progress: Progress | None = None) -> Run:
    """Conventional PSO (5.5) in position space, velocities clamped to ``vmax_frac``
    of the range and positions clipped to the box (the bounds (5.1) avoids)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    x = np.clip(np.asarray(x0, float), lo, hi)
    vmax = vmax_frac * (hi - lo)
    vel = np.zeros_like(x)
    cost = safe_cost(f(x))
    pbest, pcost = x.copy(), cost.copy()
    g = int(np.argmin(pcost))
    hist = [pcost[g]]
    n, d = x.shape
    for k in range(iterations):
        w = linear_inertia(inertia, k, iterations)
        r1, r2 = rng.random((n, d)), rng.random((n, d))
        vel = np.clip(w * vel + c1 * r1 * (pbest - x) + c2 * r2 * (pbest[g] - x), -vmax, vmax)   # (5.5)
        x = x + vel
        out = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        vel[out] = 0.0
        cost = safe_cost(f(x))
        better = cost < pcost
        pbest[better], pcost[better] = x[better], cost[better]
        g = int(np.argmin(pcost))
        hist.append(pcost[g])
        if progress:
            progress(k + 1, iterations, float(pcost[g]))
    return Run(pbest[g].copy(), float(pcost[g]), hist, n * (iterations + 1))
