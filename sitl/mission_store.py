"""The vehicle's stored plans: the mission, the geofence and the rally points, as ArduCopter keeps them.

Pure (no I/O): the MAVLink mission protocol (:mod:`sitl.mavlink.mission_protocol`) fills and reads
it, AUTO (:mod:`sitl.auto`) flies the mission, :mod:`sitl.fence` enforces the fence.

What ArduCopter does and we do too (libraries/AP_Mission, GCS_MAVLink/MissionItemProtocol_*):

* The mission's item 0 is home: a download returns home there (MAV_FRAME_GLOBAL, altitude AMSL), an
  upload's item 0 is taken and ignored, and a cleared mission still counts 1 item.
* Fence and rally have no home item: item 0 is their first point.
* An item is checked when it arrives: a command we cannot fly or a frame we do not take is refused
  with MAV_MISSION_UNSUPPORTED / MAV_MISSION_UNSUPPORTED_FRAME and a reason, as ArduPilot refuses
  what it lacks. A whole upload replaces the stored plan only when it completes, so a failed or
  abandoned upload loses nothing.
"""

from __future__ import annotations

import dataclasses
import enum

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.frames import Origin


class MissionType(enum.IntEnum):
    """MAV_MISSION_TYPE."""

    MISSION = M.MAV_MISSION_TYPE_MISSION
    FENCE = M.MAV_MISSION_TYPE_FENCE
    RALLY = M.MAV_MISSION_TYPE_RALLY
    ALL = M.MAV_MISSION_TYPE_ALL


class MissionResult(enum.IntEnum):
    """MAV_MISSION_RESULT of a MISSION_ACK."""

    ACCEPTED = M.MAV_MISSION_ACCEPTED
    ERROR = M.MAV_MISSION_ERROR
    UNSUPPORTED_FRAME = M.MAV_MISSION_UNSUPPORTED_FRAME
    UNSUPPORTED = M.MAV_MISSION_UNSUPPORTED
    NO_SPACE = M.MAV_MISSION_NO_SPACE
    INVALID_PARAM1 = M.MAV_MISSION_INVALID_PARAM1
    INVALID_SEQUENCE = M.MAV_MISSION_INVALID_SEQUENCE
    DENIED = M.MAV_MISSION_DENIED
    OPERATION_CANCELLED = M.MAV_MISSION_OPERATION_CANCELLED


#: The mission commands AUTO flies (:mod:`sitl.auto`); NAV ones move the vehicle, the others run at once
NAV_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
                          M.MAV_CMD_NAV_RETURN_TO_LAUNCH})
DO_COMMANDS = frozenset({M.MAV_CMD_DO_CHANGE_SPEED})
#: Fence items (AC_PolyFence_loader) and rally items (AP_Rally)
FENCE_COMMANDS = frozenset({M.MAV_CMD_NAV_FENCE_RETURN_POINT, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                            M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
RALLY_COMMANDS = frozenset({M.MAV_CMD_NAV_RALLY_POINT})
COMMANDS_OF_TYPE = {MissionType.MISSION: NAV_COMMANDS | DO_COMMANDS, MissionType.FENCE: FENCE_COMMANDS,
                    MissionType.RALLY: RALLY_COMMANDS}
#: Frames a positioned item may use (altitude AMSL or above home); MAV_FRAME_MISSION for DO commands.
#: Terrain frames need a terrain database, which the SITL has not.
POSITION_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
#: How many items each plan holds (ArduCopter SITL's storage: ~700 mission items; the fence and
#: rally areas are smaller), items
MAX_ITEMS = {MissionType.MISSION: 700, MissionType.FENCE: 84, MissionType.RALLY: 20}
#: degE7 per degree (MISSION_ITEM_INT.x / y)
DEGE7_PER_DEG = 1e7


@dataclasses.dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT's content: x, y in degE7 (lat, lon) for positioned items, z in m in
    ``frame``'s datum (AMSL or above home)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MissionType.MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / DEGE7_PER_DEG

    @property
    def lon_deg(self) -> float:
        return self.y / DEGE7_PER_DEG


def home_item(home: Origin) -> MissionItem:
    """Item 0 of the mission: home, MAV_FRAME_GLOBAL with its AMSL altitude (as ArduPilot sends it)."""
    return MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                       int(round(home.lat_deg * DEGE7_PER_DEG)), int(round(home.lon_deg * DEGE7_PER_DEG)),
                       float(home.alt_amsl_m), MissionType.MISSION)


def check_item(kind: MissionType, item: MissionItem) -> tuple[MissionResult, str]:
    """Whether ``item`` can be stored in plan ``kind``: (ACCEPTED, "") or the refusal and its reason."""
    if kind is MissionType.MISSION and item.seq == 0:
        return MissionResult.ACCEPTED, ""          # home: taken and ignored
    if item.command not in COMMANDS_OF_TYPE[kind]:
        return MissionResult.UNSUPPORTED, f"{kind.name.capitalize()} item {item.seq}: cmd {item.command} not supported"
    positioned = kind is not MissionType.MISSION or item.command in NAV_COMMANDS
    if positioned and item.frame not in POSITION_FRAMES:
        return MissionResult.UNSUPPORTED_FRAME, f"{kind.name.capitalize()} item {item.seq}: frame {item.frame} not supported"
    return MissionResult.ACCEPTED, ""


class MissionStore:
    """The three plans of one vehicle. :meth:`items` of the mission excludes home (index = seq - 1)."""

    def __init__(self) -> None:
        self._plans: dict[MissionType, tuple[MissionItem, ...]] = {k: () for k in COMMANDS_OF_TYPE}
        #: bumped on every change of a plan, so AUTO and the fence see a new upload
        self.version = {k: 0 for k in COMMANDS_OF_TYPE}

    def items(self, kind: MissionType) -> tuple[MissionItem, ...]:
        """The stored items of ``kind`` (the mission's without its home item 0)."""
        return self._plans[kind]

    def count(self, kind: MissionType) -> int:
        """What MISSION_COUNT reports: the mission's includes home."""
        return len(self._plans[kind]) + (1 if kind is MissionType.MISSION else 0)

    def item(self, kind: MissionType, seq: int, home: Origin) -> MissionItem | None:
        """Item ``seq`` as a download returns it (home for the mission's 0), None past the end."""
        if kind is MissionType.MISSION:
            if seq == 0:
                return home_item(home)
            seq -= 1
        plan = self._plans[kind]
        return plan[seq] if 0 <= seq < len(plan) else None

    def replace(self, kind: MissionType, items: list[MissionItem]) -> None:
        """A completed upload of ``kind`` (``items`` in seq order, the mission's with its item 0)."""
        if kind is MissionType.MISSION:
            items = items[1:]
        self._plans[kind] = tuple(dataclasses.replace(it, mission_type=int(kind)) for it in items)
        self.version[kind] += 1

    def clear(self, kind: MissionType) -> None:
        """MISSION_CLEAR_ALL of ``kind`` (ALL: every plan)."""
        for k in (COMMANDS_OF_TYPE if kind is MissionType.ALL else (kind,)):
            self._plans[k] = ()
            self.version[k] += 1
