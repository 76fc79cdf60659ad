"""A STATUSTEXT for every FAILED or DENIED COMMAND_ACK that the vehicle did not explain itself.

ArduCopter explains most refusals ("Arm: ...", "Mode change to RTL failed: requires position", "No such
mode 99", "Failed to pause"); where it stays silent (a takeoff refused) a ground station user sees only
the result code, so we say why, from the vehicle's state at the refusal. Pure: returns the text.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode
from sitl.mode_rules import UNSIMULATED_MODES
from sitl.vehicle import Vehicle

def command_name(command: int) -> str:
    """MAV_CMD_NAV_TAKEOFF -> "NAV_TAKEOFF" (the number when unknown)."""
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def mode_refusal(mode: int) -> str:
    """Why a mode change to ``mode`` (an ArduCopter mode number) failed."""
    if mode in UNSIMULATED_MODES:
        return f"Mode change to {UNSIMULATED_MODES[mode]} failed: not modelled"
    try:
        return f"Mode change to {CopterMode(mode).name} failed"
    except ValueError:
        return f"No such mode {mode}"


def takeoff_refusal(v: Vehicle, alt_rel_m: float) -> str:
    """Why NAV_TAKEOFF to ``alt_rel_m`` (m above home) failed (ArduCopter's do_user_takeoff conditions)."""
    if not v.armed:
        return "Takeoff failed: not armed"
    if v.mode != CopterMode.GUIDED:
        return f"Takeoff failed: not in GUIDED ({v.mode.name})"
    if not v.ekf_ready:
        return "Takeoff failed: requires position"
    if not (math.isfinite(alt_rel_m) and alt_rel_m > 0):
        return f"Takeoff failed: altitude {alt_rel_m:g} m not above home"
    return "Takeoff failed: already flying"


def explain(v: Vehicle, command: int, p: list[float]) -> str:
    """The text for a refused ``command`` with params ``p`` (param1..7)."""
    if command == M.MAV_CMD_DO_SET_MODE:
        return mode_refusal(int(p[1]))
    if command == M.MAV_CMD_NAV_TAKEOFF:
        return takeoff_refusal(v, float(p[6]))
    if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return "Mode change to RTL failed: requires position"
    if command == M.MAV_CMD_DO_REPOSITION:
        if not (v.armed and v.sim.flying):
            return "Reposition failed: not flying"
        if v.mode != CopterMode.GUIDED:
            return "Reposition failed: not in GUIDED (set the change-mode flag)"
        return "Reposition failed: bad location"
    if command == M.MAV_CMD_DO_CHANGE_SPEED:
        return f"Change speed failed: speed type {int(p[0])} unknown"
    if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
        return f"Message {int(p[0])} cannot be streamed"
    if command in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_GET_HOME_POSITION):
        return "Home not set yet" if command == M.MAV_CMD_GET_HOME_POSITION else f"Message {int(p[0])} not available"
    return f"{command_name(command)} failed"
