"""ArduCopter's geofence (libraries/AC_Fence, ArduCopter/fence.cpp): the maximum altitude, the circle
about home, and the uploaded inclusion / exclusion polygons and circles; a new breach while armed
switches to the mode FENCE_ACTION names, with the STATUSTEXT AP sends ("Circle fence breached").

Pure (no I/O). Geometry in the vehicle's home-relative ENU frame (m). What is not modelled, and so
never happens here: the minimum-altitude fence (FENCE_TYPE bit 3), FENCE_AUTOENABLE, FENCE_OPTIONS,
the fence pre-arm check, the recreated "backup" fence after a breach (a breach here clears once the
vehicle is back inside) and SmartRTL (its actions fall back to RTL or LAND, as AP does without it).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode, MavResult, Severity
from skynet.frames import Origin, geodetic_to_enu
from sitl.mission_store import MissionItem, MissionStore, MissionType
from sitl.vehicle_config import StatusText

#: The fence parameters and ArduCopter's defaults (m for distances)
FENCE_PARAMS: dict[str, float] = {"FENCE_ENABLE": 0.0, "FENCE_TYPE": 7.0, "FENCE_ACTION": 1.0,
                                  "FENCE_ALT_MAX": 100.0, "FENCE_RADIUS": 300.0, "FENCE_MARGIN": 2.0}
#: ArduCopter checks the fence at 25 Hz, s
CHECK_PERIOD_S = 0.04
#: Farther than this outside the fence ArduCopter gives up returning and lands (AC_FENCE_GIVE_UP_DISTANCE), m
GIVE_UP_DISTANCE_M = 100.0


class FenceType(enum.IntFlag):
    """FENCE_TYPE bits and the names AP prints (AC_Fence::get_fence_names)."""

    ALT_MAX = 1
    CIRCLE = 2
    POLYGON = 4
    ALT_MIN = 8


FENCE_NAMES = {FenceType.ALT_MAX: "Max Alt", FenceType.CIRCLE: "Circle", FenceType.POLYGON: "Polygon",
               FenceType.ALT_MIN: "Min Alt"}


class FenceAction(enum.IntEnum):
    """FENCE_ACTION (Copter)."""

    REPORT_ONLY = 0
    RTL_AND_LAND = 1
    ALWAYS_LAND = 2
    SMART_RTL = 3
    BRAKE = 4
    SMART_RTL_OR_LAND = 5


#: The mode each action switches to (SmartRTL is not modelled: RTL, or LAND, as AP falls back)
MODE_OF_ACTION = {FenceAction.RTL_AND_LAND: CopterMode.RTL, FenceAction.ALWAYS_LAND: CopterMode.LAND,
                  FenceAction.SMART_RTL: CopterMode.RTL, FenceAction.BRAKE: CopterMode.BRAKE,
                  FenceAction.SMART_RTL_OR_LAND: CopterMode.LAND}


def fence_names(types: FenceType) -> str:
    """"Circle fence", "Max Alt and Circle fences": how AP names a set of fences."""
    names = [FENCE_NAMES[t] for t in FenceType if t in types]
    if len(names) <= 1:
        return f"{''.join(names)} fence"
    return f"{', '.join(names[:-1])} and {names[-1]} fences"


@dataclasses.dataclass(frozen=True, slots=True)
class Zone:
    """An uploaded polygon (``vertices_xy_m``, shape (n, 2)) or circle (``radius_m`` > 0 about
    ``vertices_xy_m[0]``), to stay inside (``inclusion``) or outside of."""

    inclusion: bool
    vertices_xy_m: np.ndarray
    radius_m: float = 0.0


def inside_polygon(xy, vertices_xy_m: np.ndarray) -> bool:
    """Whether point ``xy`` (m) lies inside the polygon (even-odd ray casting; the ring need not close)."""
    x, y = float(xy[0]), float(xy[1])
    vx, vy = vertices_xy_m[:, 0], vertices_xy_m[:, 1]
    wx, wy = np.roll(vx, -1), np.roll(vy, -1)
    crosses = (vy > y) != (wy > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = vx + (y - vy) * (wx - vx) / (wy - vy)
    return bool(np.count_nonzero(crosses & (x < x_at)) % 2)


def inside_zone(xy, zone: Zone) -> bool:
    if zone.radius_m > 0:
        c = zone.vertices_xy_m[0]
        return math.hypot(xy[0] - c[0], xy[1] - c[1]) <= zone.radius_m
    return inside_polygon(xy, zone.vertices_xy_m)


def zones_of(items: tuple[MissionItem, ...], home: Origin) -> tuple[list[Zone], str]:
    """The zones of uploaded fence items, and "" or why they do not make a fence (AC_PolyFence_loader:
    a polygon is param1 consecutive vertices of one kind, at least 3)."""

    def xy(it: MissionItem) -> list[float]:
        enu = geodetic_to_enu(it.lat_deg, it.lon_deg, home.alt_amsl_m, home)
        return [float(enu[0]), float(enu[1])]

    zones: list[Zone] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            if not it.param1 > 0:
                return [], f"Fence item {it.seq}: circle radius {it.param1} must be positive"
            zones.append(Zone(it.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, np.array([xy(it)]), it.param1))
            i += 1
        elif it.command == M.MAV_CMD_NAV_FENCE_RETURN_POINT:
            i += 1
        else:
            n = int(it.param1)
            ring = items[i:i + n]
            if n < 3 or len(ring) < n or any(r.command != it.command or int(r.param1) != n for r in ring):
                return [], f"Fence item {it.seq}: bad polygon vertex count {it.param1:g}"
            zones.append(Zone(it.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                              np.array([xy(r) for r in ring])))
            i += n
    return zones, ""


def breaches(pos_enu_m, params: dict[str, float], zones: list[Zone]) -> tuple[FenceType, float]:
    """The enabled fences that ``pos_enu_m`` (m about home) breaks, and how far outside the altitude
    and circle fences it is (m; 0 for the uploaded zones, whose distance AP computes and we do not)."""
    enabled = FenceType(int(params["FENCE_TYPE"])) & ~FenceType.ALT_MIN if params["FENCE_ENABLE"] else FenceType(0)
    out, beyond = FenceType(0), 0.0
    height = float(pos_enu_m[2])
    if FenceType.ALT_MAX in enabled and height > params["FENCE_ALT_MAX"]:
        out |= FenceType.ALT_MAX
        beyond = max(beyond, height - params["FENCE_ALT_MAX"])
    dist = math.hypot(float(pos_enu_m[0]), float(pos_enu_m[1]))
    if FenceType.CIRCLE in enabled and dist > params["FENCE_RADIUS"]:
        out |= FenceType.CIRCLE
        beyond = max(beyond, dist - params["FENCE_RADIUS"])
    if FenceType.POLYGON in enabled and zones:
        xy = pos_enu_m[:2]
        if any(inside_zone(xy, z) != z.inclusion for z in zones):
            out |= FenceType.POLYGON
    return out, beyond


class Fence:
    """The fence state of one vehicle: which fences are breached now."""

    def __init__(self) -> None:
        self.breached = FenceType(0)
        self._next_s = 0.0
        self._zones: list[Zone] = []
        self._version = -1

    def zones(self, store: MissionStore, home: Origin) -> list[Zone]:
        """The uploaded zones (rebuilt after each fence upload)."""
        if store.version[MissionType.FENCE] != self._version:
            self._version = store.version[MissionType.FENCE]
            self._zones, _ = zones_of(store.items(MissionType.FENCE), home)
        return self._zones

    def enforce(self, v) -> None:
        """At the vehicle's logic rate: check ``v`` (a :class:`sitl.vehicle.Vehicle`) and, on a new
        breach while armed, say so and take FENCE_ACTION (disarm when landed; LAND when farther than
        GIVE_UP_DISTANCE_M outside), as Copter::fence_check does."""
        if v.t_s < self._next_s:
            return
        self._next_s = v.t_s + CHECK_PERIOD_S
        now, beyond = breaches(v.sim.nav_pos_enu_m(), v.params, self.zones(v.missions, v.home))
        new = now & ~self.breached
        self.breached = now
        if not new or not v.armed:
            return
        landed = v.sim.on_ground or not v.sim.flying
        if not landed:
            v.outbox.append(StatusText(Severity.NOTICE, f"{fence_names(new)} breached"))
        try:
            action = FenceAction(int(v.params["FENCE_ACTION"]))
        except ValueError:
            action = FenceAction.RTL_AND_LAND
        if action is FenceAction.REPORT_ONLY:
            return
        if landed:
            v.disarm(force=True)
        elif beyond > GIVE_UP_DISTANCE_M:
            v.land()
        elif MODE_OF_ACTION[action] == CopterMode.RTL and v.rtl() != MavResult.ACCEPTED:
            v.land()
        elif MODE_OF_ACTION[action] != CopterMode.RTL:
            v.set_mode(MODE_OF_ACTION[action])
