"""The ArduCopter parameters the SITL has, with ArduCopter 4.6's defaults and storage types (units as
ArduPilot's: cm, cm/s, cdeg, s), how a PARAM_SET value is stored, and how MAV_CMD_DO_CHANGE_SPEED maps onto them.

ArduPilot stores each parameter as AP_Int8, AP_Int16, AP_Int32 or AP_Float and reports that type in
PARAM_VALUE, with the value cast to float (MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT). PARAM_SET does not check
a parameter's documented @Range: it stores the value in its type (AP_Param::set_float), so an integer is
clamped to its type's limits and rounded toward zero after adding 0.01 (DISARM_DELAY, an AP_Int8, stores
300 as 127).
"""

from __future__ import annotations

import dataclasses
import enum
import math

from sitl.sim import Sim


class ParamType(enum.IntEnum):
    """A parameter's storage type, as MAV_PARAM_TYPE."""

    INT8 = 2
    INT16 = 4
    INT32 = 6
    REAL32 = 9


#: The limits of each integer type
INT_LIMITS = {ParamType.INT8: (-128, 127), ParamType.INT16: (-32768, 32767),
              ParamType.INT32: (-2147483648, 2147483647)}
#: AP_Param::set_float adds this (away from zero) before truncating to an integer
ROUNDING_ADDITION = 0.01


@dataclasses.dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: its ArduCopter 4.6 default and storage type."""

    default: float
    type: ParamType


I8, I16, I32, F = ParamType.INT8, ParamType.INT16, ParamType.INT32, ParamType.REAL32
PARAM_SPECS: dict[str, ParamSpec] = {
    # 4.7 renamed SYSID_THISMAV to MAV_SYSID: serve both
    "SYSID_THISMAV": ParamSpec(1, I16), "MAV_SYSID": ParamSpec(1, I16),
    "WPNAV_SPEED": ParamSpec(1000, F), "WPNAV_SPEED_UP": ParamSpec(250, F), "WPNAV_SPEED_DN": ParamSpec(150, F),
    "WPNAV_ACCEL": ParamSpec(250, F), "LAND_SPEED": ParamSpec(50, I16), "RTL_ALT": ParamSpec(1500, I32),
    "WP_YAW_BEHAVIOR": ParamSpec(2, I8), "ANGLE_MAX": ParamSpec(3000, I16), "FS_GCS_ENABLE": ParamSpec(0, I8),
    "FS_GCS_TIMEOUT": ParamSpec(5, F), "ARMING_CHECK": ParamSpec(1, I32), "DISARM_DELAY": ParamSpec(10, I8),
    "GUID_TIMEOUT": ParamSpec(3, F), "FENCE_ENABLE": ParamSpec(0, I8),
    # the battery monitor of ArduPilot's SITL (analog voltage and current), sized for the Solo's 4S 5200 mAh
    # pack we simulate; BATT_LOW_VOLT is set for that pack (ArduPilot's default, 10.5 V, suits a 3S one)
    "BATT_MONITOR": ParamSpec(4, I8), "BATT_CAPACITY": ParamSpec(5200, I32), "BATT_LOW_VOLT": ParamSpec(14.0, F),
}
DEFAULT_PARAMS: dict[str, float] = {name: float(spec.default) for name, spec in PARAM_SPECS.items()}


def param_type(name: str) -> ParamType:
    """The storage type of ``name`` (REAL32 for a name without a spec)."""
    spec = PARAM_SPECS.get(name)
    return spec.type if spec is not None else ParamType.REAL32


def stored_value(name: str, value: float) -> float:
    """What ArduPilot stores for PARAM_SET ``name`` = ``value`` (finite): clamped and truncated in its type."""
    kind = param_type(name)
    if kind is ParamType.REAL32:
        return float(value)
    lo, hi = INT_LIMITS[kind]
    v = value + math.copysign(ROUNDING_ADDITION, value)
    return float(int(min(max(v, lo), hi)))


#: The two names of the system id parameter: setting one sets the other
SYSID_PARAMS = ("SYSID_THISMAV", "MAV_SYSID")

#: MAV_CMD_DO_CHANGE_SPEED speed type -> the parameter it sets (0 airspeed and 1 ground speed are the
#: same for a copter; 2 climb, 3 descent)
SPEED_PARAM_OF_TYPE = {0: "WPNAV_SPEED", 1: "WPNAV_SPEED", 2: "WPNAV_SPEED_UP", 3: "WPNAV_SPEED_DN"}

CM_PER_M = 100.0
CDEG_PER_DEG = 100.0
#: The smallest WPNAV speed or acceleration the vehicle uses, cm/s (cm/s^2)
WPNAV_MIN_CM = 10.0
#: PSC_JERK_XY, m/s^3
PSC_JERK_XY_MPS3 = 5.0


def wpnav_mps(params: dict[str, float], name: str) -> float:
    """A WPNAV speed (m/s) or acceleration (m/s^2) from its parameter (cm/s, cm/s^2), floored."""
    return max(params[name], WPNAV_MIN_CM) / CM_PER_M


def apply_speeds(params: dict[str, float], sim: Sim) -> None:
    """Set the reference shaper's limits and the tilt limit from WPNAV_* and ANGLE_MAX."""
    sp = sim.shaper
    sp.speed_xy = wpnav_mps(params, "WPNAV_SPEED")
    sp.speed_up = wpnav_mps(params, "WPNAV_SPEED_UP")
    sp.speed_dn = wpnav_mps(params, "WPNAV_SPEED_DN")
    sp.accel_xy = wpnav_mps(params, "WPNAV_ACCEL")
    sp.jerk_xy = PSC_JERK_XY_MPS3
    sim.pos_ctrl.k = dataclasses.replace(sim.pos_ctrl.k,
                                         angle_max_rad=math.radians(params["ANGLE_MAX"] / CDEG_PER_DEG))
