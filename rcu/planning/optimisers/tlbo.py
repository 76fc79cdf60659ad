"""Teaching-learning-based optimisation (baseline): a teacher and a learner phase."""

from __future__ import annotations

import numpy as np

from .base import Cost, Progress, Run, safe_cost


def tlbo(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
         progress: Progress | None = None) -> Run:
    """Teaching-learning-based optimisation; the teacher and the learner phase each
    use P evaluations and count as one iteration."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pop = np.clip(np.asarray(x0, float), lo, hi)
    cost = safe_cost(f(pop))
    n, d = pop.shape
    hist = [float(cost.min())]
    for k in range(iterations):
        if k % 2 == 0:   # teacher phase
            teacher = pop[np.argmin(cost)]
            tf = rng.integers(1, 3, (n, 1))
            new = pop + rng.random((n, d)) * (teacher - tf * pop.mean(axis=0))
        else:            # learner phase
            j = (np.arange(n) + rng.integers(1, n, n)) % n
            sign = np.where(cost < cost[j], 1.0, -1.0)[:, None]
            new = pop + rng.random((n, d)) * sign * (pop - pop[j])
        new = np.clip(new, lo, hi)
        nc = safe_cost(f(new))
        better = nc < cost
        pop[better], cost[better] = new[better], nc[better]
        hist.append(float(cost.min()))
        if progress:
            progress(k + 1, iterations, hist[-1])
    i = int(np.argmin(cost))
    return Run(pop[i].copy(), float(cost[i]), hist, n * (iterations + 1))
