"""AUTO mode: the stored mission flown with the vehicle's position controller, as ArduCopter's ModeAuto
and AP_Mission sequence it.

* Entering AUTO needs a mission ("Mode change to AUTO failed: initialisation failed" without one) and,
  armed on the ground, a NAV_TAKEOFF as its first item ("Auto: Missing Takeoff Cmd"). It resumes at
  the current item, and restarts from item 1 once the mission completed (MIS_RESTART 0).
* NAV commands run one at a time; the DO commands that follow one run as it starts (DO_CHANGE_SPEED).
  Each start says "Mission: N Takeoff" (AP_Mission's text); a completed NAV command sends
  MISSION_ITEM_REACHED, and a waypoint also "Reached command #N".
* NAV_TAKEOFF climbs here to its altitude; it lifts off at once from the ground (ArduCopter waits for
  the pilot's throttle unless AUTO_OPTIONS allows otherwise: the SITL has no pilot). NAV_WAYPOINT flies
  to its position (lat/lon 0: here; altitude 0: the present one) and is reached within WPNAV_RADIUS,
  then holds param1 seconds. NAV_LAND flies over its position (or lands here) and descends. NAV_RETURN_TO_LAUNCH climbs to RTL_ALT, returns over home and
  lands, staying in AUTO as ArduCopter does; the touchdown disarms it (as the vehicle does in LAND), which
  ends the mission.
* At the end of the mission it holds position (on the ground: disarms), as ModeAuto::exit_mission.
* MAV_CMD_DO_PAUSE_CONTINUE pauses a waypoint leg at its stopping point and continues it.

Pure (no I/O): :meth:`Auto.update` runs at the vehicle's logic rate on a :class:`sitl.vehicle.Vehicle`
and queues STATUSTEXT and :class:`MissionProgress` in its outbox. Frames: home-relative ENU (m).
"""

from __future__ import annotations

import dataclasses
import enum
import math

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode, MavResult, Severity
from skynet.frames import geodetic_to_enu
from sitl.guided import bearing_to, stopping_point
from sitl.mission_store import DO_COMMANDS, RELATIVE_FRAMES, MissionItem, MissionType
from sitl.vehicle_config import StatusText

