"""Formation initialisation checks: each UAV's binary action c_i (thesis 4.3.3, Fig. 4.3).

Every UAV flies from the point it climbed to after take-off to its formation
slot along a transfer route (a polyline in the site ENU frame, metres). At
~10 Hz each agent evaluates :func:`decide` on the shared picture (all members'
positions, routes, speeds and last published c_j) and flies on (c_i = 1) or
holds (c_i = 0). Every agent runs the same pure function on the same picture,
so they all compute the same action vector; :func:`decide_all` returns it.

Clearance. D = 2·r_Q + margin (6.1 asks d(P_m, P_n) >= 2·r_Q; the margin
absorbs tracking error). "Tube" of a path = points within D of it.

The three checks of 4.3.3, as used here (``rem_k`` = the remaining route of
UAV k, from its current position to its slot):

* crossing: ``rem_k`` comes within D of the remaining route of a UAV that is
  already flying (it holds a reservation of its whole remaining tube);
* conflict: ``rem_k`` enters the conflict region (ball of radius D) of a UAV
  that is holding position; and, as a short-horizon safety net, the pieces of
  route both UAVs sweep in the next ``horizon_s`` at their current speeds
  (holding UAVs: at their reported velocity) come within D of each other;
* deadlock: k's slot lies within D of the remaining route of a UAV that has
  not yet passed it (arriving would wall that UAV in), or ``rem_k`` enters the
  slot of a UAV that has already arrived there.

Decision rule (Fig. 4.3, made deterministic and non-preemptive):

1. Priority. Once, at transfer start, :func:`priority_order` ranks the UAVs
   by their initial remaining flight time ΔT_i (shorter first, Fig. 4.3),
   ties broken by id. The order is fixed for the whole transfer, so it
   cannot flip-flop as the ΔT_i change. It decides who goes when two waiting
   UAVs' tubes meet; the deadlock and conflict checks override it where the
   geometry demands another order (a quicker UAV whose slot lies on a slower
   one's route waits for it; a UAV parked on a higher-ranked one's route
   leaves first).
2. Committed UAVs (c_j = 1 last round, not yet arrived) keep flying: their
   tubes were checked when they started and only shrink as they progress.
3. Holding UAVs are considered in rank order; UAV k starts iff it passes the
   crossing check against every flying UAV (including those started earlier
   in this round), the conflict check against every UAV that stays put, and
   the deadlock check against every unfinished UAV.
4. The short-horizon conflict check is applied to every UAV allowed to fly;
   in a consistent picture it never fires (its pieces lie inside the checked
   tubes); it is there for stale or inconsistent pictures.

Safety (any routes, starts and slots pairwise >= D apart, a consistent
picture, UAVs on their routes): flying UAVs have
pairwise disjoint tubes (each starter checks against all flyers, and tubes
only shrink), and no flyer's tube contains a holding or arrived UAV (checked
at start; a holder only moves once it has checked the flyers' tubes; an
arrived UAV is at the end of a route that was checked). Flyers stay on their
routes and holders stay put, so every pair stays >= D > 2·r_Q apart during
the step as well as at its ends.

Liveness. Let the precedence relation (:func:`precedence`) be "m before f"
when m's start lies in f's initial tube (m must leave first) or f's slot lies
in m's initial tube (m must pass first). If it is acyclic (which
:func:`layered_routes` guarantees), then for any fixed rank: suppose nobody
is flying. Committed UAVs never stop (the checks that could stop them only
fire on an inconsistent picture), so every unfinished UAV is still at its
start with its initial route. Let f be an unfinished UAV with no unfinished
predecessor (it exists: the relation is acyclic). If no UAV ranked above f
starts this round, f passes all checks: no flyer to cross; no holder's start
in its tube (that holder would precede f); no arrived UAV's slot in its tube
(that UAV could not have arrived while f's unchanged route still ran through
its slot: deadlock check); its own slot on no unfinished route (that UAV
would precede f). So some UAV starts. Hence at every step at least one UAV
flies at full speed, every flyer reaches its slot, and the transfer ends
within sum_i L_i / v_i + N·dt. Two UAVs never both wait forever, and two UAVs
whose tubes meet never both fly.

After an external hold mid-transfer (HOLD command, failsafe) the picture is
arbitrary: safety still holds, liveness needs the precedence of the
*remaining* routes (:func:`remaining_route`) to be acyclic; a UAV stopped on
another's route with its own slot on that route too is a true deadlock of
the fixed routes and needs new routes (e.g. :func:`layered_routes` from the
current positions after a vertical separation).

Straight routes can have a cyclic precedence (a head-on swap at one altitude:
each start lies on the other's route). Then the rule still keeps everyone
apart but may stop for good; :func:`precedence_is_acyclic` lets the planner
reject such routes, and :func:`layered_routes` builds routes that avoid it:
UAV layers h_i ascending in slot altitude (then id), spaced D + arrive_tol
(+ 1 mm) apart and that far above the highest slot; route = (T.xy, h_i) ->
(G.xy, h_i) -> G. Horizontal legs are then > D from every other layer, start
and slot, also from a UAV that has arrived anywhere within arrive_tol of its
slot (spacing them only D apart left, with slots stacked in z, an arrived
UAV sitting arrive_tol above its slot on a lower layer's route: a deadlock
hypothesis found), and the only
precedences left are "lower slot first" and "lower layer leaves first", both
along the layer order, hence acyclic.

API. At transfer start: ``routes`` (from the plan or :func:`layered_routes`),
``rank = priority_order(routes, speed_mps)``. Each round:
``decide(i, pos_enu_m, routes, speed_mps, moving, rank, params, active=...,
vel_enu_mps=...) -> Decision(uav, c, reason, blocking_uav, rank,
remaining_time_s)``; ``decide_all`` gives c (N,) and every Decision.
:func:`simulate` runs kinematic agents on it (for tests and for the planner to
validate an initialisation). On real vehicles, ``arrive_tol_m`` must cover the
autopilot's settling error and ``margin_m`` its tracking error plus speed
times state latency.

Pure numpy; no I/O, no asyncio.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence

import numpy as np

_EPS = 1e-12
_LAYER_SLACK_M = 1e-3  # layers D + 1 mm apart (see layered_routes)


class InitCheckError(ValueError):
    """Inputs of the initialisation checks are malformed or unsafe."""


class Reason(enum.Enum):
    """Why c_i has the value it has."""

    CLEAR = "clear"          # c=1: all checks pass (or already committed)
    ARRIVED = "arrived"      # c=0: at the slot
    CROSSING = "crossing"    # c=0: remaining route crosses a flying UAV's
    CONFLICT = "conflict"    # c=0: route enters a holding UAV's conflict region
    DEADLOCK = "deadlock"    # c=0: my slot is on another's route, or its slot on mine
    INACTIVE = "inactive"    # c=0: not an active member


@dataclasses.dataclass(frozen=True, slots=True)
class InitParams:
    """Parameters of the checks. Lengths in m, times in s."""

    r_q_m: float = 0.5          # UAV radius including propellers (r_Q)
    margin_m: float = 0.5       # extra clearance for tracking error
    arrive_tol_m: float = 0.05  # at the slot when closer than this
    horizon_s: float = 0.2      # short-horizon conflict prediction (>= call period)

    @property
    def clearance_m(self) -> float:
        """D = 2·r_Q + margin (6.1 plus margin)."""
        return 2.0 * self.r_q_m + self.margin_m


@dataclasses.dataclass(frozen=True, slots=True)
class Decision:
    """One UAV's action: c (1 fly on, 0 hold), why, and who blocks it."""

    uav: int
    c: int
    reason: Reason
    blocking_uav: int | None
    rank: int
    remaining_time_s: float


