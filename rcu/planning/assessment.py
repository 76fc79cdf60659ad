"""Task assessment (section 4.3.1, eqs. 4.1-4.3) and camera triggers along the trajectories.

Camera geometry: a_fov = ½ r_c s_f (4.1) per image axis (m), the stand-off
d_f = a_fov f / s_s (4.2) (the smaller over both axes, m), and the primitive
size g = (1 - o_p) a_fov (4.3) (m). Each surface is tiled by primitives of
g_w × g_h; these are the camera configurations c_i the surface needs.

Triggers. The camera looks along the surface's inward normal (the vehicle
yaws, the gimbal pitches), so at a trajectory sample at signed distance d
in front of a surface its footprint on the surface is the rectangle of size
a(d) = d s_s / f (4.2 solved for a_fov) centred on the sample's projection.
A sample can photograph the surface when d is in the stand-off band
[d_min, d_max] (6.2), its footprint covers part of the polygon, and no other
obstacle cuts the line of sight. Each surface goes to the UAV that faces it
best: the most of the surface covered from within d_f (sharp enough to
resolve s_f), then the most covered at all, then no yaw conflict with the
photos it already takes, then the nearest (within 0.25 m), then the fewest
surfaces so far. Along that UAV's own samples a photo is taken at the first valid
sample and again whenever the footprint has moved (1 - o_p) a(d) along or
across the surface since the last one (eq. 4.3 at the actual distance), so
consecutive footprints overlap by o_p.

Yaw. An agent flies the yaw of its next trigger from 0.5 s after the
previous one, and a Solo slews at about 90 deg/s: two consecutive triggers
whose yaws differ by Δψ need at least 0.5 s + Δψ / YAW_RATE_RADPS + YAW_SETTLE_S
between them. A surface whose triggers would break that for every UAV goes
to the least conflicting one and its conflicting triggers are dropped (and
reported in the warnings).

View bands (:func:`view_bands`, used by the cost, not in the thesis). The
camera of a vertical surface is level, so one pass photographs the band of
heights a(d) tall around the camera's altitude: only a path that passes the
surface at the right altitude covers it. In front of each vertical surface
(within d_max of its plane, along its width plus the formation's extent
either side) the path's altitude should lie where a level camera at that
point's distance d from the plane sees the surface's whole height, z in
[z_top - a_h(d)/2, z_bot + a_h(d)/2] with a_h(d) = d s_h / f (4.2), or at
its mid-height when no altitude does; clipped to the altitude band.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from skynet.mission import Camera, Mission, Obstacle, Surface
from skynet.plan import Trigger

YAW_RATE_RADPS = math.radians(90.0)   # the Solo's (and our SITL's) yaw slew rate
YAW_LEAD_S = 0.5                      # the agent keeps the previous trigger's yaw this long after it
YAW_SETTLE_S = 0.5                    # margin for the attitude loop to settle before the photo
GRID_M = 0.05                         # coverage grid on each surface, m
GIMBAL_PITCH_RAD = (-math.pi / 2, 0.0)  # the Solo gimbal's range (down to level)
SHARP_SLACK = 1.05                    # a photo from up to 5 % beyond d_f still counts as resolving s_f


@dataclasses.dataclass(frozen=True, slots=True)
class CameraGeometry:
    """a_fov (w, h) m, stand-off d_f m, primitive size g (w, h) m."""

    a_fov_m: tuple[float, float]
    d_f_m: float
    g_m: tuple[float, float]


def camera_geometry(cam: Camera) -> CameraGeometry:
    """Eqs. 4.1-4.3 for ``cam`` (mm converted to m)."""
    a = tuple(0.5 * r * cam.smallest_feature_m for r in cam.resolution_px)            # (4.1)
    f = cam.focal_length_mm / 1000.0
    d = min(a[i] * f / (cam.sensor_size_mm[i] / 1000.0) for i in range(2))           # (4.2)
    g = tuple((1 - cam.overlap) * x for x in a)                                       # (4.3)
    return CameraGeometry((float(a[0]), float(a[1])), float(d), (float(g[0]), float(g[1])))


def footprint_m(cam: Camera, distance_m: np.ndarray) -> np.ndarray:
    """Footprint (..., 2) width, height (m) of a camera looking perpendicularly at
    a surface ``distance_m`` away: (4.2) solved for a_fov, a = d s_s / f."""
    d = np.asarray(distance_m, float)[..., None]
    return d * np.asarray(cam.sensor_size_mm, float) / cam.focal_length_mm


def _basis(s: Surface):
    poly = np.array(s.polygon, float)
    n = np.array(s.normal, float)
    n /= np.linalg.norm(n)
    u = np.cross([0.0, 0.0, 1.0], n)
    if np.linalg.norm(u) < 1e-6:
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    o = poly[0]
    uv = np.column_stack([(poly - o) @ u, (poly - o) @ w])
    return o, n, u, w, uv


def _inside(pts, poly) -> np.ndarray:
    """Even-odd rule: which 2-D points (N, 2) lie inside polygon (M, 2)."""
    x, y = pts[:, 0], pts[:, 1]
    inside = np.zeros(len(pts), bool)
    m = len(poly)
    for i in range(m):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % m]
        cond = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= cond & (x < xc)
    return inside


def _grid(uv: np.ndarray, step_m: float) -> np.ndarray:
    """Points (G, 2) of a ``step_m`` grid inside polygon ``uv`` (surface coordinates)."""
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    gu = np.arange(lo[0] + step_m / 2, hi[0], step_m)
    gw = np.arange(lo[1] + step_m / 2, hi[1], step_m)
    pts = np.array([(a, b) for a in gu for b in gw]).reshape(-1, 2)
    return pts[_inside(pts, uv)] if len(pts) else pts


def primitives(s: Surface, g_m: tuple[float, float]) -> np.ndarray:
    """Centres (M, 3) of the g_w × g_h primitives tiling surface ``s`` (ENU m)."""
    o, _, u, w, uv = _basis(s)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    cu = np.arange(lo[0] + g_m[0] / 2, hi[0], g_m[0]) if hi[0] - lo[0] > g_m[0] else np.array([(lo[0] + hi[0]) / 2])
    cw = np.arange(lo[1] + g_m[1] / 2, hi[1], g_m[1]) if hi[1] - lo[1] > g_m[1] else np.array([(lo[1] + hi[1]) / 2])
    grid = np.array([(a, b) for a in cu for b in cw])
    grid = grid[_inside(grid, uv)] if len(grid) else grid
    return o + grid[:, :1] * u + grid[:, 1:2] * w


#: a surface whose normal has a vertical component below this is photographed with a level camera
LEVEL_NORMAL_Z = 1e-3
#: columns of a view band row (view_bands)
VIEW_BAND_COLUMNS = ("o_x", "o_y", "n_x", "n_y", "along_lo_m", "along_hi_m", "depth_max_m", "z_bot_m", "z_top_m",
                     "half_height_per_m")


def view_bands(m: Mission, extent_m: float) -> np.ndarray:
    """(S, 9) one row per vertical inspection surface (module docstring, columns
    VIEW_BAND_COLUMNS): a point of its plane (ENU m), its horizontal unit normal,
    the zone along the surface (m from the point along (-n_y, n_x), widened by
    ``extent_m``, the formation's reach from its centroid), the zone's depth
    (d_max, m), the surface's lowest and highest altitude (m) and the level
    camera's half footprint height per metre of distance, s_h / 2f (4.2).
    Empty without [inspection] or [camera]."""
    rows = []
    if m.inspection is None or m.camera is None:
        return np.zeros((0, len(VIEW_BAND_COLUMNS)))
    d_max = m.inspection.standoff[1]
    half_h = float(footprint_m(m.camera, 1.0)[1]) / 2
    for s in m.inspection.surface:
        poly = np.array(s.polygon, float)
        n = np.array(s.normal, float)
        n /= np.linalg.norm(n)
        if abs(n[2]) >= LEVEL_NORMAL_Z:
            continue
        nh = n[:2] / np.linalg.norm(n[:2])
        t = np.array([-nh[1], nh[0]])
        o = poly[0, :2]
        along = (poly[:, :2] - o) @ t
        rows.append([o[0], o[1], nh[0], nh[1], along.min() - extent_m, along.max() + extent_m, d_max,
                     poly[:, 2].min(), poly[:, 2].max(), half_h])
    return np.array(rows, float).reshape(-1, len(VIEW_BAND_COLUMNS))


def _blocked(p: np.ndarray, q: np.ndarray, obstacles: tuple[Obstacle, ...], skip: str) -> np.ndarray:
    """Which sight lines p[i] -> q[i] (ENU m) pass through an obstacle cylinder
    other than ``skip`` (the surface's own structure), below its top."""
    out = np.zeros(len(p), bool)
    d = q[:, :2] - p[:, :2]
    dd = np.maximum(np.sum(d * d, axis=1), 1e-12)
    for ob in obstacles:
        if ob.name == skip:
            continue
        c = np.asarray(ob.center, float)
        s = np.clip(np.sum((c - p[:, :2]) * d, axis=1) / dd, 0.0, 1.0)
        near = np.linalg.norm(p[:, :2] + s[:, None] * d - c, axis=1) < ob.radius
        z = p[:, 2] + s * (q[:, 2] - p[:, 2])
        out |= near & (z <= ob.height)
    return out


@dataclasses.dataclass(frozen=True, slots=True)
class _View:
    """What one UAV can photograph of one surface: per sample the validity,
    distance (m), footprint centre (surface uv, m) and size (m), and which grid
    points it covers."""

    ok: np.ndarray
    dist: np.ndarray
    centre: np.ndarray
    size: np.ndarray
    covers: np.ndarray


def _view(m: Mission, s: Surface, smp: np.ndarray, grid: np.ndarray) -> _View:
    o, n, u, w, uv = _basis(s)
    p = smp[:, 1:4]
    d0, d1 = m.inspection.standoff
    dist = (p - o) @ n
    centre = np.column_stack([(p - o) @ u, (p - o) @ w])
    size = footprint_m(m.camera, np.maximum(dist, 0.0))
    ok = (dist >= d0) & (dist <= d1)
    covers = np.zeros((len(p), len(grid)), bool)
    band = np.flatnonzero(ok)
    covers[band] = np.all(np.abs(grid[None, :, :] - centre[band, None, :]) <= size[band, None, :] / 2, axis=2)
    ok &= covers.any(axis=1)
    idx = np.flatnonzero(ok)
    if idx.size:
        # sight line to the middle of what the footprint covers
        tgt = np.array([grid[covers[i]].mean(axis=0) for i in idx])
        q = o + tgt[:, :1] * u + tgt[:, 1:2] * w
        ok[idx[_blocked(p[idx], q, m.obstacles, s.obstacle)]] = False
    covers &= ok[:, None]
    return _View(ok, dist, centre, size, covers)


def _select(v: _View, overlap: float) -> list[int]:
    """Sample indices to photograph at: the first valid one, then each time the
    footprint has moved (1 - o_p) of its size along or across the surface (4.3),
    or, approaching or leaving a surface head-on, has shrunk or grown to o_p of
    its size (the nested footprints overlap by o_p; closer photos resolve more)."""
    shots: list[int] = []
    for i in np.flatnonzero(v.ok):
        if shots:
            j = shots[-1]
            small, large = np.minimum(v.size[i], v.size[j]), np.maximum(v.size[i], v.size[j])
            moved = np.any(np.abs(v.centre[i] - v.centre[j]) >= (1.0 - overlap) * small)
            if not moved and small[0] > overlap * large[0]:
                continue
        shots.append(int(i))
    return shots


def _min_gap_s(dyaw: float) -> float:
    """Least time (s) between two triggers whose yaws differ by ``dyaw`` (rad)."""
    return YAW_LEAD_S + abs(dyaw) / YAW_RATE_RADPS + YAW_SETTLE_S if abs(dyaw) > 1e-3 else 0.0


def _dyaw(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _conflicts(new: list[Trigger], have: list[Trigger]) -> list[int]:
    """Indices of ``new`` triggers too close in time to one of ``have`` with another yaw."""
    bad = []
    for k, t in enumerate(new):
        if any(abs(t.t_s - h.t_s) < _min_gap_s(_dyaw(t.yaw_rad, h.yaw_rad)) for h in have):
            bad.append(k)
    return bad


def assess(m: Mission, trajectories: dict[int, np.ndarray]) -> tuple[dict[int, list[Trigger]], dict]:
    """Triggers per UAV id and a summary dict (camera geometry, per-surface UAV,
    trigger count, primitives, coverage fraction of the surface by the planned
    footprints, warnings).

    ``trajectories`` maps UAV id -> samples (T, 7+) [t, x, y, z, ...]."""
    out: dict[int, list[Trigger]] = {u: [] for u in trajectories}
    summary: dict = {"surfaces": [], "warnings": []}
    if m.inspection is None or m.camera is None:
        if m.inspection is not None:
            summary["warnings"].append("no [camera]: no triggers computed")
        return out, summary
    geo = camera_geometry(m.camera)
    d0, d1 = m.inspection.standoff
    summary.update({"a_fov_m": list(geo.a_fov_m), "d_f_m": geo.d_f_m, "g_m": list(geo.g_m),
                    "standoff_m": [d0, d1]})
    if not (d0 <= geo.d_f_m <= d1):
        summary["warnings"].append(f"camera stand-off d_f = {geo.d_f_m:.2f} m is outside the band [{d0}, {d1}] m")
    load = {u: 0 for u in trajectories}
    for s in m.inspection.surface:
        o, n, u, w, uv = _basis(s)
        yaw = math.atan2(-n[1], -n[0])
        pitch_want = math.asin(float(np.clip(-n[2], -1, 1)))
        pitch = float(np.clip(pitch_want, *GIMBAL_PITCH_RAD))
        if abs(pitch - pitch_want) > 1e-6:
            summary["warnings"].append(f"surface {s.name!r}: camera pitch {math.degrees(pitch_want):.0f} deg "
                                       "is beyond the gimbal's range; clamped")
        grid = _grid(uv, GRID_M)
        prims = primitives(s, geo.g_m)
        entry = {"name": s.name, "uav": None, "triggers": 0, "primitives": int(len(prims)), "coverage": 0.0,
                 "distance_m": None}
        options = []
        for uid, smp in trajectories.items():
            if len(grid) == 0:
                break
            v = _view(m, s, smp, grid)
            if not v.ok.any():
                continue
            shots = _select(v, m.camera.overlap)
            trig = [Trigger(float(smp[i, 0]), tuple(float(x) for x in smp[i, 1:4]), yaw, pitch, s.name,
                            float(v.dist[i])) for i in shots]
            bad = _conflicts(trig, out[uid])
            kept = np.delete(np.asarray(shots), bad)
            cov = float(v.covers[kept].any(axis=0).mean()) if kept.size else 0.0
            sharp = kept[v.dist[kept] <= geo.d_f_m * SHARP_SLACK]      # photos that resolve s_f (4.1-4.2)
            cov_f = float(v.covers[sharp].any(axis=0).mean()) if sharp.size else 0.0
            closeness = round(float(np.median(v.dist[v.ok])) / 0.25)
            options.append(((-round(cov_f, 2), -round(cov, 2), len(bad), closeness, load[uid], uid),
                            uid, trig, bad, cov))
        if not options:
            summary["warnings"].append(f"surface {s.name!r}: no UAV passes within the stand-off band")
            summary["surfaces"].append(entry)
            continue
        _, uid, trig, bad, cov = min(options, key=lambda x: x[0])
        if bad:
            summary["warnings"].append(f"surface {s.name!r}: {len(bad)} of {len(trig)} triggers dropped "
                                       f"(UAV {uid} cannot yaw between them and its other photos)")
        keep = [t for k, t in enumerate(trig) if k not in set(bad)]
        out[uid].extend(keep)
        load[uid] += 1
        entry.update({"uav": int(uid), "triggers": len(keep), "coverage": cov,
                      "distance_m": [min(t.distance_m for t in keep), max(t.distance_m for t in keep)]
                      if keep else None})
        summary["surfaces"].append(entry)
    for uid in out:
        out[uid].sort(key=lambda tr: tr.t_s)
    return out, summary
