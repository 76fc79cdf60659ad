"""Candidate corridors: the shortest 2-D paths around the obstacles, one per homotopy class.

Not in the thesis. Chapter 5 starts every particle at random between start
and target (section 5.2.4, step 4) and lets θ-PSO (5.1)-(5.4) find the gap
between obstacles. On a site with rows of piers the swarm commits to
whichever gap its first good particle found and never leaves it, so runs
end in different gaps with costs several per cent apart. We first
enumerate the corridors, then seed particles in each (pipeline.py): the
swarm still refines with the thesis's cost (5.6)-(5.15); only where the
particles start changes. A corridor that passes an IWP seeds twice: with
its waypoints spread along it, and with its spare waypoints gathered at the
IWP (:func:`gathered`, for the reconfiguration term J_R, 6.5).

The enumeration works on the horizontal plane. Each obstacle that the
formation cannot overfly within the altitude band (its top plus the
inflation above the band's ceiling) is a circle of radius
r^S = r_k + r_F + r_Q + margin (5.9), the cost's own safe radius, approximated
from outside by a regular polygon. The nodes are start, target, the
polygon vertices outside every other circle and inside the search box, and
the candidate IWPs (an edge to an IWP clears the obstacles with the IWP
shape's r_F instead, as the cost does in the IWP's corridor). Edges join
nodes that see each other past every circle; an edge from the start, the
target or an IWP clears each circle only as far as that node itself does
(a start next to a pier, a gap the IWP's shape passes only just, as the
cost allows: the IWP sits where the passage is widest).

A homotopy class is told apart by the side on which the path passes each
obstacle lying between start and target along the start->target axis: the
side of the perpendicular through the obstacle's centre that the path
crosses. Forcing an obstacle to be passed on its left removes the edges
that cross the perpendicular's right half (and vice versa), so the shortest
path under a set of side constraints is one Dijkstra on a masked graph.
Lawler's partition over the side vector of each found path gives the k
shortest paths in distinct classes, best first.
"""

from __future__ import annotations

import dataclasses
import heapq

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .cost import view_limits

#: polygon sides per obstacle circle
POLYGON_SIDES = 8
#: the polygon's inscribed circle is this much larger than r^S, so its edges clear the circle
POLYGON_SLACK = 1.03
#: corridors at most this much longer than the shortest are kept (longer ones only waste particles)
MAX_DETOUR_FRAC = 0.05
#: corridors returned by default
DEFAULT_CORRIDORS = 6
#: a point this close to a circle (m) still sees past it (rounding of the polygon vertices)
EDGE_TOL_M = 1e-6
#: start, target and IWPs are this far (m) outside every circle their edges are tested against
NODE_CLEAR_M = 1e-3
#: points per leg at which a corridor seed's view limits are evaluated
VIEW_SAMPLES_PER_LEG = 21


@dataclasses.dataclass(frozen=True, slots=True)
class Corridor:
    """One candidate corridor: the horizontal polyline ``xy`` (N, 2) ENU m from start
    to target, its ``length_m`` and the side it passes each obstacle on
    (``sides`` (K,): +1 left of the start->target axis, -1 right, 0 not between
    start and target, not blocking, or both)."""

    xy: np.ndarray
    length_m: float
    sides: tuple[int, ...]


def blocking(centers_r: np.ndarray, heights: np.ndarray, z_top: float) -> np.ndarray:
    """Which obstacles the formation cannot overfly below ``z_top`` (m): (K,) bool, for
    inflated radii ``centers_r`` (K,) and tops ``heights`` (K,)."""
    return np.asarray(heights, float) + np.asarray(centers_r, float) > z_top


