"""Geometry of the inspected structures, shared by the SITL world and the RCU.

Everything is in the site's local ENU frame (metres, z up, ARCHITECTURE.md
"Frames and units"). Two primitives:

* :class:`Cylinder` - a pier or pole: centre (x, y), radius, height above
  its base (the mission's ``[[obstacle]]`` entries). Only the lateral
  surface is a target; surface coordinates are ``u`` = arc length from the
  +x (east) direction counter-clockwise, ``v`` = height above the base (m).
* :class:`Polygon` - a planar convex or concave polygon (deck faces, pier
  faces) with an outward normal. SurfaceGeometry coordinates are metres along the
  in-plane axes ``axis_u`` (first edge) and ``axis_v = normal x axis_u``
  from the first vertex. :func:`rectangle` builds the common case.

:meth:`Site.raycast` casts many rays at once (numpy, vectorised over rays,
looped over the few surfaces) and returns the nearest hit per ray. It is
pure: no I/O, no randomness.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
import numpy as np

from skynet.mission import Inspection, Mission, Obstacle, Surface

_EPS = 1e-9


class SiteError(ValueError):
    """An invalid surface definition (degenerate polygon, non-positive radius...)."""


@dataclasses.dataclass(frozen=True, slots=True)
class Cylinder:
    """A vertical cylinder: centre (x, y) in ENU m, radius m, height m above ``base_z_m``."""

    name: str
    center_xy_m: tuple[float, float]
    radius_m: float
    height_m: float
    base_z_m: float = 0.0

    def __post_init__(self) -> None:
        if not (self.radius_m > 0 and self.height_m > 0):
            raise SiteError(f"cylinder {self.name!r}: radius and height must be > 0")

    @property
    def circumference_m(self) -> float:
        return 2.0 * math.pi * self.radius_m

    def point_at(self, uv_m: np.ndarray) -> np.ndarray:
        """SurfaceGeometry coordinates (..., 2) in m -> ENU points (..., 3)."""
        uv = np.asarray(uv_m, float)
        th = uv[..., 0] / self.radius_m
        cx, cy = self.center_xy_m
        return np.stack([cx + self.radius_m * np.cos(th), cy + self.radius_m * np.sin(th),
                         self.base_z_m + uv[..., 1]], axis=-1)

    def normal_at(self, uv_m: np.ndarray) -> np.ndarray:
        """Outward unit normals (..., 3) at surface coordinates (..., 2)."""
        th = np.asarray(uv_m, float)[..., 0] / self.radius_m
        return np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1)

    def extent_uv_m(self) -> tuple[float, float]:
        return self.circumference_m, self.height_m

    def _cull(self, o: np.ndarray, d: np.ndarray, dxy2: np.ndarray, dd: np.ndarray) -> np.ndarray:
        """Rays from one origin ``o`` (3,) whose horizontal line passes within
        the radius: a cheap superset of the hits (``dxy2`` = dx^2 + dy^2)."""
        ox, oy = o[0] - self.center_xy_m[0], o[1] - self.center_xy_m[1]
        cross = ox * d[:, 1] - oy * d[:, 0]
        return cross * cross <= (self.radius_m ** 2) * dxy2

    def _hit(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Entry distance t (inf on a miss) and uv of each ray. Only the
        outward-facing (entry) intersection counts: a camera never sits
        inside a pier, and the inner wall is not a target."""
        cx, cy = self.center_xy_m
        ox, oy = o[:, 0] - cx, o[:, 1] - cy
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2.0 * (ox * d[:, 0] + oy * d[:, 1])
        c = ox * ox + oy * oy - self.radius_m ** 2
        disc = b * b - 4.0 * a * c
        ok = (disc >= 0) & (a > _EPS)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(np.where(ok, disc, 0.0))) / (2.0 * np.where(ok, a, 1.0))
        z = o[:, 2] + t * d[:, 2]
        ok &= (t > _EPS) & (z >= self.base_z_m) & (z <= self.base_z_m + self.height_m)
        t = np.where(ok, t, np.inf)
        px = ox + np.where(ok, t, 0.0) * d[:, 0]
        py = oy + np.where(ok, t, 0.0) * d[:, 1]
        th = np.mod(np.arctan2(py, px), 2.0 * math.pi)
        uv = np.stack([self.radius_m * th, z - self.base_z_m], axis=-1)
        return t, uv


