"""COMMAND_LONG / COMMAND_INT dispatch and SET_MODE, answered with COMMAND_ACK on the link they came from.

Anything not handled here gets MAV_RESULT_UNSUPPORTED. SET_MODE is acknowledged with command 11 (the
SET_MODE message id), as ArduPilot does. On ArduPilot every FAILED or DENIED answer is explained in a
STATUSTEXT (the vehicle's own, else :func:`sitl.mavlink.refusals.explain`), and the vehicle's texts go
out before the ACK, as ArduPilot sends them while it handles the command.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode, MavResult, Severity
from sitl.mavlink.camera_trigger import CameraTrigger
from sitl.mavlink.link import Link
from sitl.mavlink.refusals import explain, mode_refusal
from sitl.mavlink.streams import set_message_interval
from sitl.mavlink.targets import reposition, reposition_px4
from sitl.mavlink.telemetry import Telemetry
from sitl.mavlink.wire import command_ack, flag
from sitl.vehicle import StatusText, Vehicle
from sitl.vehicle_config import Dialect

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming / disarming past the checks (ArduPilot's magic)
FORCE_ARM_DISARM_MAGIC = 21196
#: The ACK of a SET_MODE message carries this "command" (ArduPilot: the message id of SET_MODE)
SET_MODE_ACK_COMMAND = M.MAVLINK_MSG_ID_SET_MODE
#: The results a STATUSTEXT must explain
REFUSED = {MavResult.FAILED, MavResult.DENIED}
#: DO_PAUSE_CONTINUE param1: 0 pause, 1 continue
PAUSE, CONTINUE = 0, 1


def command_params(msg) -> list[float]:
    """param1..7 of a COMMAND_LONG, or param1..4 and x, y, z of a COMMAND_INT."""
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    if msg.get_type() == "COMMAND_LONG":
        return p + [msg.param5, msg.param6, msg.param7]
    return p + [msg.x, msg.y, msg.z]


class CommandHandler:
    """Runs commands on one vehicle; telemetry answers REQUEST_MESSAGE, the trigger drives the camera."""

    def __init__(self, vehicle: Vehicle, tel: Telemetry, trigger: CameraTrigger,
                 flush: Callable[[], None] | None = None):
        self.v = vehicle
        self.tel = tel
        self.trigger = trigger
        #: sends the vehicle's pending texts and events to every link (the endpoint's outbox drain)
        self.flush = flush or (lambda: None)
        #: GUIDED's destination while DO_PAUSE_CONTINUE holds it (ENU about home, m)
        self._paused_goal: list | None = None

    def handle_command(self, link: Link, msg) -> None:
        """A COMMAND_LONG / COMMAND_INT: run it and ACK it (unless the command sent its own ACK)."""
        said = len(self.v.outbox)
        result = self.command(link, msg)
        if result is not None:
            self._explain(result, said, lambda: explain(self.v, msg.command, command_params(msg)))
            link.send(command_ack(link.enc, msg.command, result, msg))

    def handle_set_mode(self, link: Link, msg) -> None:
        """SET_MODE: custom_mode is the dialect's (an ArduCopter mode number, PX4's main/sub word)."""
        said = len(self.v.outbox)
        result = self.v.set_custom_mode(msg.custom_mode)
        self._explain(result, said, lambda: mode_refusal(int(msg.custom_mode)))
        link.send(command_ack(link.enc, SET_MODE_ACK_COMMAND, result, msg))

    def _explain(self, result: MavResult, said: int, why: Callable[[], str]) -> None:
        """ArduPilot: a refusal the vehicle did not explain (its outbox did not grow) gets ``why()``; then
        the vehicle's texts go out ahead of the ACK."""
        if self.v.dialect is not Dialect.ARDUPILOT:
            return
        if result in REFUSED and len(self.v.outbox) <= said:
            self.v.outbox.append(StatusText(Severity.WARNING, why()))
        self.flush()

    def pause_continue(self, what: int) -> MavResult:
        """MAV_CMD_DO_PAUSE_CONTINUE (ArduCopter): GUIDED in flight stops at its stopping point and
        continues to the held destination; other modes cannot ("Failed to pause" / "Failed to resume")."""
        v, sp = self.v, self.v.sim.shaper
        flying = v.armed and v.sim.flying and v.mode == CopterMode.GUIDED
        if what == PAUSE:
            if not flying:
                v.outbox.append(StatusText(Severity.INFO, "Failed to pause"))
                return MavResult.FAILED
            if self._paused_goal is None and sp.goal_pos is not None:
                self._paused_goal = list(sp.goal_pos)
            v.set_target(pos_enu_m=v.sim.nav_pos_enu_m())
            return MavResult.ACCEPTED
        if what == CONTINUE:
            if not flying:
                v.outbox.append(StatusText(Severity.INFO, "Failed to resume"))
                return MavResult.FAILED
            if self._paused_goal is not None:
                v.set_target(pos_enu_m=self._paused_goal)
                self._paused_goal = None
            return MavResult.ACCEPTED
        return MavResult.DENIED

    def command(self, link: Link, msg) -> MavResult | None:
        """Execute a COMMAND_LONG / COMMAND_INT; returns the ACK result, None if already acknowledged."""
        v = self.v
        c = msg.command
        p = command_params(msg)
        if c == M.MAV_CMD_DO_SET_MODE:
            return v.do_set_mode(p[0], p[1], p[2])
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = math.isfinite(p[1]) and int(round(p[1])) == FORCE_ARM_DISARM_MAGIC  # MAVSDK sends NaN
            return v.arm(force) if flag(p[0]) else v.disarm(force)
        if c == M.MAV_CMD_NAV_TAKEOFF:
            return v.takeoff_command(float(p[6]))
        if c == M.MAV_CMD_NAV_LAND:
            return v.land()
        if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return v.rtl()
        if c == M.MAV_CMD_DO_REPOSITION:
            return reposition_px4(v, msg, p) if v.dialect is Dialect.PX4 else reposition(v, msg, p)
        if c == M.MAV_CMD_CONDITION_YAW:
            return v.condition_yaw(p[0], p[1], int(p[2]), flag(p[3]))
        if c == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return MavResult.ACCEPTED if v.auto.set_current(v, int(p[0])) else MavResult.FAILED
        if c == M.MAV_CMD_DO_PAUSE_CONTINUE and v.mode == CopterMode.AUTO:  # GUIDED's pause is below
            result = v.auto.pause_continue(v, flag(p[0]))
            if result is MavResult.FAILED:
                v.outbox.append(StatusText(Severity.INFO, "Failed to resume" if flag(p[0]) else "Failed to pause"))
            return result
        if c == M.MAV_CMD_DO_CHANGE_SPEED:
            return v.change_speed(int(p[0]), float(p[1]))
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return set_message_interval(link, int(p[0]), p[1], v.t_s, v.dialect)
        if c == M.MAV_CMD_REQUEST_MESSAGE or c == M.MAV_CMD_GET_HOME_POSITION:
            mid = int(p[0]) if c == M.MAV_CMD_REQUEST_MESSAGE else M.MAVLINK_MSG_ID_HOME_POSITION
            out = self.tel.build(mid)
            if out is None:
                return MavResult.FAILED
            self._ack_then(link, msg, out)
            return None
        if c == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack_then(link, msg, self.tel.build(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
            return None
        if c == M.MAV_CMD_IMAGE_START_CAPTURE:
            return self.trigger.start(p[1], p[2])
        if c == M.MAV_CMD_IMAGE_STOP_CAPTURE:
            return self.trigger.stop()
        if c == M.MAV_CMD_DO_DIGICAM_CONTROL:
            return self.trigger.digicam_control(p)
        if v.dialect is Dialect.ARDUPILOT:
            if c == M.MAV_CMD_DO_PAUSE_CONTINUE:
                return self.pause_continue(int(p[0]))
            if c == M.MAV_CMD_DO_MOTOR_TEST:
                return self.tel.motor_test.start(p[0], p[1], p[2], p[3], p[4])
        return MavResult.UNSUPPORTED

    @staticmethod
    def _ack_then(link: Link, cmd, out) -> None:
        """ACCEPTED first, then the requested message (ArduPilot's order)."""
        link.send(command_ack(link.enc, cmd.command, MavResult.ACCEPTED, cmd))
        link.send(out)
