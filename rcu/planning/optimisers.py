"""Population optimisers with one interface and one evaluation budget.

θ-PSO (5.1)-(5.4), the default; PSO (5.5); a real-coded GA; TLBO; and
scipy's ``differential_evolution``. Each takes a vectorised cost
``f(X (P, D)) -> (P,)``, box bounds, an initial population ``x0`` (P, D)
(the same for every algorithm), ``iterations`` and an explicit
``np.random.Generator``. The budget is P evaluations for the initial
population plus P per iteration, for every algorithm (TLBO's teacher and
learner phases each count as one iteration). The history holds the best
cost so far after the initial population (index 0) and after each iteration.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

Cost = Callable[[np.ndarray], np.ndarray]
Progress = Callable[[int, int, float], None]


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
    h = np.asarray(history, float)
    final = h[-1]
    if not np.isfinite(final):
        return len(h) - 1
    ok = np.abs(h - final) <= 1e-3 * abs(final)
    return int(np.argmax(ok))


def _safe(c: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(c), np.inf, c)


def theta_to_x(theta, lo, hi) -> np.ndarray:
    """The mapping f of (5.1)/(5.4): x = ½[(x_max - x_min) sin θ + x_max + x_min]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return 0.5 * ((hi - lo) * np.sin(np.asarray(theta, float)) + hi + lo)


def theta_pso(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
              inertia=(0.9, 0.4), c1: float = 1.5, c2: float = 1.5, progress: Progress | None = None):
    """Angle-encoded PSO (5.1): particles move in phase angle θ ∈ [-π/2, π/2]^D;
    positions are x = ½[(x_max - x_min) sin θ + x_max + x_min]. Inertia ``w``
    falls linearly from ``inertia[0]`` to ``inertia[1]``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    half = np.pi / 2
    theta = np.arcsin(np.clip((2 * np.asarray(x0, float) - hi - lo) / (hi - lo), -1, 1))
    dtheta = np.zeros_like(theta)

    def pos(th):
        return theta_to_x(th, lo, hi)                                # (5.1), third line

    cost = _safe(f(pos(theta)))
    pbest, pcost = theta.copy(), cost.copy()
    g = int(np.argmin(pcost))
    hist = [pcost[g]]
    n, d = theta.shape
    for k in range(iterations):
        w = inertia[0] + (inertia[1] - inertia[0]) * k / max(iterations - 1, 1)
        r1, r2 = rng.random((n, d)), rng.random((n, d))
        dtheta = w * dtheta + c1 * r1 * (pbest - theta) + c2 * r2 * (pbest[g] - theta)   # (5.1)
        dtheta = np.clip(dtheta, -half, half)
        theta = np.clip(theta + dtheta, -half, half)
        cost = _safe(f(pos(theta)))
        better = cost < pcost
        pbest[better], pcost[better] = theta[better], cost[better]
        g = int(np.argmin(pcost))
        hist.append(pcost[g])
        if progress:
            progress(k + 1, iterations, float(pcost[g]))
    return pos(pbest[g]), float(pcost[g]), hist, n * (iterations + 1)


def pso(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
        inertia=(0.9, 0.4), c1: float = 1.5, c2: float = 1.5, vmax_frac: float = 0.2,
        progress: Progress | None = None):
    """Conventional PSO (5.5) in position space, velocities clamped to ``vmax_frac``
    of the range and positions clipped to the box (the bounds (5.1) avoids)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    x = np.clip(np.asarray(x0, float), lo, hi)
    vmax = vmax_frac * (hi - lo)
    vel = np.zeros_like(x)
    cost = _safe(f(x))
    pbest, pcost = x.copy(), cost.copy()
    g = int(np.argmin(pcost))
    hist = [pcost[g]]
    n, d = x.shape
    for k in range(iterations):
        w = inertia[0] + (inertia[1] - inertia[0]) * k / max(iterations - 1, 1)
        r1, r2 = rng.random((n, d)), rng.random((n, d))
        vel = np.clip(w * vel + c1 * r1 * (pbest - x) + c2 * r2 * (pbest[g] - x), -vmax, vmax)   # (5.5)
        x = x + vel
        out = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        vel[out] = 0.0
        cost = _safe(f(x))
        better = cost < pcost
        pbest[better], pcost[better] = x[better], cost[better]
        g = int(np.argmin(pcost))
        hist.append(pcost[g])
        if progress:
            progress(k + 1, iterations, float(pcost[g]))
    return pbest[g].copy(), float(pcost[g]), hist, n * (iterations + 1)


