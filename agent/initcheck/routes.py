"""Transfer routes and their order (pure numpy): layered routes that make the
precedence acyclic, the precedence relation itself, and the fixed priority
ranks of Fig. 4.3 (shortest remaining flight time ΔT_i first).

See the package docstring (agent/initcheck) for why layering guarantees liveness.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .geometry import polyline_dist_matrix, route_length_m
from .params import InitCheckError, InitParams

_LAYER_SLACK_M = 1e-3  # layers D + 1 mm apart (see layered_routes)
_NO_NEIGHBOUR_M = 1e9  # a UAV's horizontal distance to itself, out of the minimum


def _as_routes(routes: Sequence[np.ndarray]) -> list[np.ndarray]:
    out = []
    for i, r in enumerate(routes):
        r = np.asarray(r, dtype=float)
        if r.ndim != 2 or r.shape[1] != 3 or len(r) < 1 or not np.all(np.isfinite(r)):
            raise InitCheckError(f"route {i}: expected a finite (K>=1, 3) array, got shape {r.shape}")
        out.append(r)
    return out


def layered_routes(takeoff_enu_m: np.ndarray, slot_enu_m: np.ndarray,
                   params: InitParams = InitParams()) -> tuple[list[np.ndarray], np.ndarray]:
    """Transfer routes at altitude layers, and the layer altitudes h (N,) in m.

    UAV i climbs (autopilot takeoff) vertically from its take-off point T_i to
    (T_i.xy, h_i); its route is then (T_i.xy, h_i) -> (G_i.xy, h_i) -> G_i.
    Layers ascend with the slot altitude (ties by id), D + arrive_tol apart,
    the lowest that far above the highest slot and take-off, which makes the precedence acyclic
    (see the module docstring). The climb is conflict-free by itself because
    take-offs must be >= D apart horizontally and nobody is in the air yet.
    """
    t = np.asarray(takeoff_enu_m, dtype=float)
    g = np.asarray(slot_enu_m, dtype=float)
    if t.shape != g.shape or t.ndim != 2 or t.shape[1] != 3:
        raise InitCheckError(f"takeoff {t.shape} and slot {g.shape} must both be (N, 3)")
    d = params.clearance_m
    n = len(t)
    hxy = np.linalg.norm(t[:, None, :2] - t[None, :, :2], axis=2) + np.eye(n) * _NO_NEIGHBOUR_M
    if n and hxy.min() < d:
        i, j = np.unravel_index(np.argmin(hxy), hxy.shape)
        raise InitCheckError(f"take-offs {i} and {j} are {hxy[i, j]:.2f} m apart horizontally, need {d:.2f}")
    order = sorted(range(n), key=lambda i: (g[i, 2], i))
    # more than D: a UAV counts as arrived anywhere within arrive_tol of its
    # slot (short of it, i.e. above it, when it descends), and at exactly D a
    # slot under the lowest layer would be "on" that route or not by rounding
    step = d + params.arrive_tol_m + _LAYER_SLACK_M
    base = max(g[:, 2].max(), t[:, 2].max()) + step
    h = np.empty(n)
    for layer, i in enumerate(order):
        h[i] = base + layer * step
    routes = [np.array([[t[i, 0], t[i, 1], h[i]], [g[i, 0], g[i, 1], h[i]], g[i]]) for i in range(n)]
    return routes, h


def precedence(routes: Sequence[np.ndarray], params: InitParams = InitParams()) -> np.ndarray:
    """(N,N) bool: P[m, f] = UAV m must go before f on these (initial) routes.

    m's start lies within D of f's route (m must leave first), or f's slot
    lies within D of m's route (m must pass before f arrives).
    """
    routes = _as_routes(routes)
    d = params.clearance_m
    starts = [r[:1] for r in routes]
    slots = [r[-1:] for r in routes]
    start_in = polyline_dist_matrix(routes, starts) < d   # [f, m]: start of m near route f
    slot_on = polyline_dist_matrix(routes, slots) < d     # [m, f]: slot of f near route m
    p = start_in.T | slot_on
    np.fill_diagonal(p, False)
    return p


def precedence_is_acyclic(prec: np.ndarray) -> bool:
    """Whether the precedence relation has no cycle (then liveness is guaranteed)."""
    indeg = prec.sum(axis=0)
    ready = [i for i in range(len(prec)) if indeg[i] == 0]
    seen = 0
    while ready:
        m = ready.pop()
        seen += 1
        for f in np.nonzero(prec[m])[0]:
            indeg[f] -= 1
            if indeg[f] == 0:
                ready.append(int(f))
    return seen == len(prec)


def remaining_times_s(routes: Sequence[np.ndarray], speed_mps: np.ndarray) -> np.ndarray:
    """ΔT_i (s): remaining route length over cruise speed."""
    return np.array([route_length_m(r) for r in routes]) / np.asarray(speed_mps, dtype=float)


def priority_order(routes: Sequence[np.ndarray], speed_mps: np.ndarray) -> np.ndarray:
    """Rank (N,) int, 0 = highest priority, computed once at transfer start.

    Shorter initial remaining flight time ΔT_i first (Fig. 4.3), ties by
    lower id. Every agent computes it from the same plan, so from the same
    floats. Liveness does not depend on it (see the module docstring).
    """
    dt = remaining_times_s(_as_routes(routes), speed_mps)
    order = sorted(range(len(dt)), key=lambda i: (dt[i], i))
    rank = np.empty(len(dt), dtype=int)
    rank[order] = np.arange(len(dt))
    return rank

