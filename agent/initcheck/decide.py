"""The decision of Fig. 4.3 (thesis 4.3.3): each UAV's action c_i from the
shared picture, by the crossing, conflict and deadlock checks in priority
order (pure numpy). The rules and their safety argument are in the package
docstring (agent/initcheck).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence

import numpy as np

from .geometry import _remaining_routes, polyline_dist_matrix, route_length_m, route_piece
from .params import InitCheckError, InitParams
from .routes import _as_routes


class Reason(enum.Enum):
    """Why c_i has the value it has."""

    CLEAR = "clear"          # c=1: all checks pass (or already committed)
    ARRIVED = "arrived"      # c=0: at the slot
    CROSSING = "crossing"    # c=0: remaining route crosses a flying UAV's
    CONFLICT = "conflict"    # c=0: route enters a holding UAV's conflict region
    DEADLOCK = "deadlock"    # c=0: my slot is on another's route, or its slot on mine
    INACTIVE = "inactive"    # c=0: not an active member


@dataclasses.dataclass(frozen=True, slots=True)
class Decision:
    """One UAV's action: c (1 fly on, 0 hold), why, and who blocks it."""

    uav: int
    c: int
    reason: Reason
    blocking_uav: int | None
    rank: int
    remaining_time_s: float


def decide_all(pos_enu_m: np.ndarray, routes: Sequence[np.ndarray], speed_mps: np.ndarray,
               moving: np.ndarray, rank: np.ndarray, params: InitParams = InitParams(), *,
               active: np.ndarray | None = None,
               vel_enu_mps: np.ndarray | None = None) -> tuple[np.ndarray, list[Decision]]:
    """c (N,) int and one Decision per UAV, from the shared picture.

    pos_enu_m (N,3): current positions. routes: each UAV's full transfer route
    (K_i,3), ending at its slot. speed_mps (N,): cruise speeds. moving (N,)
    bool: c_j published in the previous round. rank (N,): from
    :func:`priority_order` at transfer start. active (N,) bool: members
    present (absent ones are obstacles at their last position and never
    block through their routes). vel_enu_mps (N,3): reported velocities,
    used only for holding UAVs in the short-horizon conflict check.
    """
    routes = _as_routes(routes)
    pos = np.asarray(pos_enu_m, dtype=float)
    n = len(routes)
    if pos.shape != (n, 3):
        raise InitCheckError(f"pos_enu_m: expected ({n}, 3), got {pos.shape}")
    speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), (n,))
    moving = np.broadcast_to(np.asarray(moving, dtype=bool), (n,))
    rank = np.asarray(rank)
    active = np.ones(n, bool) if active is None else np.broadcast_to(np.asarray(active, bool), (n,))
    if sorted(rank.tolist()) != list(range(n)):
        raise InitCheckError(f"rank must be a permutation of 0..{n - 1}, got {rank.tolist()}")
    d = params.clearance_m
    slots = np.array([r[-1] for r in routes])
    done = np.linalg.norm(pos - slots, axis=1) <= params.arrive_tol_m
    rem = _remaining_routes(routes, pos, done)
    remaining_t = np.array([route_length_m(r) for r in rem]) / speed

    # dist[k, j] between remaining routes, route k to position j, route j to slot k
    dist = polyline_dist_matrix(rem, rem + [p[None, :] for p in pos] + [s[None, :] for s in slots])
    path_path, path_pos, path_slot = dist[:, :n], dist[:, n:2 * n], dist[:, 2 * n:]

    order = np.argsort(rank, kind="stable")
    go = np.zeros(n, bool)
    reason = [Reason.CLEAR] * n
    blocker: list[int | None] = [None] * n
    for i in range(n):
        if not active[i]:
            reason[i] = Reason.INACTIVE
        elif done[i]:
            reason[i] = Reason.ARRIVED

    def first(mask: np.ndarray) -> int | None:
        hits = [int(j) for j in order if mask[j]]
        return hits[0] if hits else None

    candidates = active & ~done
    # rule 2 (Fig. 4.3): committed flyers keep their reservation (crossing among
    # them only on an inconsistent picture)
    for k in order:
        if candidates[k] and moving[k]:
            j = first(go & (path_path[k] < d))
            if j is None:
                go[k] = True
            else:
                reason[k], blocker[k] = Reason.CROSSING, j
    # rule 3 (Fig. 4.3): holders in rank order, under the crossing, deadlock and conflict checks of 4.3.3
    for k in order:
        if not candidates[k] or moving[k]:
            continue
        others = np.arange(n) != k
        j = first(go & (path_path[k] < d))
        if j is not None:
            reason[k], blocker[k] = Reason.CROSSING, j
            continue
        j = first(others & ~go & done & (path_pos[k] < d))
        if j is not None:  # the slot of an arrived UAV is on my route
            reason[k], blocker[k] = Reason.DEADLOCK, j
            continue
        j = first(others & ~go & (path_pos[k] < d))
        if j is not None:
            reason[k], blocker[k] = Reason.CONFLICT, j
            continue
        j = first(others & candidates & (path_slot[:, k] < d))
        if j is not None:  # my slot is on j's remaining route: let j pass first
            reason[k], blocker[k] = Reason.DEADLOCK, j
            continue
        go[k] = True

    # rule 4: short-horizon conflict, swept pieces in the next horizon_s at current speeds
    vel = np.zeros((n, 3)) if vel_enu_mps is None else np.asarray(vel_enu_mps, dtype=float)
    piece = []
    for j in range(n):
        if go[j]:
            piece.append(route_piece(rem[j], speed[j] * params.horizon_s))
        elif done[j] or not active[j]:
            piece.append(pos[j:j + 1])
        else:
            piece.append(np.vstack([pos[j], pos[j] + vel[j] * params.horizon_s]))
    near = polyline_dist_matrix(piece, piece) < d
    for k in order:
        if not go[k]:
            continue
        # against higher-ranked flyers and against every UAV that holds
        mask = (np.arange(n) != k) & near[k] & ((go & (rank < rank[k])) | ~go)
        j = first(mask)
        if j is not None:
            go[k] = False
            reason[k], blocker[k] = Reason.CONFLICT, j
            piece[k] = pos[k:k + 1]
            near[k] = near[:, k] = polyline_dist_matrix([piece[k]], piece)[0] < d
            near[k, k] = True

    c = go.astype(int)
    decisions = [Decision(i, int(c[i]), reason[i], blocker[i], int(rank[i]), float(remaining_t[i]))
                 for i in range(n)]
    return c, decisions


def decide(i: int, pos_enu_m: np.ndarray, routes: Sequence[np.ndarray], speed_mps: np.ndarray,
           moving: np.ndarray, rank: np.ndarray, params: InitParams = InitParams(), *,
           active: np.ndarray | None = None, vel_enu_mps: np.ndarray | None = None) -> Decision:
    """UAV i's own Decision (what the onboard agent calls at ~10 Hz); see :func:`decide_all`."""
    _, decisions = decide_all(pos_enu_m, routes, speed_mps, moving, rank, params,
                              active=active, vel_enu_mps=vel_enu_mps)
    return decisions[i]