# ---------------------------------------------------------------- geometry

def seg_seg_dist(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance (m) between segments [p1,q1] and [p2,q2], broadcast over leading axes.

    Degenerate segments (p == q) are points. Closest points of two segments
    (Ericson, Real-Time Collision Detection, 5.1.9).
    """
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = (d1 * d1).sum(-1)
    e = (d2 * d2).sum(-1)
    f = (d2 * r).sum(-1)
    c = (d1 * r).sum(-1)
    b = (d1 * d2).sum(-1)
    a_ok = a > _EPS
    e_ok = e > _EPS
    a_s = np.where(a_ok, a, 1.0)
    e_s = np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > _EPS * np.maximum(a * e, _EPS),
                 np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_s
    s = np.where(t < 0.0, np.clip(-c / a_s, 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / a_s, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # first segment a point: closest point on the second to it
    s = np.where(a_ok, s, 0.0)
    t = np.where(a_ok, t, np.clip(f / e_s, 0.0, 1.0))
    # second segment a point: closest point on the first to it
    t = np.where(e_ok, t, 0.0)
    s = np.where(e_ok, s, np.where(a_ok, np.clip(-c / a_s, 0.0, 1.0), 0.0))
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.sqrt((diff * diff).sum(-1))


def _segments(polys: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack polylines into segments (M,3),(M,3) and the start index of each polyline's run."""
    ps, qs, starts = [], [], []
    for poly in polys:
        starts.append(sum(len(x) for x in ps))
        if len(poly) == 1:
            ps.append(poly[:1])
            qs.append(poly[:1])
        else:
            ps.append(poly[:-1])
            qs.append(poly[1:])
    return np.concatenate(ps), np.concatenate(qs), np.asarray(starts)


def polyline_dist_matrix(a: Sequence[np.ndarray], b: Sequence[np.ndarray]) -> np.ndarray:
    """(len(a), len(b)) matrix of distances (m) between polylines (a point is a 1-vertex polyline)."""
    pa, qa, sa = _segments(a)
    pb, qb, sb = _segments(b)
    d = seg_seg_dist(pa[:, None, :], qa[:, None, :], pb[None, :, :], qb[None, :, :])
    d = np.minimum.reduceat(d, sa, axis=0)
    return np.minimum.reduceat(d, sb, axis=1)


def route_length_m(route: np.ndarray) -> float:
    """Length (m) of a polyline."""
    return float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())


