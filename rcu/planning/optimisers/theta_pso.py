"""θ-PSO, the planner's default optimiser: angle-encoded PSO, eqs. (5.1)-(5.4).

One addition to the thesis, outside the update (5.1) itself: every
``restart_every`` iterations, a particle whose personal best has not
improved since the last check and is more than ``restart_rel`` worse than
the global best is stuck in a worse basin (on a site with rows of piers: a
worse gap). It restarts next to the global best (within ``restart_sigma``
rad per angle, at rest, its personal best forgotten), so it helps refine
the best corridor instead of idling. A restart costs no evaluation: the
particle is evaluated at its next move, as every other. ``restart_every =
0`` gives the thesis's θ-PSO.
"""

from __future__ import annotations

import numpy as np

from .base import Cost, Progress, Run, linear_inertia, safe_cost

#: defaults of the restart of stuck particles (module docstring)
RESTART_EVERY = 25
RESTART_REL = 0.02
RESTART_SIGMA_RAD = 0.02


def theta_to_x(theta, lo, hi) -> np.ndarray:
    """The mapping f of (5.1)/(5.4): x = ½[(x_max - x_min) sin θ + x_max + x_min]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return 0.5 * ((hi - lo) * np.sin(np.asarray(theta, float)) + hi + lo)


def theta_pso(f: Cost, lo, hi, x0, iterations: int, rng: np.random.Generator, *,
              inertia=(0.9, 0.4), c1: float = 1.5, c2: float = 1.5, restart_every: int = RESTART_EVERY,
              restart_rel: float = RESTART_REL, restart_sigma: float = RESTART_SIGMA_RAD,
              progress: Progress | None = None) -> Run:
    """Angle-encoded PSO (5.1): particles move in phase angle θ ∈ [-π/2, π/2]^D;
    positions are x = ½[(x_max - x_min) sin θ + x_max + x_min]. Inertia ``w``
    falls linearly from ``inertia[0]`` to ``inertia[1]``. Stuck particles
    restart next to the global best (module docstring)."""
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
    checked = pcost.copy()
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
        if restart_every and (k + 1) % restart_every == 0 and k + 1 < iterations:
            stuck = (pcost >= checked) & (pcost > (1 + restart_rel) * pcost[g])
            stuck[g] = False
            m = int(stuck.sum())
            if m:
                theta[stuck] = np.clip(pbest[g] + rng.normal(0.0, restart_sigma, (m, d)), -half, half)
                dtheta[stuck] = 0.0
                pbest[stuck], pcost[stuck] = theta[stuck], np.inf
            checked = pcost.copy()
        if progress:
            progress(k + 1, iterations, float(pcost[g]))
    return Run(pos(pbest[g]), float(pcost[g]), hist, n * (iterations + 1))
