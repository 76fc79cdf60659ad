"""Telemetry: MAVLink messages built from a vehicle's state (NED and WGS84 at this edge).

Altitude datums, as the MAVLink common set defines them: GLOBAL_POSITION_INT.alt, GPS_RAW_INT.alt,
VFR_HUD.alt, HOME_POSITION.altitude and GPS_GLOBAL_ORIGIN.altitude are AMSL; GPS_RAW_INT.alt_ellipsoid
is the height above the WGS84 ellipsoid, AMSL + the geoid separation N of the vehicle
(:attr:`sitl.vehicle.VehicleConfig.geoid_separation_m`); relative_alt is the height above home.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode
from sitl.mavlink.gcs_telemetry import BUILDERS as GCS_BUILDERS
from sitl.mavlink.gcs_telemetry import servo_output_raw
from sitl.mavlink.motor_test import MotorTest
from sitl.mavlink.sys_status import battery_remaining_pct, sensor_flags
from sitl.mavlink.wire import (CA_PER_A, HJ_PER_WH, INT16_UNKNOWN, MV_PER_V, PERCENT, UINT16_MAX_VALID,
                               UINT16_UNKNOWN, US_PER_S, cm, deg_e7, heading_cdeg, heading_deg, mm)
from skynet.geodesy import EnuToGeodetic
from sitl.sim import GpsGrade
from sitl.mavlink.px4_dialect import PX4_CAPABILITIES, PX4_VERSION, px4_heartbeat
from sitl.vehicle import Vehicle
from sitl.vehicle_config import Dialect

#: The sensors SYS_STATUS reports present and enabled on PX4 (all healthy once the EKF has a position);
#: ArduCopter's are in :mod:`sitl.mavlink.sys_status`
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)
#: SYS_STATUS.load, d% (20 %)
CPU_LOAD_DPERCENT = 200

#: GPS_RAW_INT before the EKF is ready: a 3D fix once this fraction of the EKF delay has passed
GPS_LOCK_FRACTION_OF_EKF_DELAY = 0.5
#: GPS_RAW_INT (eph, epv), HDOP and VDOP x 100, of an RTK fix and of a plain GNSS fix
DOP_X100_RTK = (3, 5)
DOP_X100_GNSS = (120, 200)
#: GPS_RAW_INT.satellites_visible with and without a fix
SATELLITES_FIX, SATELLITES_NO_FIX = 18, 4
#: Below this ground speed GPS_RAW_INT.cog is 0 (course unknown), m/s
COG_MIN_SPEED_MPS = 0.2

#: EKF_STATUS_REPORT variances (velocity, horizontal position, vertical position, compass, terrain)
EKF_VARIANCES = (0.05, 0.02, 0.02, 0.03, 0.0)

#: AUTOPILOT_VERSION.flight_sw_version: major, minor, patch and FIRMWARE_VERSION_TYPE (ArduCopter 4.6.2,
#: a release: OFFICIAL)
ARDUCOPTER_VERSION = (4, 6, 2, M.FIRMWARE_VERSION_TYPE_OFFICIAL)
#: The firmware banner ArduPilot sends on PARAM_REQUEST_LIST (the git hash is ours)
BANNER = ("ArduCopter V4.6.2 (skynet sitl)", "Frame: QUAD/PLUS")
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
#: BATTERY_STATUS.voltages has 10 cells; we report the pack voltage in the first
BATTERY_CELLS_FIELD = 10
IDENTITY_QUAT_WXYZ = [1.0, 0.0, 0.0, 0.0]


def _wrap(a: float) -> float:
    """An angle (rad) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def _version_word(major: int, minor: int, patch: int, kind: int) -> int:
    """ArduPilot's encoding: major, minor, patch and type, one byte each from the top."""
    return (major << 24) | (minor << 16) | (patch << 8) | kind


def banner() -> tuple[str, ...]:
    """The STATUSTEXT lines of ArduCopter's banner."""
    return BANNER


def _no_mission() -> tuple[int, int, int]:
    return 0, 0, M.MISSION_STATE_NO_MISSION


