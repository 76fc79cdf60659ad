"""Population optimisers with one interface and one evaluation budget.

θ-PSO (5.1)-(5.4), the default, with restarts of stuck particles
(theta_pso.py); PSO (5.5) (pso.py); a
real-coded GA (ga.py); TLBO (tlbo.py); and scipy's
``differential_evolution`` (de.py). Each follows the template of base.py: a
vectorised cost ``f(X (P, D)) -> (P,)``, box bounds, an initial population
``x0`` (P, D) (the same for every algorithm), ``iterations`` and an explicit
``np.random.Generator``. The budget is P evaluations for the initial
population plus P per iteration, for every algorithm (TLBO's teacher and
learner phases each count as one iteration). The history holds the best
cost so far after the initial population (index 0) and after each iteration.
"""

from __future__ import annotations

import time

import numpy as np

from .base import Cost, OptResult, Optimiser, Progress, Run, iterations_to_converge
from .de import de
from .ga import ga
from .pso import pso
from .theta_pso import theta_pso, theta_to_x
from .tlbo import tlbo

__all__ = ["ALGORITHMS", "Cost", "OptResult", "Optimiser", "Progress", "Run", "de", "ga",
           "iterations_to_converge", "optimise", "pso", "theta_pso", "theta_to_x", "tlbo"]

ALGORITHMS: dict[str, Optimiser] = {"theta-pso": theta_pso, "pso": pso, "ga": ga, "tlbo": tlbo, "de": de}

#: the algorithms that take ``params`` (inertia, c1, c2...)
TUNABLE = ("theta-pso", "pso")


def optimise(algorithm: str, f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
             progress: Progress | None = None, **params) -> OptResult:
    """Run ``algorithm`` (a key of :data:`ALGORITHMS`); ``params`` go to θ-PSO/PSO only."""
    try:
        fn = ALGORITHMS[algorithm]
    except KeyError:
        raise ValueError(f"unknown algorithm {algorithm!r} (one of {', '.join(ALGORITHMS)})") from None
    if algorithm not in TUNABLE:
        params = {}
    t0 = time.perf_counter()
    x, c, hist, evals = fn(f, lo, hi, x0, iterations, rng, progress=progress, **params)
    hist = np.minimum.accumulate(np.asarray(hist, float))
    return OptResult(algorithm, np.asarray(x, float), float(c), hist, int(evals), float(hist[0]),
                     time.perf_counter() - t0)