def _seg_clear(a: np.ndarray, b: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Segments a->b (..., 2) against circles c (K, 2), r (K,) or (..., K): clear of all, (...,) bool."""
    d = b - a
    dd = np.maximum(np.sum(d * d, axis=-1), 1e-12)[..., None]
    ac = c - a[..., None, :]
    t = np.clip((ac[..., 0] * d[..., None, 0] + ac[..., 1] * d[..., None, 1]) / dd, 0.0, 1.0)
    px = a[..., None, 0] + t * d[..., None, 0] - c[:, 0]
    py = a[..., None, 1] + t * d[..., None, 1] - c[:, 1]
    return np.all(px * px + py * py >= (r - EDGE_TOL_M) ** 2, axis=-1)


def enumerate_corridors(start_xy, target_xy, centers, radii_s, lo_xy, hi_xy, *, z_block=None,
                        iwp_xy=None, iwp_radii_s=None, k: int = DEFAULT_CORRIDORS,
                        max_detour: float = MAX_DETOUR_FRAC) -> list[Corridor]:
    """Up to ``k`` shortest corridors in distinct homotopy classes, shortest first.

    ``centers`` (K, 2) and ``radii_s`` (K,) are the obstacle circles inflated to the
    cost's safe radius (m); ``z_block`` (K,) bool selects the ones that block
    (default all); ``lo_xy``, ``hi_xy`` bound the nodes. ``iwp_xy`` (M, 2) are IWPs
    and ``iwp_radii_s`` (M, K) the circles an edge to IWP m must clear. Only
    corridors at most ``max_detour`` longer than the shortest are returned; none
    when start and target do not see each other through any gap.
    """
    s0, s1 = np.asarray(start_xy, float), np.asarray(target_xy, float)
    c_all, r_all = np.asarray(centers, float).reshape(-1, 2), np.asarray(radii_s, float)
    blk = np.ones(len(r_all), bool) if z_block is None else np.asarray(z_block, bool)
    c, r = c_all[blk], r_all[blk]
    axis = s1 - s0
    dist = float(np.hypot(*axis))
    u = axis / max(dist, 1e-12)
    nrm = np.array([-u[1], u[0]])                                    # left of the axis
    # Vertices half a step off the perpendicular through the centre (no vertex on a side ray).
    step = 2 * np.pi / POLYGON_SIDES
    ang = np.arctan2(u[1], u[0]) + np.pi / 2 + step / 2 + step * np.arange(POLYGON_SIDES)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1) * (POLYGON_SLACK / np.cos(np.pi / POLYGON_SIDES))
    verts = (c[:, None, :] + r[:, None, None] * ring[None]).reshape(-1, 2)
    if len(verts):
        dv = np.hypot(verts[:, None, 0] - c[:, 0], verts[:, None, 1] - c[:, 1])
        ok = np.all(dv >= r - EDGE_TOL_M, axis=1)
        ok &= np.all((verts >= np.asarray(lo_xy)[:2]) & (verts <= np.asarray(hi_xy)[:2]), axis=1)
        verts = verts[ok]
    iw = np.zeros((0, 2)) if iwp_xy is None else np.asarray(iwp_xy, float).reshape(-1, 2)
    nodes = np.vstack([s0, s1, verts, iw])
    n, n_iwp = len(nodes), len(iw)
    a = np.broadcast_to(nodes[:, None], (n, n, 2))
    b = np.broadcast_to(nodes[None, :], (n, n, 2))
    # The circles an edge clears: r^S, or for an edge to an IWP its shape's (iwp_radii_s); and
    # start, target and IWPs may lie inside a circle (a start next to a pier), so an edge from
    # one clears each circle only as far as the node itself does.
    cap = np.broadcast_to(r, (n, len(r))).copy()
    if n_iwp:
        cap[n - n_iwp:] = np.asarray(iwp_radii_s, float).reshape(n_iwp, -1)[:, blk]
    special = np.r_[0, 1, np.arange(n - n_iwp, n)].astype(int)
    to_c = np.hypot(nodes[special, None, 0] - c[:, 0], nodes[special, None, 1] - c[:, 1])
    cap[special] = np.minimum(cap[special], to_c - NODE_CLEAR_M)
    vis = _seg_clear(a, b, c, np.minimum(cap[:, None, :], cap[None, :, :]))
    np.fill_diagonal(vis, False)
    graph = csr_matrix(np.where(vis, np.hypot(a[..., 0] - b[..., 0], a[..., 1] - b[..., 1]), 0.0))
    rows = np.repeat(np.arange(n), np.diff(graph.indptr))                 # the edge of each graph.data
    cols = graph.indices

    # Side rays: the perpendicular to the axis through each obstacle between start and target.
    sk = (c - s0) @ u
    wk = (c - s0) @ nrm
    rel = np.flatnonzero((sk > 0) & (sk < dist))
    rel = rel[np.argsort(sk[rel])]
    sn, wn = (nodes - s0) @ u, (nodes - s0) @ nrm
    cross_left, cross_right, edges_left, edges_right = {}, {}, {}, {}
    for kk in rel:
        above = sn >= sk[kk]
        crosses = above[:, None] != above[None, :]
        with np.errstate(invalid="ignore", divide="ignore"):
            wc = wn[:, None] + (wn[None, :] - wn[:, None]) * (sk[kk] - sn[:, None]) / (sn[None, :] - sn[:, None])
        cross_left[kk] = crosses & (wc > wk[kk])
        cross_right[kk] = crosses & (wc <= wk[kk])
        edges_left[kk] = np.flatnonzero(cross_left[kk][rows, cols])
        edges_right[kk] = np.flatnonzero(cross_right[kk][rows, cols])

    def solve(cons: dict[int, int]):
        data = graph.data.copy()
        for kk, side in cons.items():
            data[edges_right[kk] if side > 0 else edges_left[kk]] = np.inf
        g = csr_matrix((data, graph.indices, graph.indptr), shape=graph.shape)
        d, pred = dijkstra(g, directed=False, indices=0, return_predecessors=True)
        if not np.isfinite(d[1]):
            return None
        path, j = [1], 1
        while j != 0:
            j = int(pred[j])
            path.append(j)
        return float(d[1]), path[::-1]

    def sides_of(path) -> dict[int, int]:
        out = {}
        for kk in rel:
            ss = {1 if cross_left[kk][i, j] else -1 for i, j in zip(path[:-1], path[1:])
                  if cross_left[kk][i, j] or cross_right[kk][i, j]}
            out[int(kk)] = ss.pop() if len(ss) == 1 else 0
        return out

    first = solve({})
    if first is None:
        return []
    heap = [(first[0], 0, {}, first[1])]
    count, found, seen = 1, [], set()
    while heap and len(found) < k:
        length, _, cons, path = heapq.heappop(heap)
        if length > (1 + max_detour) * first[0]:
            break
        sides = sides_of(path)
        key = tuple(sorted(sides.items()))
        if key not in seen:
            seen.add(key)
            full = np.zeros(len(r_all), int)
            full[np.flatnonzero(blk)[list(sides)]] = list(sides.values())
            found.append(Corridor(nodes[path].copy(), length, tuple(int(x) for x in full)))
        fixed = dict(cons)
        for kk in rel:
            kk = int(kk)
            if kk in cons or sides[kk] == 0:
                continue
            sol = solve(fixed | {kk: -sides[kk]})
            if sol is not None:
                heapq.heappush(heap, (sol[0], count, fixed | {kk: -sides[kk]}, sol[1]))
                count += 1
            fixed[kk] = sides[kk]
    return found


def resample(xy: np.ndarray, v: int) -> np.ndarray:
    """``v`` interior points (v, D) along polyline ``xy`` (N, D): its corners first (so the
    chords do not cut the obstacle polygons), the rest spread over the legs by length."""
    xy = np.asarray(xy, float)
    corners = xy[1:-1]
    legs = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    if len(corners) > v:
        s = np.r_[0.0, np.cumsum(legs)]
        q = np.arange(1, v + 1) / (v + 1) * s[-1]
        return np.column_stack([np.interp(q, s, xy[:, i]) for i in range(xy.shape[1])])
    extra = v - len(corners)
    share = legs / max(legs.sum(), 1e-12) * extra
    per = np.floor(share).astype(int)
    for i in np.argsort(per - share)[: extra - per.sum()]:
        per[i] += 1
    out = []
    for i, m in enumerate(per):
        f = np.arange(1, m + 1)[:, None] / (m + 1)
        out.append(xy[i] + f * (xy[i + 1] - xy[i]))
        if i < len(corners):
            out.append(corners[i][None])
    return np.vstack(out)


def for_cost(cm, k: int = DEFAULT_CORRIDORS) -> list[Corridor]:
    """The corridors of a :class:`~rcu.planning.cost.CostModel` ``cm``: its obstacles
    inflated to r^S = r_k + r_F + r_q (5.9), blocking when the formation cannot
    pass over them below the band's ceiling (or the start's or target's altitude)."""
    r_s = cm.radii + cm.r_q + cm.r_f
    z_top = max(cm.z_band[1], float(cm.start[2]), float(cm.target[2]))
    iwp_r = None
    if len(cm.iwp_xy):
        iwp_r = cm.radii[None] + cm.r_q + np.minimum(cm.r_f, cm.iwp_r_f)[:, None]
    return enumerate_corridors(cm.start[:2], cm.target[:2], cm.centers, r_s, cm.lo[:2], cm.hi[:2],
                               z_block=blocking(r_s, cm.heights, z_top), iwp_xy=cm.iwp_xy, iwp_radii_s=iwp_r, k=k)


def monotone(cm, x) -> np.ndarray:
    """Particle ``x`` (3v,) without doubling back: waypoints whose progress along
    start->target falls below an earlier kept one's or passes the target's
    projection are dropped, and the rest resampled to v waypoints (corners kept)."""
    path = cm.full_path(np.asarray(x, float))
    u = cm.target[:2] - cm.start[:2]
    d = float(np.linalg.norm(u))
    s = (path[:, :2] - cm.start[:2]) @ (u / max(d, 1e-12))
    keep, last = [0], 0.0
    for i in range(1, len(path) - 1):
        if last <= s[i] <= d:
            keep.append(i)
            last = s[i]
    keep.append(len(path) - 1)
    return cm.encode(np.clip(resample(path[keep], cm.waypoints), cm.lo, cm.hi))


def waypoints(cm, corridor: Corridor) -> np.ndarray:
    """The corridor as ``cm.waypoints`` free waypoints (v, 3): corners kept, altitude
    linear in arc length from the start's to the target's, clipped to the altitude
    band (J3, 5.15), to the view limits where a waypoint is in front of a surface
    to inspect (J_V, cost.view_limits) and to the search box."""
    return _with_altitudes(cm, resample(corridor.xy, cm.waypoints))


def gathered(cm, corridor: Corridor) -> np.ndarray | None:
    """The corridor with its spare waypoints at the IWPs it passes, (v, 3), or None
    when it passes none within the IWP's zone (``iwp_zone_m``) or has no spare
    waypoint. The corners are kept; the other v - corners waypoints all sit on
    the corridor where it comes closest to those IWPs, shared out evenly, in
    order of arc length. Why: J_R (6.5) averages the distance to the IWPs over
    the segment nodes, and every leg has ``segments_per_leg`` of them, so a
    leg that starts and ends at the IWP puts that many nodes on it; the
    optimisers reach such paths only slowly from evenly spaced waypoints.
    Altitudes as :func:`waypoints`."""
    xy = np.asarray(corridor.xy, float)
    legs = np.diff(xy, axis=0)
    s = np.r_[0.0, np.cumsum(np.hypot(legs[:, 0], legs[:, 1]))]
    spots = []
    for q, zone in zip(np.asarray(cm.iwp_xy, float).reshape(-1, 2), cm.iwp_zone_m):
        t = np.clip(np.einsum("ij,ij->i", q - xy[:-1], legs) / np.maximum(np.einsum("ij,ij->i", legs, legs), 1e-12),
                    0.0, 1.0)
        foot = xy[:-1] + t[:, None] * legs                               # nearest point of each leg
        dist = np.hypot(*(foot - q).T)
        i = int(np.argmin(dist))
        if dist[i] <= zone:
            spots.append((float(s[i] + t[i] * (s[i + 1] - s[i])), foot[i]))
    corners = [(float(s[i]), xy[i]) for i in range(1, len(xy) - 1)]
    spare = cm.waypoints - len(corners)
    if not spots or spare <= 0:
        return None
    share = [spare // len(spots) + (j < spare % len(spots)) for j in range(len(spots))]
    pts = sorted(corners + [sp for sp, k in zip(spots, share) for _ in range(k)], key=lambda a: a[0])
    return _with_altitudes(cm, np.array([p for _, p in pts]))


def _with_altitudes(cm, xy: np.ndarray) -> np.ndarray:
    """Free waypoints (v, 3) at horizontal positions ``xy`` (v, 2): altitude linear in arc
    length from the start's to the target's, clipped to the altitude band (J3, 5.15), to
    the view limits (J_V) and to the search box."""
    full = np.vstack([cm.start[:2], xy, cm.target[:2]])
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(full, axis=0).T))]
    z = cm.start[2] + (cm.target[2] - cm.start[2]) * s[1:-1] / max(s[-1], 1e-12)
    z = np.clip(z, *cm.z_band)
    if len(cm.view_bands):
        z = _view_altitudes(cm, full, np.r_[cm.start[2], z, cm.target[2]])[1:-1]
    return np.clip(np.column_stack([xy, z]), cm.lo, cm.hi)


def _view_altitudes(cm, full_xy: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Altitudes ``z`` (N,) of the polyline ``full_xy`` (N, 2), its free vertices
    (not the first and last) moved into the view limits of the legs they bound:
    each leg's limits are the tightest over its points in a view zone
    (cost.view_limits), so the straight leg between two such vertices stays in
    them (the distance to a surface, hence the limits, barely changes along it)."""
    z = np.array(z, float)
    for i in range(len(full_xy) - 1):
        f = np.linspace(0.0, 1.0, VIEW_SAMPLES_PER_LEG)[:, None]
        pts = np.column_stack([full_xy[i] + f * (full_xy[i + 1] - full_xy[i]), np.zeros(len(f))])
        lo, hi = -np.inf, np.inf
        for zone, zl, zh in view_limits(pts, cm.view_bands, cm.z_band):
            if zone.any():
                lo, hi = max(lo, float(zl[zone].max())), min(hi, float(zh[zone].min()))
        if lo > hi:
            lo = hi = 0.5 * (lo + hi)
        for j in (i, i + 1):
            if 0 < j < len(z) - 1:
                z[j] = float(np.clip(z[j], lo, hi))
    return z