#: The AUTO parameters and ArduCopter's defaults: WPNAV_RADIUS, cm
AUTO_PARAMS: dict[str, float] = {"WPNAV_RADIUS": 200.0}
CM_PER_M = 100.0
#: The takeoff is complete when the reference is this close to its altitude, m
TAKEOFF_DONE_M = 0.05
#: RTL's climb is complete within this of RTL_ALT, m; home is reached within this radius, m
RTL_CLIMB_DONE_M = 0.2
RTL_HOME_RADIUS_M = 0.5
#: A descent aims below the ground (m above home): it ends on touchdown
DESCENT_TARGET_REL_M = -3.0
#: AP_Mission::Mission_Command::type() of the commands we fly
COMMAND_TEXT = {M.MAV_CMD_NAV_WAYPOINT: "WP", M.MAV_CMD_NAV_TAKEOFF: "Takeoff", M.MAV_CMD_NAV_LAND: "Land",
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL", M.MAV_CMD_DO_CHANGE_SPEED: "ChangeSpeed"}


class MissionState(enum.IntEnum):
    """MISSION_CURRENT.mission_state (MISSION_STATE)."""

    NO_MISSION = M.MISSION_STATE_NO_MISSION
    NOT_STARTED = M.MISSION_STATE_NOT_STARTED
    ACTIVE = M.MISSION_STATE_ACTIVE
    PAUSED = M.MISSION_STATE_PAUSED
    COMPLETE = M.MISSION_STATE_COMPLETE


class Leg(enum.Enum):
    """What the current NAV command is doing."""

    NONE = "none"
    TAKEOFF = "takeoff"
    WAYPOINT = "waypoint"
    HOLD = "hold"              # at a waypoint, for its param1 seconds
    APPROACH = "approach"      # NAV_LAND: flying over the landing point
    DESCENT = "descent"        # NAV_LAND, or RTL's last part
    RTL_CLIMB = "rtl_climb"
    RTL_RETURN = "rtl_return"
    LOITER = "loiter"          # the mission is over, holding


@dataclasses.dataclass(frozen=True, slots=True)
class MissionProgress:
    """An outbox event for the MAVLink edge: MISSION_ITEM_REACHED of ``seq`` when ``reached``, else a
    MISSION_CURRENT (the current item changed to ``seq``)."""

    seq: int
    reached: bool = False


class Auto:
    """The mission's execution state of one vehicle (``seq``: the current item's MISSION seq, >= 1)."""

    def __init__(self) -> None:
        self.seq = 1
        self.state = MissionState.NOT_STARTED
        self.leg = Leg.NONE
        self._goal: tuple[float, float, float] | None = None
        self._hold_until_s = 0.0

    @property
    def descending(self) -> bool:
        """Landing (NAV_LAND or the end of an RTL item): touchdown counts as landed."""
        return self.leg is Leg.DESCENT

    def mission_state(self, v) -> MissionState:
        return MissionState.NO_MISSION if not v.missions.items(MissionType.MISSION) else self.state

    # -- entering AUTO ------------------------------------------------------------------------------
    def refusal(self, v) -> str | None:
        """Why ``v`` may not enter AUTO now (AP's STATUSTEXT), or None."""
        items = v.missions.items(MissionType.MISSION)
        if not items:
            return "Mode change to AUTO failed: initialisation failed"
        first = self._first_nav(items, 1 if self.state is MissionState.COMPLETE else self.seq)
        landed = not v.sim.flying or v.sim.on_ground
        if v.armed and landed and (first is None or first.command != M.MAV_CMD_NAV_TAKEOFF):
            return "Auto: Missing Takeoff Cmd"
        return None

    def start(self, v) -> None:
        """AUTO entered: resume at the current item (from item 1 after a completed mission)."""
        if self.state is MissionState.COMPLETE or self.seq > len(v.missions.items(MissionType.MISSION)):
            self.seq = 1
        self.state = MissionState.ACTIVE
        self._begin(v, self.seq)

    def set_current(self, v, seq: int) -> bool:
        """MISSION_SET_CURRENT / MAV_CMD_DO_SET_MISSION_CURRENT: make ``seq`` (0 means 1) current; in
        AUTO, fly it now. False when there is no such item."""
        seq = max(int(seq), 1)
        if seq > len(v.missions.items(MissionType.MISSION)):
            return False
        self.seq = seq
        if self.state is MissionState.COMPLETE:
            self.state = MissionState.NOT_STARTED
        if v.mode == CopterMode.AUTO and v.armed:
            self.state = MissionState.ACTIVE
            self._begin(v, seq)
        else:
            v.outbox.append(MissionProgress(seq))
        return True

    def pause_continue(self, v, resume: bool) -> MavResult:
        """MAV_CMD_DO_PAUSE_CONTINUE: pause a waypoint leg (stop at the stopping point) or continue it."""
        if v.mode != CopterMode.AUTO or not v.armed:
            return MavResult.FAILED
        sp = v.sim.shaper
        if not resume:
            if self.leg is not Leg.WAYPOINT or self.state is not MissionState.ACTIVE:
                return MavResult.FAILED
            self.state = MissionState.PAUSED
            sp.set_position(stopping_point(sp))
            return MavResult.ACCEPTED
        if self.state is not MissionState.PAUSED:
            return MavResult.FAILED
        self.state = MissionState.ACTIVE
        sp.set_position(self._goal)
        return MavResult.ACCEPTED

    # -- sequencing ---------------------------------------------------------------------------------
    @staticmethod
    def _first_nav(items: tuple[MissionItem, ...], seq: int) -> MissionItem | None:
        return next((it for it in items[seq - 1:] if it.command not in DO_COMMANDS), None)

    def _begin(self, v, seq: int, run_do: bool = True) -> None:
        """Start NAV item ``seq`` and the DO items after it. DO items before it are run on the way
        (``run_do``), or skipped: those that follow the NAV item just completed ran as it started."""
        items = v.missions.items(MissionType.MISSION)
        while seq <= len(items) and items[seq - 1].command in DO_COMMANDS:
            if run_do:
                self._run_do(v, items[seq - 1])
            seq += 1
        if seq > len(items):
            self._complete(v)
            return
        self.seq = seq
        item = items[seq - 1]
        v.outbox.append(MissionProgress(seq))
        self._say(v, f"Mission: {seq} {COMMAND_TEXT[item.command]}")
        self._start_nav(v, item)
        nxt = seq + 1
        while nxt <= len(items) and items[nxt - 1].command in DO_COMMANDS:
            self._run_do(v, items[nxt - 1])
            nxt += 1

    def _run_do(self, v, item: MissionItem) -> None:
        self._say(v, f"Mission: {item.seq} {COMMAND_TEXT[item.command]}")
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
            v.change_speed(int(item.param1), float(item.param2))

    def _complete(self, v) -> None:
        """The mission is over: hold position in the air, disarm on the ground (ModeAuto::exit_mission)."""
        self.state = MissionState.COMPLETE
        self.leg = Leg.LOITER
        if not v.sim.flying or v.sim.on_ground:
            v.disarm(force=True)
        else:
            v.sim.shaper.set_position(stopping_point(v.sim.shaper))

    def _target(self, v, item: MissionItem) -> tuple[float, float, float]:
        """An item's position (m, ENU about home): lat/lon 0 is here, altitude 0 the present one."""
        here = v.sim.nav_pos_enu_m()
        if item.z == 0:
            h = here[2]
        else:
            h = item.z if item.frame in RELATIVE_FRAMES else item.z - v.home.alt_amsl_m
        if item.x == 0 and item.y == 0:
            return float(here[0]), float(here[1]), float(h)
        enu = geodetic_to_enu(item.lat_deg, item.lon_deg, v.home.alt_amsl_m + h, v.home)
        return float(enu[0]), float(enu[1]), float(h)

    def _fly_to(self, v, goal: tuple[float, float, float], leg: Leg, face: bool = True) -> None:
        self._goal, self.leg = goal, leg
        v.sim.shaper.set_position(goal)
        if face and v.params["WP_YAW_BEHAVIOR"] != 0:
            v.sim.yaw_target = bearing_to(v.sim, goal[:2]) or v.sim.yaw_target

    def _start_nav(self, v, item: MissionItem) -> None:
        c = item.command
        here = v.sim.nav_pos_enu_m()
        if c == M.MAV_CMD_NAV_TAKEOFF:
            h = item.z if item.frame in RELATIVE_FRAMES else item.z - v.home.alt_amsl_m
            goal = (float(here[0]), float(here[1]), max(float(h), float(here[2])))
            if not v.sim.flying or v.sim.on_ground:
                v.lift_off(goal[2])
            self._fly_to(v, goal, Leg.TAKEOFF, face=False)
        elif c == M.MAV_CMD_NAV_WAYPOINT:
            self._fly_to(v, self._target(v, item), Leg.WAYPOINT)
        elif c == M.MAV_CMD_NAV_LAND:
            x, y, _ = self._target(v, item) if (item.x or item.y) else here
            self._fly_to(v, (float(x), float(y), float(here[2])), Leg.APPROACH)
        elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            rtl_m = max(float(here[2]), v.params["RTL_ALT"] / CM_PER_M)
            self._fly_to(v, (float(here[0]), float(here[1]), rtl_m), Leg.RTL_CLIMB, face=False)

    def _reached(self, v) -> None:
        """The current NAV item is complete: report it and start the next."""
        v.outbox.append(MissionProgress(self.seq, reached=True))
        self._begin(v, self.seq + 1, run_do=False)

    def update(self, v) -> None:
        """At the logic rate, in AUTO: advance the current NAV item."""
        if self.state is not MissionState.ACTIVE:
            return
        if not v.armed:
            # disarmed under AUTO (a landing's touchdown, or by hand): the mission is over
            if self.leg is Leg.DESCENT:
                v.outbox.append(MissionProgress(self.seq, reached=True))
            self.state, self.leg = MissionState.COMPLETE, Leg.NONE
            return
        if self.seq > len(v.missions.items(MissionType.MISSION)):
            self._complete(v)          # the mission was cleared or shortened under it
            return
        sim, goal = v.sim, self._goal
        pos = sim.nav_pos_enu_m()
        if self.leg is Leg.TAKEOFF and sim.shaper.pos[2] >= goal[2] - TAKEOFF_DONE_M:
            self._reached(v)
        elif self.leg is Leg.WAYPOINT and math.dist(pos, goal) <= v.params["WPNAV_RADIUS"] / CM_PER_M:
            item = v.missions.items(MissionType.MISSION)[self.seq - 1]
            self.leg, self._hold_until_s = Leg.HOLD, v.t_s + max(float(item.param1), 0.0)
        elif self.leg is Leg.HOLD and v.t_s >= self._hold_until_s:
            self._say(v, f"Reached command #{self.seq}")
            self._reached(v)
        elif self.leg is Leg.RTL_CLIMB and abs(pos[2] - goal[2]) < RTL_CLIMB_DONE_M:
            self._fly_to(v, (0.0, 0.0, goal[2]), Leg.RTL_RETURN)
        elif self.leg in (Leg.RTL_RETURN, Leg.APPROACH) and math.hypot(pos[0] - goal[0], pos[1] - goal[1]) < RTL_HOME_RADIUS_M:
            self._fly_to(v, (goal[0], goal[1], DESCENT_TARGET_REL_M), Leg.DESCENT, face=False)

    @staticmethod
    def _say(v, text: str) -> None:
        v.outbox.append(StatusText(Severity.INFO, text))
