"""QGC WPL 110 waypoint files (Mission Planner / QGroundControl "plain text" missions).

One file per UAV: home (the take-off point, or the first sample), a
DO_CHANGE_SPEED to the mission's ground speed, a NAV_TAKEOFF to the first
altitude, the transfer to the slot, then NAV_WAYPOINTs along the UAV's
trajectory every ``spacing_m`` (and at every reconfiguration phase time).
Altitudes are relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT = 3), i.e.
z_enu - z_home; positions come from the plan's local ENU via skynet.frames.
"""

from __future__ import annotations

import numpy as np

from skynet.frames import Origin, enu_to_geodetic

from skynet.plan import Plan

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
FRAME_GLOBAL = 0
FRAME_RELATIVE_ALT = 3


def _thin(samples: np.ndarray, spacing_m: float, keep_t) -> np.ndarray:
    p = samples[:, 1:4]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    idx = {0, len(p) - 1}
    nxt = spacing_m
    for i, si in enumerate(s):
        if si >= nxt:
            idx.add(i)
            nxt = si + spacing_m
    for t in keep_t:
        idx.add(int(np.clip(np.searchsorted(samples[:, 0], t), 0, len(p) - 1)))
    return samples[sorted(idx)]


def qgc_wpl(plan: Plan, uav_id: int, spacing_m: float = 5.0) -> str:
    """The QGC WPL 110 text of ``uav_id``'s mission."""
    u = plan.uav(uav_id)
    origin = Origin.from_seq(plan.origin)
    home = np.array(u.takeoff if u.takeoff is not None else u.samples[0, 1:4], float)
    keep = [t for r in plan.iwps for t in r.t]
    pts = []
    if len(u.transfer):
        pts.extend(u.transfer[[len(u.transfer) - 1], 1:4])
    pts.extend(_thin(u.samples, spacing_m, keep)[:, 1:4])
    pts = np.array(pts)
    geo = enu_to_geodetic(np.vstack([home, pts]), origin)
    lines = ["QGC WPL 110"]

    def item(i, frame, cmd, p1=0.0, p2=0.0, p3=0.0, p4=0.0, lat=0.0, lon=0.0, alt=0.0, current=0):
        lines.append("\t".join([str(i), str(current), str(frame), str(cmd)] +
                               [f"{v:.8f}" for v in (p1, p2, p3, p4, lat, lon, alt)] + ["1"]))

    item(0, FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, lat=geo[0, 0], lon=geo[0, 1], alt=geo[0, 2], current=1)
    item(1, FRAME_RELATIVE_ALT, MAV_CMD_DO_CHANGE_SPEED, 1.0, plan.ground_speed_mps, -1.0)
    item(2, FRAME_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF, alt=float(pts[0, 2] - home[2]))
    for k, (p, g) in enumerate(zip(pts, geo[1:]), start=3):
        item(k, FRAME_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT, lat=g[0], lon=g[1], alt=float(p[2] - home[2]))
    return "\n".join(lines) + "\n"
