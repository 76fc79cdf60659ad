"""A real-coded genetic algorithm (baseline): tournaments, BLX-0.5 crossover, Gaussian mutation, elitism."""

from __future__ import annotations

import numpy as np

from .base import Cost, Progress, Run, safe_cost


def ga(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
       crossover: float = 0.9, mutation_sigma: float = 0.05, elite: int = 2,
       progress: Progress | None = None) -> Run:
    """Real-coded GA: binary tournaments, BLX-0.5 crossover, Gaussian mutation
    (σ = ``mutation_sigma`` of the range, decaying), elitism of ``elite``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pop = np.clip(np.asarray(x0, float), lo, hi)
    cost = safe_cost(f(pop))
    n, d = pop.shape
    best_i = int(np.argmin(cost))
    best_x, best_c = pop[best_i].copy(), float(cost[best_i])
    hist = [best_c]
    for k in range(iterations):
        a, b = rng.integers(0, n, (2, n))
        p1 = np.where(cost[a] < cost[b], a, b)
        a, b = rng.integers(0, n, (2, n))
        p2 = np.where(cost[a] < cost[b], a, b)
        x1, x2 = pop[p1], pop[p2]
        span = np.abs(x1 - x2)
        u = rng.random((n, d)) * 2 * span + np.minimum(x1, x2) - 0.5 * span   # BLX-0.5
        do_cx = rng.random(n) < crossover
        child = np.where(do_cx[:, None], u, x1)
        sigma = mutation_sigma * (1 - k / iterations) * (hi - lo)
        mut = rng.random((n, d)) < max(1.0 / d, 0.05)
        child = np.clip(child + mut * rng.normal(0, 1, (n, d)) * sigma, lo, hi)
        ccost = safe_cost(f(child))
        # Elitism: the previous best replace the worst children (their cost is known).
        keep = np.argsort(cost)[:elite]
        worst = np.argsort(ccost)[-elite:]
        child[worst], ccost[worst] = pop[keep], cost[keep]
        pop, cost = child, ccost
        i = int(np.argmin(cost))
        if cost[i] < best_c:
            best_x, best_c = pop[i].copy(), float(cost[i])
        hist.append(best_c)
        if progress:
            progress(k + 1, iterations, best_c)
    return Run(best_x, best_c, hist, n * (iterations + 1))
