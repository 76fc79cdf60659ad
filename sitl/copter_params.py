"""The ArduCopter parameters the SITL has, with ArduCopter's defaults (units as ArduPilot's: cm, cm/s,
cdeg, s) and how MAV_CMD_DO_CHANGE_SPEED maps onto them."""

from __future__ import annotations

import dataclasses
import math

from sitl.sim import Sim

DEFAULT_PARAMS: dict[str, float] = {
    "SYSID_THISMAV": 1.0, "MAV_SYSID": 1.0,        # 4.7 renamed SYSID_THISMAV to MAV_SYSID: serve both
    "WPNAV_SPEED": 500.0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0, "WPNAV_ACCEL": 250.0,
    "LAND_SPEED": 50.0, "RTL_ALT": 1500.0, "WP_YAW_BEHAVIOR": 2.0, "ANGLE_MAX": 3000.0,
    "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0, "BATT_LOW_VOLT": 14.0, "ARMING_CHECK": 1.0,
    "DISARM_DELAY": 10.0, "GUID_TIMEOUT": 3.0,
}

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
