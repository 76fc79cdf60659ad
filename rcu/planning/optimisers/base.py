"""The template every optimiser of the planner follows, and what they share.

An optimiser is a function ``(f, lo, hi, x0, iterations, rng, *, progress,
**params) -> Run``:

* ``f``, the cost: vectorised, X (P, D) -> (P,); NaN counts as +inf;
* ``lo``, ``hi``: the box bounds (D,) of every decision variable;
* ``x0``: the initial population (P, D), the same for every algorithm;
* ``iterations``: the number of iterations after the initial population;
* ``rng``: the explicit ``np.random.Generator`` (no global RNG);
* ``progress(k, n, best)``: called after iteration k of n with the best cost so far;
* ``params``: the algorithm's own settings (θ-PSO and PSO only).

It returns a :class:`Run`: the best point, its cost, the best cost after the
initial population (index 0) and after each iteration, and the evaluations
made. The budget is P evaluations for the initial population plus P per
iteration for every algorithm, so the algorithms compare at equal cost.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np

Cost = Callable[[np.ndarray], np.ndarray]
Progress = Callable[[int, int, float], None]

#: a run has converged at the first iteration whose best cost is within this fraction of the final one
CONVERGED_REL = 1e-3


class Run(NamedTuple):
    """What an optimiser returns: best ``x`` (D,), its ``cost``, the best-so-far
    ``history`` (iterations + 1 values) and the ``evaluations`` made."""

    x: np.ndarray
    cost: float
    history: list[float]
    evaluations: int


class Optimiser(Protocol):
    """The optimiser template (see the module docstring)."""

    def __call__(self, f: Cost, lo: np.ndarray, hi: np.ndarray, x0: np.ndarray, iterations: int,
                 rng: np.random.Generator, *, progress: Progress | None = None, **params: object) -> Run: ...


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class OptResult:
    """Best particle ``x`` (D,), its ``cost``, best-so-far ``history`` (iterations + 1,),
    ``evaluations`` made, ``initial_cost`` (best of the initial population), ``elapsed_s``."""

    algorithm: str
    x: np.ndarray
    cost: float
    history: np.ndarray
    evaluations: int
    initial_cost: float
    elapsed_s: float

    @property
    def iterations_to_converge(self) -> int:
        """First iteration whose best cost is within 0.1 % of the final cost."""
        return iterations_to_converge(self.history)


def iterations_to_converge(history) -> int:
    """The first index of ``history`` within :data:`CONVERGED_REL` of its last value."""
    h = np.asarray(history, float)
    final = h[-1]
    if not np.isfinite(final):
        return len(h) - 1
    ok = np.abs(h - final) <= CONVERGED_REL * abs(final)
    return int(np.argmax(ok))


def safe_cost(c: np.ndarray) -> np.ndarray:
    """Costs with NaN as +inf (a NaN must never be the best)."""
    return np.where(np.isnan(c), np.inf, c)


def linear_inertia(inertia: tuple[float, float], k: int, iterations: int) -> float:
    """PSO's inertia weight at iteration k: from ``inertia[0]`` down to ``inertia[1]`` linearly."""
    return inertia[0] + (inertia[1] - inertia[0]) * k / max(iterations - 1, 1)
