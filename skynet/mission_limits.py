"""Upper and lower bounds on every number of a mission file.

A mission file comes from a user, or from whoever can write to the RCU's
mission directory: a value far outside what a real flight or a planner run
needs (10^9 particles, a ground speed of 1e-300 m/s, a negative seed) would
exhaust memory or time long after the file was accepted. :func:`check`
refuses such a file at load time, naming the key, the value and the allowed
range; skynet.mission calls it before any other check, so the loader, the
``skynet plan`` CLI and the RCU's planner refuse the same files.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from skynet.mission import Mission


@dataclasses.dataclass(frozen=True, slots=True)
class Limit:
    key: str
    value: Callable[["Mission"], Any]   # a number, or a sequence whose length is bounded
    lo: float
    hi: float
    why: str
    length: bool = False                # bound the number of entries, not a value


#: Every bounded number: key, how to read it, [lo, hi], and the physical or computational reason.
LIMITS: tuple[Limit, ...] = (
    Limit("planner.particles", lambda m: m.planner.particles, 4, 5_000,
          "50x the default swarm; a plan at the cap takes minutes on one core"),
    Limit("planner.waypoints", lambda m: m.planner.waypoints, 1, 100, "intermediate points of one path"),
    Limit("planner.iterations", lambda m: m.planner.iterations, 1, 20_000, "66x the default budget"),
    Limit("planner.seed", lambda m: m.planner.seed, 0, 2**32 - 1, "numpy Generator seeds are non-negative"),
    Limit("planner.segments_per_leg", lambda m: m.planner.segments_per_leg, 1, 1_000,
          "collision samples per path segment"),
    Limit("mission.ground_speed_mps", lambda m: m.leg.ground_speed_mps, 0.1, 30.0,
          "a multicopter's useful inspection speeds (a 3DR Solo tops out near 25 m/s)"),
    Limit("mission.accel_mps2", lambda m: m.leg.accel_mps2, 0.05, 20.0, "about 2 g"),
    Limit("formation.transfer_speed_mps", lambda m: m.formation.transfer_speed_mps, 0.1, 30.0,
          "as the ground speed"),
    Limit("formation.uav_radius", lambda m: m.formation.uav_radius, 0.05, 10.0, "r_Q of a multicopter (m)"),
    Limit("formation.comm_range", lambda m: m.formation.comm_range, 1.0, 100_000.0, "d_com of a radio link (m)"),
    Limit("formation.offsets", lambda m: m.formation.offsets, 1, 255, "UAV ids are 1..255 on the wire",
          length=True),
    Limit("obstacle", lambda m: m.obstacles, 0, 1_000, "obstacles of one site", length=True),
    Limit("inspection.surface", lambda m: () if m.inspection is None else m.inspection.surface, 0, 1_000,
          "surfaces of one site", length=True),
)
#: Extent of the site along any axis (m): the local ENU frame is a flat-earth approximation.
MAX_SITE_EXTENT_M = 50_000.0
#: Obstacle radius and height (m).
MAX_OBSTACLE_M = 1_000.0
#: Vertices of one inspection polygon.
MAX_POLYGON_VERTICES = 1_000
#: Camera resolution per axis (px).
MAX_RESOLUTION_PX = 20_000


def violations(m: "Mission") -> list[tuple[str, str]]:
    """(key, problem) of every bound ``m`` breaks."""
    out = []
    for lim in LIMITS:
        raw = lim.value(m)
        v = len(raw) if lim.length else raw
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lim.lo <= v <= lim.hi):
            what = f"{v} entries" if lim.length else repr(raw)
            out.append((lim.key, f"{what} is outside [{lim.lo:g}, {lim.hi:g}] ({lim.why})"))
    lo, hi = m.bounds
    if float(max(hi - lo)) > MAX_SITE_EXTENT_M:
        out.append(("site.bounds_max", f"the site spans {float(max(hi - lo)):g} m; at most "
                                       f"{MAX_SITE_EXTENT_M:g} m (the local frame is flat)"))
    for i, o in enumerate(m.obstacles):
        if max(o.radius, o.height) > MAX_OBSTACLE_M:
            out.append((f"obstacle[{i}]", f"radius and height at most {MAX_OBSTACLE_M:g} m"))
    if m.inspection is not None:
        for i, s in enumerate(m.inspection.surface):
            if len(s.polygon) > MAX_POLYGON_VERTICES:
                out.append((f"inspection.surface[{i}].polygon", f"at most {MAX_POLYGON_VERTICES} vertices"))
    if m.camera is not None and max(m.camera.resolution_px) > MAX_RESOLUTION_PX:
        out.append(("camera.resolution_px", f"at most {MAX_RESOLUTION_PX} px per axis"))
    return out
