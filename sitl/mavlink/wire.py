"""MAVLink wire units: the integer scalings of the common message set, and the encoders' conversions.

Every field's unit is the MAVLink common.xml one: lat/lon in degE7, altitudes in mm, speeds in cm/s,
headings in cdeg, voltages in mV, currents in cA, energy in hJ, times in us.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

DEGE7_PER_DEG = 1e7
MM_PER_M = 1000.0
CM_PER_M = 100.0
CDEG_PER_DEG = 100.0
CDEG_PER_TURN = 36000
MV_PER_V = 1000.0
CA_PER_A = 100.0
HJ_PER_WH = 36.0                 # 1 Wh = 3600 J = 36 hJ
US_PER_S = 1e6
MS_PER_S = 1000.0
PERCENT = 100.0

#: uint16 "value unknown / cell absent" of BATTERY_STATUS.voltages, and the largest real value
UINT16_UNKNOWN = 65535
UINT16_MAX_VALID = 65534
#: int16 "temperature unknown" of BATTERY_STATUS.temperature
INT16_UNKNOWN = 32767

#: STATUSTEXT.text and CAMERA_IMAGE_CAPTURED.file_url capacities, bytes
STATUSTEXT_LEN = 50
FILE_URL_LEN = 205

#: A float command parameter read as a flag (ArduPilot: >= 0.5 is set)
FLAG_THRESHOLD = 0.5


def deg_e7(deg: float) -> int:
    """Degrees -> degE7."""
    return int(round(deg * DEGE7_PER_DEG))


def from_deg_e7(value: int) -> float:
    """degE7 -> degrees."""
    return value / DEGE7_PER_DEG


def mm(m: float) -> int:
    """Metres -> mm."""
    return int(round(m * MM_PER_M))


def cm(m: float) -> int:
    """Metres (or m/s) -> cm (or cm/s)."""
    return int(round(m * CM_PER_M))


def heading_deg(yaw_enu_rad: float) -> float:
    """Compass heading [0, 360) deg of an ENU yaw (rad from east, counter-clockwise)."""
    return math.degrees(math.pi / 2 - yaw_enu_rad) % 360


def heading_cdeg(yaw_enu_rad: float) -> int:
    """Compass heading in cdeg [0, 36000) of an ENU yaw (rad)."""
    return int(round(heading_deg(yaw_enu_rad) * CDEG_PER_DEG)) % CDEG_PER_TURN


def flag(value: float) -> bool:
    """A float command parameter as a flag."""
    return value >= FLAG_THRESHOLD


def text(s: str, size: int) -> bytes:
    """``s`` as a fixed-size char field (truncated)."""
    return s.encode()[:size]


def command_ack(enc: M.MAVLink, command: int, result: int, to) -> M.MAVLink_command_ack_message:
    """COMMAND_ACK of ``command`` addressed to the sender of message ``to``."""
    return enc.command_ack_encode(command, int(result), 0, 0, to.get_srcSystem(), to.get_srcComponent())