@dataclasses.dataclass(frozen=True, slots=True)
class Polygon:
    """A planar polygon: vertices (K, 3) in ENU m, counter-clockwise seen from
    the outward side (so the right-hand normal points out). Both sides block
    rays (occlusion); ``normal`` says which side is the inspected face."""

    name: str
    vertices_enu_m: tuple[tuple[float, float, float], ...]
    normal: tuple[float, float, float] = dataclasses.field(init=False)
    axis_u: tuple[float, float, float] = dataclasses.field(init=False)
    axis_v: tuple[float, float, float] = dataclasses.field(init=False)
    _uv2: tuple[tuple[float, float], ...] = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.vertices_enu_m, float)
        if p.ndim != 2 or p.shape[0] < 3 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
            raise SiteError(f"polygon {self.name!r}: need >= 3 finite ENU vertices")
        # Newell's method: robust normal of a (possibly non-convex) polygon.
        q = np.roll(p, -1, axis=0)
        n = np.array([np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
                      np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
                      np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1]))])
        area2 = np.linalg.norm(n)
        if area2 < 1e-9:
            raise SiteError(f"polygon {self.name!r}: degenerate (zero area)")
        n = n / area2
        if np.max(np.abs((p - p[0]) @ n)) > 1e-6 * max(1.0, np.ptp(p)):
            raise SiteError(f"polygon {self.name!r}: vertices are not coplanar")
        eu = p[1] - p[0]
        eu = eu - (eu @ n) * n
        eu = eu / np.linalg.norm(eu)
        ev = np.cross(n, eu)
        object.__setattr__(self, "vertices_enu_m", tuple(tuple(map(float, v)) for v in p))
        object.__setattr__(self, "normal", tuple(map(float, n)))
        object.__setattr__(self, "axis_u", tuple(map(float, eu)))
        object.__setattr__(self, "axis_v", tuple(map(float, ev)))
        rel = p - p[0]
        object.__setattr__(self, "_uv2", tuple((float(r @ eu), float(r @ ev)) for r in rel))

    @property
    def origin_enu_m(self) -> np.ndarray:
        return np.asarray(self.vertices_enu_m[0], float)

    @property
    def uv_polygon_m(self) -> np.ndarray:
        """The outline in surface coordinates (K, 2), m."""
        return np.asarray(self._uv2, float)

    def point_at(self, uv_m: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv_m, float)
        return (self.origin_enu_m + uv[..., 0:1] * np.asarray(self.axis_u)
                + uv[..., 1:2] * np.asarray(self.axis_v))

    def normal_at(self, uv_m: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv_m, float)
        return np.broadcast_to(np.asarray(self.normal), uv.shape[:-1] + (3,)).copy()

    def extent_uv_m(self) -> tuple[float, float]:
        """Width and height of the outline's bounding box in surface coordinates (m)."""
        uv = self.uv_polygon_m
        return float(np.ptp(uv[:, 0])), float(np.ptp(uv[:, 1]))

    def contains_uv(self, uv: np.ndarray) -> np.ndarray:
        """Even-odd point-in-polygon test for surface coordinates (N, 2)."""
        poly = self.uv_polygon_m
        x, y = uv[:, 0], uv[:, 1]
        inside = np.zeros(len(uv), bool)
        for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
            crosses = (y0 > y) != (y1 > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            inside ^= crosses & (x < xint)
        return inside

    def _cull(self, o: np.ndarray, d: np.ndarray, dxy2: np.ndarray, dd: np.ndarray) -> np.ndarray:
        """Rays from one origin ``o`` (3,) that pass through the polygon's
        bounding sphere: a cheap superset of the hits (``dd`` = |d|^2)."""
        p = np.asarray(self.vertices_enu_m)
        c = 0.5 * (p.min(0) + p.max(0))
        rho2 = float(np.max(np.sum((p - c) ** 2, axis=1)))
        oc = c - o
        dot = _dot3(d, oc)
        return (dot > 0) & (dot * dot >= dd * (float(oc @ oc) - rho2)) | (float(oc @ oc) <= rho2)

    def _hit(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, au, av = np.asarray(self.normal), np.asarray(self.axis_u), np.asarray(self.axis_v)
        denom = _dot3(d, n)
        rel0 = o - self.origin_enu_m
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -_dot3(rel0, n) / denom
        ok = (np.abs(denom) > _EPS) & (t > _EPS)
        t = np.where(ok, t, np.inf)
        tt = np.where(ok, t, 0.0)
        uv = np.stack([_dot3(rel0, au) + tt * _dot3(d, au), _dot3(rel0, av) + tt * _dot3(d, av)], axis=-1)
        idx = np.flatnonzero(ok)
        if idx.size:
            inside = self.contains_uv(uv[idx])
            t[idx[~inside]] = np.inf
        return t, uv


SurfaceGeometry = Cylinder | Polygon


def _dot3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rows of ``a`` (N, 3) dotted with ``v`` (3,), without BLAS threading
    overhead (small matrices under a loaded machine)."""
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def rectangle(name: str, corner_enu_m: Sequence[float], edge_u_m: Sequence[float],
              edge_v_m: Sequence[float]) -> Polygon:
    """A rectangle from one corner and two edge vectors (ENU m). The outward
    normal is ``edge_u x edge_v`` (right-hand rule); surface u runs along
    ``edge_u``, v along the in-plane perpendicular."""
    c = np.asarray(corner_enu_m, float)
    eu, ev = np.asarray(edge_u_m, float), np.asarray(edge_v_m, float)
    return Polygon(name, (tuple(c), tuple(c + eu), tuple(c + eu + ev), tuple(c + ev)))


def facing(name: str, center_enu_m: Sequence[float], normal: Sequence[float],
           width_m: float, height_m: float) -> Polygon:
    """A rectangle centred on ``center_enu_m`` with outward ``normal``. For a
    non-vertical normal u is horizontal; for a vertical one u is east."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    up = np.array([0.0, 0.0, 1.0])
    u = np.cross(up, n)
    if np.linalg.norm(u) < 1e-6:           # horizontal face (deck top/underside)
        u = np.array([1.0, 0.0, 0.0]) if n[2] > 0 else np.array([-1.0, 0.0, 0.0])
    u = u / np.linalg.norm(u)
    v = np.cross(n, u)
    c = np.asarray(center_enu_m, float) - 0.5 * width_m * u - 0.5 * height_m * v
    return rectangle(name, c, width_m * u, height_m * v)


@dataclasses.dataclass(frozen=True, slots=True)
class Hits:
    """Nearest hit per ray: distance ``t`` along the (not necessarily unit)
    direction (inf on a miss), hit point (N, 3) ENU m, surface index (N,)
    (-1 on a miss), surface coordinates (N, 2) m, outward normal (N, 3)."""

    t: np.ndarray
    point_enu_m: np.ndarray
    surface: np.ndarray
    uv_m: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.surface >= 0


@dataclasses.dataclass(frozen=True, slots=True)
class Site:
    """The inspected structures: an ordered tuple of surfaces (ids = indices)."""

    surfaces: tuple[SurfaceGeometry, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "surfaces", tuple(self.surfaces))

    def index(self, name: str) -> int:
        for i, s in enumerate(self.surfaces):
            if s.name == name:
                return i
        raise KeyError(name)

    def point_at(self, surface: int, uv_m: np.ndarray) -> np.ndarray:
        return self.surfaces[surface].point_at(uv_m)

    def normal_at(self, surface: int, uv_m: np.ndarray) -> np.ndarray:
        return self.surfaces[surface].normal_at(uv_m)

    def raycast(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        """Nearest hit of rays ``origins + t * dirs`` (both (N, 3) or
        broadcastable, ENU m), t > 0. Returns :class:`Hits`."""
        d = np.asarray(dirs, float).reshape(-1, 3)
        o_in = np.asarray(origins, float)
        o = np.broadcast_to(o_in, d.shape)
        n = d.shape[0]
        best_t = np.full(n, np.inf)
        best_s = np.full(n, -1, dtype=np.int32)
        best_uv = np.zeros((n, 2))
        # One shared origin (a camera): cull each surface with a cheap test and
        # intersect only the candidate rays; most surfaces are out of view.
        shared = o_in.size == 3
        if shared:
            o3 = o_in.reshape(3)
            dxy2 = d[:, 0] ** 2 + d[:, 1] ** 2
            dd = dxy2 + d[:, 2] ** 2
            # Azimuth span of the rays about their mean horizontal direction:
            # a cylinder outside it is skipped without a per-ray test.
            mx, my = float(d[:, 0].mean()), float(d[:, 1].mean())
            mn = math.hypot(mx, my)
            span = math.pi
            if mn > 1e-6 and n:
                mx, my = mx / mn, my / mn
                rel = np.arctan2(d[:, 1] * mx - d[:, 0] * my, d[:, 0] * mx + d[:, 1] * my)
                span = float(np.max(np.abs(rel)))
        for i, s in enumerate(self.surfaces):
            if shared:
                if isinstance(s, Cylinder) and span < math.pi / 2:
                    cx, cy = s.center_xy_m[0] - o3[0], s.center_xy_m[1] - o3[1]
                    dist = math.hypot(cx, cy)
                    if dist > s.radius_m:
                        az = math.atan2(cy * mx - cx * my, cx * mx + cy * my)
                        if abs(az) > span + math.asin(s.radius_m / dist):
                            continue
                idx = np.flatnonzero(s._cull(o3, d, dxy2, dd))
                if idx.size == 0:
                    continue
                t, uv = s._hit(o[: idx.size], d[idx])
            else:
                idx = None
                t, uv = s._hit(o, d)
            closer = t < (best_t if idx is None else best_t[idx])
            sel = np.flatnonzero(closer) if idx is None else idx[closer]
            best_t[sel] = t[closer]
            best_s[sel] = i
            best_uv[sel] = uv[closer]
        hit = best_s >= 0
        pts = o + np.where(hit, best_t, 0.0)[:, None] * d
        normals = np.zeros((n, 3))
        for i, s in enumerate(self.surfaces):
            m = best_s == i
            if np.any(m):
                normals[m] = s.normal_at(best_uv[m])
        return Hits(best_t, pts, best_s, best_uv, normals)

    def wrap_du(self, surface: int, du_m: np.ndarray) -> np.ndarray:
        """Difference of u coordinates on ``surface``, wrapped for cylinders
        (the seam at u = 0 = circumference)."""
        s = self.surfaces[surface]
        if isinstance(s, Cylinder):
            c = s.circumference_m
            return np.mod(np.asarray(du_m) + 0.5 * c, c) - 0.5 * c
        return np.asarray(du_m)

    @classmethod
    def from_mission(cls, mission: Mission) -> "Site":
        """The mission's obstacles as cylinders (ids 0..K-1, in file order),
        then its inspection surfaces as polygons. See :func:`site_from_parts`."""
        return site_from_parts(mission.obstacles, mission.inspection)


def inspection_surfaces(inspection: Inspection | None) -> tuple[Surface, ...]:
    """The surfaces of a mission's ``[inspection]``, () without one."""
    return () if inspection is None else tuple(inspection.surface)


def site_from_parts(obstacles: Iterable[Obstacle], inspection: Inspection | None = None) -> Site:
    """Cylinders from the mission's ``[[obstacle]]`` records (from the ground, or
    from ``base_z_m`` for a structure that does not reach it), then polygons from
    its ``[[inspection.surface]]`` records, each wound so that its normal is the
    surface's outward ``normal``."""
    surfaces: list[SurfaceGeometry] = []
    for ob in obstacles:
        surfaces.append(Cylinder(ob.name, (float(ob.center[0]), float(ob.center[1])), float(ob.radius),
                                 float(ob.height), 0.0))
    for sf in inspection_surfaces(inspection):
        poly = Polygon(sf.name, tuple(tuple(map(float, v)) for v in sf.polygon))
        if np.dot(poly.normal, np.asarray(sf.normal, float)) < 0:
            poly = Polygon(sf.name, tuple(reversed(poly.vertices_enu_m)))
        surfaces.append(poly)
    return Site(tuple(surfaces))

