"""Differential evolution (baseline): scipy.optimize.differential_evolution on the common budget."""

from __future__ import annotations

import numpy as np
from scipy.optimize import differential_evolution

from .base import Cost, Progress, Run, safe_cost


def de(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
       progress: Progress | None = None) -> Run:
    """scipy.optimize.differential_evolution (best1bin), vectorised, deferred updating,
    started from ``x0``, no polishing and no early stop."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    init = np.clip(np.asarray(x0, float), lo, hi)
    hist: list[float] = []
    state = {"k": 0, "evals": 0}

    def fun(xt):  # (D, S) -> (S,)
        xt = np.asarray(xt)
        state["evals"] += xt.shape[1] if xt.ndim == 2 else 1
        c = safe_cost(f(xt.T if xt.ndim == 2 else xt[None]))
        c = np.where(np.isfinite(c), c, 1e300)
        return c if xt.ndim == 2 else c[0]

    def cb(intermediate_result):
        state["k"] += 1
        hist.append(float(intermediate_result.fun))
        if progress:
            progress(state["k"], iterations, hist[-1])

    first = float(np.min(safe_cost(f(init))))   # for the history only; not part of DE's budget
    res = differential_evolution(fun, list(zip(lo, hi)), maxiter=iterations, init=init, polish=False,
                                 tol=0.0, atol=0.0, vectorized=True, updating="deferred",
                                 rng=rng, callback=cb)
    hist = [first] + hist
    while len(hist) < iterations + 1:   # scipy may stop early (it should not with tol=0)
        hist.append(hist[-1])
    return Run(np.asarray(res.x, float), float(res.fun), hist, state["evals"])
