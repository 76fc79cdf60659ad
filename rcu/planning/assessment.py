"""Task assessment (section 4.3.1, eqs. 4.1-4.3) and camera triggers along the trajectories.

Camera geometry: a_fov = ½ r_c s_f (4.1) per image axis (m), the stand-off
d_f = a_fov f / s_s (4.2) (the smaller over both axes, m), and the primitive
size g = (1 - o_p) a_fov (4.3) (m). Each surface is tiled by primitives of
g_w × g_h; these are the camera configurations c_i the surface needs.

Triggers: a UAV can photograph a surface at a trajectory sample that lies in
front of it (signed distance along the outward normal within the stand-off
band [d_min, d_max] of 6.2) and whose projection falls inside the polygon.
Each surface is assigned to the UAV that faces it longest; that UAV triggers
at its first valid sample and again whenever its projection has moved g_w
along the surface (or g_h across). The camera looks along -normal.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .mission import Camera, Mission, Surface
from .plan import Trigger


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


def primitives(s: Surface, g_m: tuple[float, float]) -> np.ndarray:
    """Centres (M, 3) of the g_w × g_h primitives tiling surface ``s`` (ENU m)."""
    o, _, u, w, uv = _basis(s)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    cu = np.arange(lo[0] + g_m[0] / 2, hi[0], g_m[0]) if hi[0] - lo[0] > g_m[0] else np.array([(lo[0] + hi[0]) / 2])
    cw = np.arange(lo[1] + g_m[1] / 2, hi[1], g_m[1]) if hi[1] - lo[1] > g_m[1] else np.array([(lo[1] + hi[1]) / 2])
    grid = np.array([(a, b) for a in cu for b in cw])
    grid = grid[_inside(grid, uv)] if len(grid) else grid
    return o + grid[:, :1] * u + grid[:, 1:2] * w


def assess(m: Mission, trajectories: dict[int, np.ndarray]) -> tuple[dict[int, list[Trigger]], dict]:
    """Triggers per UAV id and a summary dict (camera geometry, per-surface UAV,
    trigger count, primitives, coverage fraction, warnings).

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
    for s in m.inspection.surface:
        o, n, u, w, uv = _basis(s)
        best = None
        for uid, smp in trajectories.items():
            p = smp[:, 1:4]
            dist = (p - o) @ n
            proj = np.column_stack([(p - o) @ u, (p - o) @ w])
            ok = (dist >= d0) & (dist <= d1) & _inside(proj, uv)
            if ok.any() and (best is None or ok.sum() > best[1].sum()):
                best = (uid, ok, proj, dist)
        prims = primitives(s, geo.g_m)
        entry = {"name": s.name, "uav": None, "triggers": 0, "primitives": int(len(prims)), "coverage": 0.0}
        if best is not None:
            uid, ok, proj, dist = best
            smp = trajectories[uid]
            yaw = math.atan2(-n[1], -n[0])
            pitch = math.asin(float(np.clip(-n[2], -1, 1)))
            last = None
            shots = []
            for i in np.flatnonzero(ok):
                if last is None or abs(proj[i, 0] - last[0]) >= geo.g_m[0] or abs(proj[i, 1] - last[1]) >= geo.g_m[1]:
                    last = proj[i]
                    shots.append(proj[i])
                    out[uid].append(Trigger(float(smp[i, 0]), tuple(float(v) for v in smp[i, 1:4]), yaw, pitch,
                                            s.name, float(dist[i])))
            if len(prims):
                pp = np.column_stack([(prims - o) @ u, (prims - o) @ w])
                sh = np.array(shots)
                cov = (np.abs(pp[:, None, 0] - sh[None, :, 0]) <= geo.a_fov_m[0] / 2) & \
                      (np.abs(pp[:, None, 1] - sh[None, :, 1]) <= geo.a_fov_m[1] / 2)
                entry["coverage"] = float(cov.any(axis=1).mean())
            entry.update({"uav": int(uid), "triggers": len(shots)})
        else:
            summary["warnings"].append(f"surface {s.name!r}: no UAV passes within the stand-off band")
        summary["surfaces"].append(entry)
    for uid in out:
        out[uid].sort(key=lambda tr: tr.t_s)
    return out, summary
