"""The site drawn from the mission file and the plan: obstacles (circles),
inspection surfaces, the planned centroid path and each UAV's planned path
and slot. Pure functions of a Mission and a Plan; site ENU metres."""

from __future__ import annotations

from typing import Any

import numpy as np

from skynet.mission import Mission
from skynet.plan import Plan

#: Points kept per drawn path: a 10-drone site stays a few tens of kB per page load.
PATH_POINTS = 300


def _thin(rows: np.ndarray, n: int = PATH_POINTS) -> list[list[float]]:
    """At most ``n`` rows of (x, y) from rows [t, x, y, ...], ends kept."""
    if len(rows) == 0:
        return []
    idx = np.unique(np.linspace(0, len(rows) - 1, min(n, len(rows))).round().astype(int))
    return [[round(float(rows[i, 1]), 2), round(float(rows[i, 2]), 2)] for i in idx]


def site_scene(mission: Mission | None, plan: Plan | None) -> dict[str, Any]:
    """The JSON the page draws the site from (an empty site without a mission)."""
    out: dict[str, Any] = {"mission": mission.id if mission else (plan.mission_id if plan else ""),
                           "bounds": None, "obstacles": [], "surfaces": [], "path": [], "uav_paths": {},
                           "iwps": [], "r_q": None, "camera_px": None}
    if mission is not None:
        lo, hi = mission.bounds
        out["bounds"] = [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]
        out["obstacles"] = [{"name": o.name, "x": o.center[0], "y": o.center[1], "r": o.radius,
                             "height": o.height, "kind": o.kind} for o in mission.obstacles]
        if mission.inspection is not None:
            out["surfaces"] = [{"name": s.name, "pts": [[p[0], p[1]] for p in s.polygon]}
                               for s in mission.inspection.surface]
        out["start"] = list(mission.leg.start[:2])
        out["target"] = list(mission.leg.target[:2])
        out["r_q"] = mission.formation.uav_radius
        if mission.camera is not None:
            out["camera_px"] = list(mission.camera.resolution_px)
    if plan is not None:
        out["path"] = _thin(np.asarray(plan.centroid, float))
        out["uav_paths"] = {str(u.uav_id): _thin(np.asarray(u.samples, float)) for u in plan.uavs}
        out["iwps"] = [{"x": r.position[0], "y": r.position[1], "shape": r.shape} for r in plan.iwps]
    return out


def slot_position(plan: Plan | None, uav_id: int, t_s: float) -> list[float] | None:
    """UAV ``uav_id``'s planned position (ENU m, x y z) at plan time ``t_s``, None without a plan."""
    if plan is None:
        return None
    for u in plan.uavs:
        if u.uav_id == uav_id and len(u.samples):
            s = np.asarray(u.samples, float)
            return [round(float(np.interp(t_s, s[:, 0], s[:, k])), 2) for k in (1, 2, 3)]
    return None
