"""The messages ArduCopter streams to a ground station on request, built from the simulated state:
RC_CHANNELS, SERVO_OUTPUT_RAW, NAV_CONTROLLER_OUTPUT, MISSION_CURRENT, VIBRATION, AHRS and AHRS2.

Frames and units at this edge: NED and compass bearings in degrees (MAVLink's), PWM in us, distances
in m, vibration in m/s^2. The sim's motors sit in a "+" layout (motor 1 at +x_B forward, 2 left, 3 back,
4 right), reported in ArduCopter's QUAD "+" output order (servo 1 right, 2 left, 3 front, 4 back).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode
from sitl.mavlink.sys_status import rc_present
from sitl.mavlink.wire import deg_e7, heading_deg

#: RC_CHANNELS: the channels of ArduPilot's simulated receiver, and their values at rest (sticks
#: centred, throttle low), us; rssi 255 is "unknown"
RC_CHANNEL_COUNT = 16
RC_CENTRE_US, RC_THROTTLE_LOW_US = 1500, 1000
RC_THROTTLE_CHANNEL = 3
RSSI_UNKNOWN = 255
#: SERVO_OUTPUT_RAW: MOT_PWM_MIN / MOT_PWM_MAX (us), MOT_SPIN_ARM, MOT_SPIN_MIN, MOT_SPIN_MAX and
#: MOT_THST_EXPO (ArduCopter's defaults); the sim motor of each output, 0-based
PWM_MIN_US, PWM_MAX_US = 1000, 2000
SPIN_ARM, SPIN_MIN, SPIN_MAX = 0.10, 0.15, 0.95
THRUST_EXPO = 0.65
SIM_MOTOR_OF_SERVO = (3, 1, 0, 2)
SERVO_FIELDS = 16
UINT32_WRAP = 1 << 32
#: VIBRATION: the floor of a well-mounted flight controller and its growth with thrust, m/s^2 (under
#: 15 m/s^2 is good per ArduPilot's guide; SITL reads well under 1)
VIBE_FLOOR_MPS2 = 0.02
VIBE_PER_THRUST_MPS2 = 0.4
#: AHRS: the DCM's roll-pitch and yaw error estimates of a settled vehicle
AHRS_ERROR_RP, AHRS_ERROR_YAW = 0.002, 0.001
#: MISSION_CURRENT.mission_mode in AUTO and otherwise
MISSION_MODE_AUTO, MISSION_MODE_OTHER = 1, 0
#: NAV_CONTROLLER_OUTPUT.wp_dist ceiling (uint16), m
WP_DIST_MAX_M = 65535
#: Modes whose position controller has a destination (wp_distance / wp_bearing)
NAV_MODES = {CopterMode.GUIDED, CopterMode.RTL, CopterMode.AUTO, CopterMode.LAND, CopterMode.LOITER,
             CopterMode.BRAKE}


def rc_channels(tel):
    """RC_CHANNELS: 16 channels at rest once the receiver is present, none before."""
    v = tel.v
    if not rc_present(v):
        return tel.mav.rc_channels_encode(v.time_boot_ms, 0, *([0] * 18), RSSI_UNKNOWN)
    chans = [RC_CENTRE_US] * RC_CHANNEL_COUNT + [0, 0]
    chans[RC_THROTTLE_CHANNEL - 1] = RC_THROTTLE_LOW_US
    return tel.mav.rc_channels_encode(v.time_boot_ms, RC_CHANNEL_COUNT, *chans, RSSI_UNKNOWN)


def _pwm(thrust_frac: float) -> int:
    """The PWM that gives a thrust fraction through ArduCopter's thrust curve (MOT_THST_EXPO)."""
    f = min(max(thrust_frac, 0.0), 1.0)
    e = THRUST_EXPO
    throttle = (-(1 - e) + math.sqrt((1 - e) ** 2 + 4 * e * f)) / (2 * e)
    spin = max(SPIN_MIN + (SPIN_MAX - SPIN_MIN) * throttle, SPIN_ARM)
    return int(round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * spin))


