"""Geometry of transfer routes (pure: numpy, and scalar math where the control
loop runs it per tick on a few 3-vectors): distances between segments and
polylines, lengths, points along a route, the remaining route from a position.

Positions in the site ENU frame, metres; a route is a (K, 3) polyline.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

_EPS = 1e-12  # squared lengths below this are degenerate (a segment that is a point)
#: positions closer than this to two route segments count as on both; the later one is taken, m
NEAR_TIE_M = 1e-6


def seg_seg_dist(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance (m) between segments [p1,q1] and [p2,q2], broadcast over leading axes.

    Degenerate segments (p == q) are points. Closest points of two segments
    (Ericson, Real-Time Collision Detection, 5.1.9). Ufuncs called directly (no np.clip,
    no ndarray.sum): the control loop runs this at every tick of the initialisation.
    """
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    f = _dot(d2, r)
    c = _dot(d1, r)
    b = _dot(d1, d2)
    a_ok = a > _EPS
    e_ok = e > _EPS
    a_s = _where(a_ok, a, 1.0)
    e_s = _where(e_ok, e, 1.0)
    ae = a * e
    denom = ae - b * b
    s = _where(denom > _EPS * _maximum(ae, _EPS),
               _clip01((b * f - c * e) / _where(denom > 0, denom, 1.0)), 0.0)
    t = (b * s + f) / e_s
    s = _where(t < 0.0, _clip01(-c / a_s), _where(t > 1.0, _clip01((b - c) / a_s), s))
    t = _clip01(t)
    # first segment a point: closest point on the second to it
    s = _where(a_ok, s, 0.0)
    t = _where(a_ok, t, _clip01(f / e_s))
    # second segment a point: closest point on the first to it
    t = _where(e_ok, t, 0.0)
    s = _where(e_ok, s, _where(a_ok, _clip01(-c / a_s), 0.0))
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.sqrt(_dot(diff, diff))


_where = np.where
_maximum = np.maximum
_minimum = np.minimum
_add_reduce = np.add.reduce


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise dot product over the last axis."""
    return _add_reduce(u * v, axis=-1)


def _clip01(x: np.ndarray) -> np.ndarray:
    return _minimum(_maximum(x, 0.0), 1.0)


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


def remaining_route(route: np.ndarray, pos_enu_m: np.ndarray, tol_m: float = NEAR_TIE_M) -> np.ndarray:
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
                      tol_m: float = NEAR_TIE_M) -> list[np.ndarray]:
    """:func:`remaining_route` for every UAV (arrived: the slot), the nearest segment found in
    scalar math (:func:`_nearest_segment`): a handful of 3-vectors per UAV, where numpy's
    per-call overhead would be most of the cost."""
    out = []
    for i, route in enumerate(routes):
        if done[i]:
            out.append(route[-1:])
        elif len(route) == 1:
            out.append(np.vstack([pos[i], route[-1]]))
        else:
            k = _nearest_segment(route.tolist(), *(float(v) for v in pos[i]), tol_m)
            out.append(np.vstack([pos[i][None, :], route[k + 1:]]))
    return out


def _nearest_segment(pts: list, px: float, py: float, pz: float, tol_m: float) -> int:
    """The index of the polyline ``pts``'s segment nearest to (px, py, pz), the later among
    near-ties (within tol_m): :func:`remaining_route`'s choice, in scalar math with
    :func:`seg_seg_dist`'s formulas for a point (s = clip01(-c / a), t = 0) in the same order."""
    dists = []
    for (ax, ay, az), (bx, by, bz) in zip(pts[:-1], pts[1:]):
        dx, dy, dz = bx - ax, by - ay, bz - az
        a = dx * dx + dy * dy + dz * dz
        s = 0.0
        if a > _EPS:
            s = min(max(-(dx * (ax - px) + dy * (ay - py) + dz * (az - pz)) / a, 0.0), 1.0)
        ex, ey, ez = (ax + dx * s) - px, (ay + dy * s) - py, (az + dz * s) - pz
        dists.append(math.sqrt(ex * ex + ey * ey + ez * ez))
    near = min(dists) + tol_m
    return max(i for i, d in enumerate(dists) if d <= near)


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



def carrot_on_route(route: np.ndarray, pos_enu_m, lead_m: float, tol_m: float = NEAR_TIE_M) -> tuple[float, float, float]:
    """``point_along(remaining_route(route, pos_enu_m), lead_m)`` in scalar math: the same
    segment (:func:`_nearest_segment`), for the
    carrot the control loop flies at every tick of the initialisation (numpy's per-call overhead
    on 3-vectors is most of that function's cost there)."""
    pts = route.tolist()
    px, py, pz = (float(v) for v in pos_enu_m)
    if len(pts) == 1:
        rem = [(px, py, pz), pts[0]]
    else:
        rem = [(px, py, pz), *pts[_nearest_segment(pts, px, py, pz, tol_m) + 1:]]
    left = float(lead_m)
    for (ax, ay, az), (bx, by, bz) in zip(rem[:-1], rem[1:]):
        dx, dy, dz = bx - ax, by - ay, bz - az
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if left <= length and length > _EPS:
            f = left / length
            return (ax + dx * f, ay + dy * f, az + dz * f)
        left -= length
    x, y, z = rem[-1]
    return (float(x), float(y), float(z))
