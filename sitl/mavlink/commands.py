"""COMMAND_LONG / COMMAND_INT dispatch and SET_MODE, answered with COMMAND_ACK on the link they came from.

Anything not handled here gets MAV_RESULT_UNSUPPORTED. SET_MODE is acknowledged with command 11 (the
SET_MODE message id), as ArduPilot does.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import MavResult
from sitl.mavlink.camera_trigger import CameraTrigger
from sitl.mavlink.link import Link
from sitl.mavlink.streams import set_message_interval
from sitl.mavlink.targets import reposition, reposition_px4
from sitl.mavlink.telemetry import Telemetry
from sitl.mavlink.wire import command_ack, flag
from sitl.vehicle import Vehicle
from sitl.vehicle_config import Dialect

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming / disarming past the checks (ArduPilot's magic)
FORCE_ARM_DISARM_MAGIC = 21196
#: The ACK of a SET_MODE message carries this "command" (ArduPilot: the message id of SET_MODE)
SET_MODE_ACK_COMMAND = M.MAVLINK_MSG_ID_SET_MODE


def command_params(msg) -> list[float]:
    """param1..7 of a COMMAND_LONG, or param1..4 and x, y, z of a COMMAND_INT."""
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    if msg.get_type() == "COMMAND_LONG":
        return p + [msg.param5, msg.param6, msg.param7]
    return p + [msg.x, msg.y, msg.z]


class CommandHandler:
    """Runs commands on one vehicle; telemetry answers REQUEST_MESSAGE, the trigger drives the camera."""

    def __init__(self, vehicle: Vehicle, tel: Telemetry, trigger: CameraTrigger):
        self.v = vehicle
        self.tel = tel
        self.trigger = trigger

    def handle_command(self, link: Link, msg) -> None:
        """A COMMAND_LONG / COMMAND_INT: run it and ACK it (unless the command sent its own ACK)."""
        result = self.command(link, msg)
        if result is not None:
            link.send(command_ack(link.enc, msg.command, result, msg))

    def handle_set_mode(self, link: Link, msg) -> None:
        """SET_MODE: custom_mode is the dialect's (an ArduCopter mode number, PX4's main/sub word)."""
        result = self.v.set_custom_mode(msg.custom_mode)
        link.send(command_ack(link.enc, SET_MODE_ACK_COMMAND, result, msg))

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
        if c == M.MAV_CMD_DO_PAUSE_CONTINUE:
            return v.auto.pause_continue(v, flag(p[0]))
        if c == M.MAV_CMD_DO_CHANGE_SPEED:
            return v.change_speed(int(p[0]), float(p[1]))
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return set_message_interval(link, int(p[0]), p[1], v.t_s)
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
        return MavResult.UNSUPPORTED

    @staticmethod
    def _ack_then(link: Link, cmd, out) -> None:
        """ACCEPTED first, then the requested message (ArduPilot's order)."""
        link.send(command_ack(link.enc, cmd.command, MavResult.ACCEPTED, cmd))
        link.send(out)