def point_along(route: np.ndarray, s_m: float) -> np.ndarray:
    """Point (m) at arc length s_m along a polyline (clamped to its ends)."""
    seg = np.diff(route, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    for k, length in enumerate(lens):
        if s_m <= length and length > _EPS:
            return route[k] + seg[k] * (s_m / length)
        s_m -= length
    return route[-1].copy()


def remaining_route(route: np.ndarray, pos_enu_m: np.ndarray, tol_m: float = 1e-6) -> np.ndarray:
    """Remaining polyline from pos (projected onto the route) to its end.

    The segment nearest to pos is taken; among near-ties (within tol_m) the
    later one, since progress along a transfer route only increases.
    """
    if len(route) == 1:
        return np.vstack([pos_enu_m, route[-1]])
    d = seg_seg_dist(route[:-1], route[1:], pos_enu_m[None, :], pos_enu_m[None, :])
    k = int(np.nonzero(d <= d.min() + tol_m)[0].max())
    return np.vstack([pos_enu_m[None, :], route[k + 1:]])


def _remaining_routes(routes: list[np.ndarray], pos: np.ndarray, done: np.ndarray,
                      tol_m: float = 1e-6) -> list[np.ndarray]:
    """:func:`remaining_route` for every UAV in one vectorised distance call (arrived: the slot)."""
    multi = [i for i, r in enumerate(routes) if len(r) > 1 and not done[i]]
    out = [routes[i][-1:] if done[i] else np.vstack([pos[i], routes[i][-1]]) for i in range(len(routes))]
    if not multi:
        return out
    p = np.concatenate([routes[i][:-1] for i in multi])
    q = np.concatenate([routes[i][1:] for i in multi])
    owner = np.concatenate([[i] * (len(routes[i]) - 1) for i in multi])
    d = seg_seg_dist(p, q, pos[owner], pos[owner])
    start = 0
    for i in multi:
        di = d[start:start + len(routes[i]) - 1]
        start += len(routes[i]) - 1
        k = int(np.nonzero(di <= di.min() + tol_m)[0].max())
        out[i] = np.vstack([pos[i][None, :], routes[i][k + 1:]])
    return out


def route_piece(rem: np.ndarray, length_m: float) -> np.ndarray:
    """The first length_m metres of a polyline, as a polyline."""
    pts = [rem[0]]
    left = length_m
    for a, b in zip(rem[:-1], rem[1:]):
        seg = float(np.linalg.norm(b - a))
        if seg >= left:
            pts.append(a + (b - a) * (left / seg) if seg > _EPS else b)
            return np.asarray(pts)
        pts.append(b)
        left -= seg
    return np.asarray(pts)


# ---------------------------------------------------------------- routes and order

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
    hxy = np.linalg.norm(t[:, None, :2] - t[None, :, :2], axis=2) + np.eye(n) * 1e9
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


# ---------------------------------------------------------------- the decision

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
    # committed flyers keep their reservation (crossing among them only on an inconsistent picture)
    for k in order:
        if candidates[k] and moving[k]:
            j = first(go & (path_path[k] < d))
            if j is None:
                go[k] = True
            else:
                reason[k], blocker[k] = Reason.CROSSING, j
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

    # short-horizon conflict: swept pieces in the next horizon_s at current speeds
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


# ---------------------------------------------------------------- kinematic simulation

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
