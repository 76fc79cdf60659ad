"""Kinematic simulation of a transfer under the initialisation checks (pure
numpy): for tests, and for the planner to validate an initialisation."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .decide import decide_all
from .geometry import _EPS, point_along, route_length_m
from .params import InitCheckError, InitParams
from .routes import _as_routes, priority_order


@dataclasses.dataclass(frozen=True, slots=True)
class SimResult:
    """Outcome of :func:`simulate`. Times in s, positions ENU m."""

    t_s: np.ndarray            # (T,)
    pos_enu_m: np.ndarray      # (T, N, 3)
    c: np.ndarray              # (T-1, N) action applied in each step
    arrived_t_s: np.ndarray    # (N,) arrival time, inf if never
    min_sep_m: float           # smallest pairwise distance over the run (continuous per step)
    completed: bool

    @property
    def makespan_s(self) -> float:
        return float(self.arrived_t_s.max())


def _min_sep_over_step(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest pairwise distance (m) when every UAV moves linearly from a to b in one step."""
    n = len(a)
    iu, ju = np.triu_indices(n, 1)
    if len(iu) == 0:
        return float("inf")
    r0 = a[iu] - a[ju]
    dr = (b[iu] - b[ju]) - r0
    den = np.einsum("ij,ij->i", dr, dr)
    tau = np.clip(-np.einsum("ij,ij->i", r0, dr) / np.where(den > _EPS, den, 1.0), 0.0, 1.0)
    tau = np.where(den > _EPS, tau, 0.0)
    return float(np.linalg.norm(r0 + dr * tau[:, None], axis=1).min())


def simulate(routes: Sequence[np.ndarray], speed_mps: np.ndarray, params: InitParams = InitParams(),
             *, dt_s: float = 0.1, t_max_s: float | None = None,
             rank: np.ndarray | None = None) -> SimResult:
    """Kinematic transfer: every UAV runs :func:`decide_all` each step and flies its route at its speed.

    Stops when all have arrived or at t_max_s (default: the liveness bound
    sum L_i/v_i + (N+2)·dt). Separation is measured exactly for the linear
    motion within each step (corners within a step are cut by at most v·dt).
    """
    routes = _as_routes(routes)
    n = len(routes)
    speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), (n,)).copy()
    if np.any(speed <= 0):
        raise InitCheckError("speeds must be positive")
    lengths = np.array([route_length_m(r) for r in routes])
    if rank is None:
        rank = priority_order(routes, speed)
    if t_max_s is None:
        t_max_s = float((lengths / speed).sum() + (n + 2) * dt_s)
    s = np.zeros(n)
    pos = np.array([r[0] for r in routes])
    moving = np.zeros(n, bool)
    vel = np.zeros((n, 3))
    t_hist, pos_hist, c_hist = [0.0], [pos.copy()], []
    arrived = np.where(lengths <= params.arrive_tol_m, 0.0, np.inf)
    min_sep = _min_sep_over_step(pos, pos)
    t = 0.0
    while np.isinf(arrived).any() and t < t_max_s - 1e-9:
        c, _ = decide_all(pos, routes, speed, moving, rank, params, vel_enu_mps=vel)
        s = np.where(c == 1, np.minimum(lengths, s + speed * dt_s), s)
        new = np.array([point_along(routes[i], s[i]) for i in range(n)])
        min_sep = min(min_sep, _min_sep_over_step(pos, new))
        vel = (new - pos) / dt_s
        pos, moving, t = new, c.astype(bool), t + dt_s
        arrived = np.where(np.isinf(arrived) & (lengths - s <= params.arrive_tol_m), t, arrived)
        t_hist.append(t)
        pos_hist.append(pos.copy())
        c_hist.append(c)
    return SimResult(np.asarray(t_hist), np.asarray(pos_hist),
                     np.asarray(c_hist).reshape(-1, n), arrived, min_sep,
                     bool(np.isfinite(arrived).all()))
