"""GUIDED position targets from MAVLink: SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT
and MAV_CMD_DO_REPOSITION, converted to the vehicle's home-relative ENU frame.

Altitude datums (MAVLink's MAV_FRAME): GLOBAL / GLOBAL_INT altitudes are AMSL, GLOBAL_RELATIVE_ALT(_INT)
altitudes are above home. Yaw on the wire is a compass heading (rad from north, clockwise); the vehicle
takes an ENU yaw (rad from east, counter-clockwise).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import (TYPEMASK_POSITION_IGNORE, TYPEMASK_VELOCITY_IGNORE, TYPEMASK_YAW_IGNORE,
                              TYPEMASK_YAW_RATE_IGNORE, CopterMode, MavResult)
from skynet.frames import geodetic_to_enu
from sitl.mavlink.wire import from_deg_e7
from sitl.vehicle import Vehicle

#: type_mask bits (POSITION_TARGET_TYPEMASK): all three position or velocity components ignored
POSITION_IGNORE = TYPEMASK_POSITION_IGNORE
VELOCITY_IGNORE = TYPEMASK_VELOCITY_IGNORE
YAW_IGNORE = TYPEMASK_YAW_IGNORE
YAW_RATE_IGNORE = TYPEMASK_YAW_RATE_IGNORE

RELATIVE_ALT_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
AMSL_FRAMES = (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL)
#: DO_REPOSITION param2 "ground speed" and the speed type of MAV_CMD_DO_CHANGE_SPEED it sets (ground speed)
GROUND_SPEED_TYPE = 1


def _yaw_enu(heading_rad: float) -> float:
    return math.pi / 2 - float(heading_rad)


def apply_target(v: Vehicle, pos_enu_m, vel_enu_mps, type_mask: int, yaw_heading_rad: float,
                 yaw_rate_ned_radps: float) -> None:
    """A position / velocity / yaw target as ``type_mask`` selects (accelerations are not supported)."""
    use_pos = (type_mask & POSITION_IGNORE) != POSITION_IGNORE
    use_vel = (type_mask & VELOCITY_IGNORE) != VELOCITY_IGNORE
    yaw = None if type_mask & YAW_IGNORE else _yaw_enu(yaw_heading_rad)
    rate = None if type_mask & YAW_RATE_IGNORE else -float(yaw_rate_ned_radps)
    v.set_target(pos_enu_m if use_pos else None, vel_enu_mps if use_vel else None, yaw, rate)


def target_local_ned(v: Vehicle, msg) -> None:
    """SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED (about home), LOCAL_OFFSET_NED (from here), or
    BODY_NED / BODY_OFFSET_NED (from here, rotated by the heading); other frames are ignored."""
    sim = v.sim
    n, e, d = msg.x, msg.y, msg.z
    vn, ve, vd = msg.vx, msg.vy, msg.vz
    frame = msg.coordinate_frame
    here = sim.nav_pos_enu_m()
    if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        h = math.pi / 2 - sim.att_rpy_rad[2]
        c, s = math.cos(h), math.sin(h)
        n, e = c * n - s * e, s * n + c * e
        vn, ve = c * vn - s * ve, s * vn + c * ve
        pos = (here[0] + e, here[1] + n, here[2] - d)
    elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
        pos = (here[0] + e, here[1] + n, here[2] - d)
    elif frame == M.MAV_FRAME_LOCAL_NED:
        pos = (e, n, -d)
    else:
        return
    apply_target(v, pos, (ve, vn, -vd), msg.type_mask, msg.yaw, msg.yaw_rate)


def _height_rel_m(v: Vehicle, frame: int, alt_m: float) -> float | None:
    """Height above home (m) of a wire altitude in ``frame``, None for a frame we do not take."""
    if frame in RELATIVE_ALT_FRAMES:
        return float(alt_m) + v.relative_frame_bias_m
    if frame in AMSL_FRAMES:
        return float(alt_m) - v.home_alt_amsl_m
    return None


def _enu_of(v: Vehicle, lat_deg: float, lon_deg: float, height_rel_m: float) -> tuple[float, float, float]:
    enu = geodetic_to_enu(lat_deg, lon_deg, v.home_alt_amsl_m + height_rel_m, v.home)
    return float(enu[0]), float(enu[1]), height_rel_m


def target_global_int(v: Vehicle, msg) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT in a relative-altitude or an AMSL frame; others are ignored."""
    height_rel_m = _height_rel_m(v, msg.coordinate_frame, msg.alt)
    if height_rel_m is None:
        return
    pos = (0.0, 0.0, 0.0)
    if (msg.type_mask & POSITION_IGNORE) != POSITION_IGNORE:
        pos = _enu_of(v, from_deg_e7(msg.lat_int), from_deg_e7(msg.lon_int), height_rel_m)
    apply_target(v, pos, (msg.vy, msg.vx, -msg.vz), msg.type_mask, msg.yaw, msg.yaw_rate)


def reposition_px4(v, msg, p: list[float]) -> MavResult:
    """MAV_CMD_DO_REPOSITION on PX4: altitude AMSL whatever the frame; flown in AUTO.LOITER."""
    if msg.get_type() == "COMMAND_INT":
        lat, lon, alt = from_deg_e7(msg.x), from_deg_e7(msg.y), float(msg.z)
    else:
        lat, lon, alt = float(p[4]), float(p[5]), float(p[6])
    return v.reposition_amsl(lat, lon, alt, bool(int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE))


def reposition(v: Vehicle, msg, p: list[float]) -> MavResult:
    """MAV_CMD_DO_REPOSITION (what MAVSDK's goto_location sends): a GUIDED position target; with
    MAV_DO_REPOSITION_FLAGS_CHANGE_MODE it switches to GUIDED first, as ArduCopter does.
    ``p``: param1..7 (speed m/s, flags, -, yaw deg, lat, lon, alt)."""
    if not (v.armed and v.sim.flying):
        return MavResult.FAILED
    if v.mode != CopterMode.GUIDED:
        if not int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return MavResult.FAILED
        v.set_mode(CopterMode.GUIDED)
    if msg.get_type() == "COMMAND_INT":
        lat, lon, alt = from_deg_e7(msg.x), from_deg_e7(msg.y), float(msg.z)
        height_rel_m = float(alt) if msg.frame in RELATIVE_ALT_FRAMES else alt - v.home_alt_amsl_m
    else:
        lat, lon, alt = float(p[4]), float(p[5]), float(p[6])
        height_rel_m = alt
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
        return MavResult.FAILED
    enu = _enu_of(v, lat, lon, height_rel_m)
    yaw = None if not math.isfinite(p[3]) else _yaw_enu(math.radians(p[3]))
    if p[0] > 0:
        v.change_speed(GROUND_SPEED_TYPE, float(p[0]))
    v.set_target(enu, None, yaw, None)
    return MavResult.ACCEPTED