def ga(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
       crossover: float = 0.9, mutation_sigma: float = 0.05, elite: int = 2,
       progress: Progress | None = None):
    """Real-coded GA: binary tournaments, BLX-0.5 crossover, Gaussian mutation
    (σ = ``mutation_sigma`` of the range, decaying), elitism of ``elite``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pop = np.clip(np.asarray(x0, float), lo, hi)
    cost = _safe(f(pop))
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
        ccost = _safe(f(child))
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
    return best_x, best_c, hist, n * (iterations + 1)


def tlbo(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
         progress: Progress | None = None):
    """Teaching-learning-based optimisation; the teacher and the learner phase each
    use P evaluations and count as one iteration."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pop = np.clip(np.asarray(x0, float), lo, hi)
    cost = _safe(f(pop))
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
        nc = _safe(f(new))
        better = nc < cost
        pop[better], cost[better] = new[better], nc[better]
        hist.append(float(cost.min()))
        if progress:
            progress(k + 1, iterations, hist[-1])
    i = int(np.argmin(cost))
    return pop[i].copy(), float(cost[i]), hist, n * (iterations + 1)


def de(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
       progress: Progress | None = None):
    """scipy.optimize.differential_evolution (best1bin), vectorised, deferred updating,
    started from ``x0``, no polishing and no early stop."""
    from scipy.optimize import differential_evolution

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    init = np.clip(np.asarray(x0, float), lo, hi)
    hist: list[float] = []
    state = {"k": 0, "evals": 0}

    def fun(xt):  # (D, S) -> (S,)
        xt = np.asarray(xt)
        state["evals"] += xt.shape[1] if xt.ndim == 2 else 1
        c = _safe(f(xt.T if xt.ndim == 2 else xt[None]))
        c = np.where(np.isfinite(c), c, 1e300)
        return c if xt.ndim == 2 else c[0]

    def cb(intermediate_result):
        state["k"] += 1
        hist.append(float(intermediate_result.fun))
        if progress:
            progress(state["k"], iterations, hist[-1])

    first = float(np.min(_safe(f(init))))   # for the history only; not part of DE's budget
    res = differential_evolution(fun, list(zip(lo, hi)), maxiter=iterations, init=init, polish=False,
                                 tol=0.0, atol=0.0, vectorized=True, updating="deferred",
                                 rng=rng, callback=cb)
    hist = [first] + hist
    while len(hist) < iterations + 1:   # scipy may stop early (it should not with tol=0)
        hist.append(hist[-1])
    return np.asarray(res.x, float), float(res.fun), hist, state["evals"]


ALGORITHMS: dict[str, Callable] = {"theta-pso": theta_pso, "pso": pso, "ga": ga, "tlbo": tlbo, "de": de}


def optimise(algorithm: str, f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
             progress: Progress | None = None, **params) -> OptResult:
    """Run ``algorithm`` (a key of :data:`ALGORITHMS`); ``params`` go to θ-PSO/PSO only."""
    try:
        fn = ALGORITHMS[algorithm]
    except KeyError:
        raise ValueError(f"unknown algorithm {algorithm!r} (one of {', '.join(ALGORITHMS)})") from None
    if algorithm not in ("theta-pso", "pso"):
        params = {}
    t0 = time.perf_counter()
    x, c, hist, evals = fn(f, lo, hi, x0, iterations, rng, progress=progress, **params)
    hist = np.minimum.accumulate(np.asarray(hist, float))
    return OptResult(algorithm, np.asarray(x, float), float(c), hist, int(evals), float(hist[0]),
                     time.perf_counter() - t0)