class Telemetry:
    """Builds MAVLink messages from a vehicle's state. ``boot_unix_s``: the wall time of simulated t = 0.

    Hooks for the mission and fence code: ``fence_breached()`` (SYS_STATUS's geofence health) and
    ``mission_status()`` -> (seq, total, MISSION_STATE) for MISSION_CURRENT."""

    def __init__(self, vehicle: Vehicle, boot_unix_s: float):
        self.v = vehicle
        self.mav = M.MAVLink(None, srcSystem=vehicle.cfg.sysid, srcComponent=1)
        self.boot_unix_s = boot_unix_s
        h = vehicle.home
        self._to_geodetic = EnuToGeodetic(h.lat_deg, h.lon_deg, h.alt_amsl_m)
        self.fence_breached: Callable[[], bool] = lambda: False
        self.mission_status: Callable[[], tuple[int, int, int]] = _no_mission
        self.motor_test = MotorTest(vehicle)
        self._mode_key = self._heartbeat_key()

    def _heartbeat_key(self) -> tuple:
        v = self.v
        return (int(v.mode), v.armed)

    def poll(self) -> list:
        """Once per slice: the messages every link gets now (ArduCopter: a HEARTBEAT at once when the mode
        or the armed state changed, as its set_mode does), and the motor test's timeout."""
        self.motor_test.poll()
        if self.v.dialect is not Dialect.ARDUPILOT:
            return []
        key = self._heartbeat_key()
        if key == self._mode_key:
            return []
        self._mode_key = key
        return [self.build(M.MAVLINK_MSG_ID_HEARTBEAT)]

    @property
    def unix_usec(self) -> int:
        """Wall time of the simulation's present, UTC us."""
        return int((self.boot_unix_s + self.v.t_s) * US_PER_S)

    def geodetic(self, pos_enu_m) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt_amsl_m) of a home-relative ENU position (m)."""
        lat, lon, _ = self._to_geodetic(float(pos_enu_m[0]), float(pos_enu_m[1]), float(pos_enu_m[2]))
        return lat, lon, self.v.home_alt_amsl_m + float(pos_enu_m[2])

    def attitude_ned(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw (rad) of the FRD body in NED, from the FLU body in ENU."""
        r, p, y = self.v.sim.att_rpy_rad
        return r, -p, _wrap(math.pi / 2 - y)

    def build(self, msgid: int):
        """The message ``msgid`` now, or None if this vehicle does not have it (yet)."""
        v, mav, sim = self.v, self.mav, self.v.sim
        tb = v.time_boot_ms
        if msgid == M.MAVLINK_MSG_ID_HEARTBEAT and v.dialect is Dialect.PX4:
            return px4_heartbeat(mav, v)
        if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            if v.mode == CopterMode.GUIDED:
                base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
            if v.armed:
                base |= M.MAV_MODE_FLAG_SAFETY_ARMED
            status = M.MAV_STATE_ACTIVE if v.armed else (M.MAV_STATE_STANDBY if v.ekf_ready else M.MAV_STATE_BOOT)
            if v.gcs_failsafe:
                status = M.MAV_STATE_CRITICAL
            return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(v.mode), status)
        if msgid == M.MAVLINK_MSG_ID_SYS_STATUS:
            if v.dialect is Dialect.ARDUPILOT:
                fix = self._gps_fix(sim.cfg.gps == GpsGrade.RTK)
                present, enabled, health = sensor_flags(v, fix, self.fence_breached())
            else:
                present = enabled = SENSORS
                health = SENSORS if v.ekf_ready else SENSORS & ~(M.MAV_SYS_STATUS_SENSOR_GPS
                                                                 | M.MAV_SYS_STATUS_PREARM_CHECK)
            return mav.sys_status_encode(present, enabled, health, CPU_LOAD_DPERCENT, int(sim.voltage_v * MV_PER_V),
                                         int(sim.current_a * CA_PER_A), self._remaining_pct(), 0, 0, 0, 0, 0, 0)
        pos = sim.nav_pos_enu_m()
        ve, vn, vu = sim.vel_enu_mps
        if msgid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt_amsl_m = self.geodetic(pos)
            return mav.global_position_int_encode(tb, deg_e7(lat), deg_e7(lon), mm(alt_amsl_m), mm(pos[2]),
                                                  cm(vn), cm(ve), cm(-vu), heading_cdeg(sim.att_rpy_rad[2]))
        if msgid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.local_position_ned_encode(tb, pos[1], pos[0], -pos[2], vn, ve, -vu)
        if msgid == M.MAVLINK_MSG_ID_ATTITUDE:
            r, p, y = self.attitude_ned()
            wp, wq, wr = sim.rates_pqr_radps
            return mav.attitude_encode(tb, r, p, y, wp, -wq, -wr)
        if msgid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            return self._gps_raw_int(pos, ve, vn)
        if msgid == M.MAVLINK_MSG_ID_VFR_HUD:
            heading = int(round(heading_deg(sim.att_rpy_rad[2]))) % 360
            thr = int(round(PERCENT * sum(sim.motor_thrust_n) / (4 * sim.true.motor_max_n)))
            return mav.vfr_hud_encode(math.hypot(ve, vn), math.hypot(ve, vn), heading, thr,
                                      v.home_alt_amsl_m + pos[2], vu)
        if msgid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            volts = ([min(int(sim.voltage_v * MV_PER_V), UINT16_MAX_VALID)]
                     + [UINT16_UNKNOWN] * (BATTERY_CELLS_FIELD - 1))
            return mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, INT16_UNKNOWN,
                                             volts, int(sim.current_a * CA_PER_A), int(v.mah_used),
                                             int(sim.energy_used_wh * HJ_PER_WH), self._remaining_pct())
        if msgid == M.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            flags = (M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT)
            if v.ekf_ready:
                flags |= (M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS
                          | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)
            else:
                flags |= M.EKF_CONST_POS_MODE
            return mav.ekf_status_report_encode(flags, *EKF_VARIANCES)
        if msgid == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return mav.system_time_encode(self.unix_usec, tb)
        if msgid == M.MAVLINK_MSG_ID_HOME_POSITION:
            if not v.home_set:
                return None
            h = v.home
            return mav.home_position_encode(deg_e7(h.lat_deg), deg_e7(h.lon_deg), mm(v.home_alt_amsl_m),
                                            0.0, 0.0, 0.0, IDENTITY_QUAT_WXYZ, 0.0, 0.0, 0.0, self.unix_usec)
        if msgid == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            if not v.home_set:
                return None
            h = v.home
            return mav.gps_global_origin_encode(deg_e7(h.lat_deg), deg_e7(h.lon_deg), mm(v.origin_alt_amsl_m),
                                                self.unix_usec)
        if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            if v.dialect is Dialect.PX4:
                return mav.autopilot_version_encode(PX4_CAPABILITIES, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                    [0] * 8, 0, 0, v.cfg.sysid)
            return mav.autopilot_version_encode(CAPABILITIES, _version_word(*ARDUCOPTER_VERSION), 0, 0, 0,
                                                [0] * 8, [0] * 8, [0] * 8, 0, 0, v.cfg.sysid)
        if v.dialect is Dialect.ARDUPILOT:
            if msgid == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
                return servo_output_raw(self, self.motor_test.pwm)
            builder = GCS_BUILDERS.get(msgid)
            if builder is not None:
                return builder(self)
        return None

    def _remaining_pct(self) -> int:
        """Battery remaining, %: ArduPilot's from the consumed capacity, PX4's from the charge."""
        if self.v.dialect is Dialect.ARDUPILOT:
            return battery_remaining_pct(self.v)
        return int(round(self.v.sim.soc * PERCENT))

    def _gps_fix(self, rtk: bool) -> int:
        """GPS_RAW_INT.fix_type now: 3D (RTK) with the EKF, before it a 3D fix after part of its delay."""
        v = self.v
        if v.ekf_ready:
            return M.GPS_FIX_TYPE_RTK_FIXED if rtk else M.GPS_FIX_TYPE_3D_FIX
        locked = v.t_s / max(v.cfg.ekf_delay_s, 1e-9) > GPS_LOCK_FRACTION_OF_EKF_DELAY
        return M.GPS_FIX_TYPE_3D_FIX if locked else M.GPS_FIX_TYPE_NO_GPS

    def _gps_raw_int(self, pos: tuple, ve: float, vn: float):
        """GPS_RAW_INT: alt AMSL, alt_ellipsoid = AMSL + N (both mm, so their difference is N exactly)."""
        v, sim = self.v, self.v.sim
        lat, lon, alt_amsl_m = self.geodetic(pos)
        rtk = sim.cfg.gps == GpsGrade.RTK
        fix = self._gps_fix(rtk)
        eph, epv = DOP_X100_RTK if rtk else DOP_X100_GNSS
        gs = math.hypot(ve, vn)
        cog = heading_cdeg(math.atan2(vn, ve)) if gs > COG_MIN_SPEED_MPS else 0
        alt_mm = mm(alt_amsl_m)
        return self.mav.gps_raw_int_encode(self.unix_usec, fix, deg_e7(lat), deg_e7(lon), alt_mm, eph, epv, cm(gs),
                                           cog, SATELLITES_FIX if fix else SATELLITES_NO_FIX,
                                           alt_ellipsoid=alt_mm + mm(v.geoid_separation_m))
