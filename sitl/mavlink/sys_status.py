"""SYS_STATUS as ArduCopter fills it: the sensor present / enabled / health bits and the battery monitor.

The bits follow GCS::update_sensor_status_flags and GCS_Copter::update_vehicle_sensor_status_flags
(ArduPilot 4.6) for what our vehicle has: AHRS, compass, barometer, GPS, battery, IMU, logging, motor
outputs, pre-arm checks, terrain (TERRAIN_ENABLE 1), the RC receiver once its channels appear, the
rate / attitude / yaw controllers always, altitude and position control by mode, and the geofence
(AC_Fence::sys_status_*): with FENCE_TYPE's default the fence is present, it is enabled only with
FENCE_ENABLE, and it is healthy unless breached, so a disabled fence reads present, not enabled,
healthy (no "fence breach" in a ground station).

The battery is ArduPilot's analog monitor (BATT_MONITOR 4): voltage, current, and the remaining
capacity 100 (1 - consumed / BATT_CAPACITY) %.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode
from sitl.vehicle import Vehicle

ALWAYS_PRESENT = (M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                  | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_SENSOR_3D_GYRO
                  | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_LOGGING | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                  | M.MAV_SYS_STATUS_PREARM_CHECK | M.MAV_SYS_STATUS_TERRAIN | M.MAV_SYS_STATUS_GEOFENCE
                  | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                  | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                  | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
#: Enabled and healthy whatever the state (present sensors that never fail here)
ALWAYS_ENABLED_HEALTHY = (M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_3D_MAG
                          | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_3D_GYRO
                          | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_LOGGING
                          | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_TERRAIN
                          | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                          | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION)
POSITION_CONTROL = M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
#: Modes with automatic altitude and horizontal position control, and with altitude control only
#: (mode numbers, as some are not in CopterMode: 18 THROW, 19 AVOID_ADSB, 15 AUTOTUNE, 20 GUIDED_NOGPS,
#: 22 FLOWHOLD)
XY_Z_MODES = {CopterMode.AUTO, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.CIRCLE,
              CopterMode.LAND, CopterMode.POSHOLD, CopterMode.BRAKE, CopterMode.SMART_RTL, 18, 19}
Z_MODES = {CopterMode.ALT_HOLD, CopterMode.SPORT, 15, 20, 22}
PERCENT = 100.0


def rc_present(v: Vehicle) -> bool:
    """Whether the RC receiver's channels have appeared (the mode channel, a few seconds after boot)."""
    return v.cfg.rc_mode_switch and v.t_s >= v.cfg.rc_switch_at_s


def sensor_flags(v: Vehicle, gps_fix: int, fence_breached: bool) -> tuple[int, int, int]:
    """(present, enabled, health) of ArduCopter; ``gps_fix``: GPS_RAW_INT.fix_type now."""
    p = v.params
    present = ALWAYS_PRESENT
    enabled = ALWAYS_ENABLED_HEALTHY | M.MAV_SYS_STATUS_SENSOR_GPS
    health = ALWAYS_ENABLED_HEALTHY
    if gps_fix >= M.GPS_FIX_TYPE_3D_FIX:
        health |= M.MAV_SYS_STATUS_SENSOR_GPS
    if p.get("BATT_MONITOR", 0):
        enabled |= M.MAV_SYS_STATUS_SENSOR_BATTERY
    health |= M.MAV_SYS_STATUS_SENSOR_BATTERY
    if p.get("ARMING_CHECK", 0):
        enabled |= M.MAV_SYS_STATUS_PREARM_CHECK
        if v.armed or v.ekf_ready:
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
    mode = int(v.mode)
    if mode in XY_Z_MODES:
        enabled |= POSITION_CONTROL
        health |= POSITION_CONTROL
    elif mode in Z_MODES:
        enabled |= M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        health |= M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    if rc_present(v):
        present |= M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        enabled |= M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        health |= M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    if p.get("FENCE_ENABLE", 0):
        enabled |= M.MAV_SYS_STATUS_GEOFENCE
    if not fence_breached:
        health |= M.MAV_SYS_STATUS_GEOFENCE
    return present, enabled, health


def battery_remaining_pct(v: Vehicle) -> int:
    """ArduPilot's remaining capacity, 0..100 %, from the consumed mAh and BATT_CAPACITY."""
    capacity = v.params.get("BATT_CAPACITY", 0.0)
    if capacity <= 0:
        return int(round(v.sim.soc * PERCENT))
    return int(round(min(max(PERCENT * (1.0 - v.mah_used / capacity), 0.0), PERCENT)))