def servo_output_raw(tel, motor_test_pwm: dict[int, int]):
    """SERVO_OUTPUT_RAW: the motors' PWM (MOT_PWM_MIN disarmed), or a motor test's output."""
    v, sim = tel.v, tel.v.sim
    out = [0] * SERVO_FIELDS
    for servo, motor in enumerate(SIM_MOTOR_OF_SERVO):
        armed_pwm = _pwm(sim.motor_thrust_n[motor] / sim.true.motor_max_n)
        out[servo] = motor_test_pwm.get(servo + 1, armed_pwm if v.armed else PWM_MIN_US)
    return tel.mav.servo_output_raw_encode(tel.unix_usec % UINT32_WRAP, 0, *out)


def nav_controller_output(tel):
    """NAV_CONTROLLER_OUTPUT: desired attitude, bearing and distance to the destination, altitude error."""
    v, sim = tel.v, tel.v.sim
    roll, pitch, _ = tel.attitude_ned()
    pos = sim.pos_enu_m
    sp = sim.shaper
    goal = sp.goal_pos if sim.flying and v.mode in NAV_MODES and sp.goal_pos is not None else None
    if goal is not None:
        de, dn = goal[0] - pos[0], goal[1] - pos[1]
        dist = min(math.hypot(de, dn), WP_DIST_MAX_M)
        bearing = heading_deg(math.atan2(dn, de)) if dist > 0 else 0.0
    else:
        dist, bearing = 0.0, 0.0
    alt_error_m = (sp.pos[2] - pos[2]) if sim.flying else 0.0
    nav_bearing = heading_deg(sim.yaw_target)
    return tel.mav.nav_controller_output_encode(math.degrees(roll), math.degrees(pitch), int(round(nav_bearing)),
                                                int(round(bearing)), int(dist), alt_error_m, 0.0, 0.0)


def mission_current(tel):
    """MISSION_CURRENT from the mission status (seq, total, MISSION_STATE) the mission code provides."""
    seq, total, state = tel.mission_status()
    mode = MISSION_MODE_AUTO if tel.v.mode == CopterMode.AUTO else MISSION_MODE_OTHER
    return tel.mav.mission_current_encode(seq, total, state, mode)


def vibration(tel):
    """VIBRATION: a floor plus a share that grows with the mean motor thrust; no clipping."""
    sim = tel.v.sim
    thrust = sum(sim.motor_thrust_n) / (len(sim.motor_thrust_n) * sim.true.motor_max_n) if tel.v.armed else 0.0
    vibe = VIBE_FLOOR_MPS2 + VIBE_PER_THRUST_MPS2 * thrust
    return tel.mav.vibration_encode(tel.unix_usec, vibe, vibe, vibe, 0, 0, 0)


def ahrs(tel):
    """AHRS (ardupilotmega): gyro drift estimates 0 and a settled DCM's error estimates."""
    return tel.mav.ahrs_encode(0.0, 0.0, 0.0, 0.0, 0.0, AHRS_ERROR_RP, AHRS_ERROR_YAW)


def ahrs2(tel):
    """AHRS2 (the secondary estimator): the same attitude (NED, rad) and position (AMSL)."""
    r, p, y = tel.attitude_ned()
    lat, lon, alt_amsl_m = tel.geodetic(tel.v.sim.nav_pos_enu_m())
    return tel.mav.ahrs2_encode(r, p, y, alt_amsl_m, deg_e7(lat), deg_e7(lon))


BUILDERS = {M.MAVLINK_MSG_ID_RC_CHANNELS: rc_channels, M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current, M.MAVLINK_MSG_ID_VIBRATION: vibration,
            M.MAVLINK_MSG_ID_AHRS: ahrs, M.MAVLINK_MSG_ID_AHRS2: ahrs2}
#: Everything this module builds (SERVO_OUTPUT_RAW needs the motor test's outputs: built by the caller)
GCS_MESSAGES = set(BUILDERS) | {M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW}
