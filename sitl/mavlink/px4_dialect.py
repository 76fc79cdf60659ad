"""What PX4 says on MAVLink that ArduCopter says differently: its HEARTBEAT, its AUTOPILOT_VERSION,
and the streams it sends a companion link unasked (PX4 v1.15 measured:
/work/shared/reference/px4-offboard-notes.md sections 1 and 2)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.px4 import Px4Main, Px4Mode

#: AUTOPILOT_VERSION of PX4 v1.15.4: flight_sw_version and capabilities (no SET_POSITION_TARGET_GLOBAL_INT
#: bit, although the message is honoured)
PX4_VERSION = 0x010F0400
PX4_CAPABILITIES = 0xE8FF
#: HEARTBEAT.base_mode before the armed bit: AUTO modes, OFFBOARD, and the RC (manual input) modes
BASE_AUTO = 0x1D
BASE_OFFBOARD = 0x11
BASE_MANUAL = 0x51
ARMED_BIT = M.MAV_MODE_FLAG_SAFETY_ARMED
#: system_status during a failsafe (MAV_STATE_CRITICAL)
STATUS_FAILSAFE = M.MAV_STATE_CRITICAL

#: Streams on the onboard link from the start, Hz (PX4's, ATTITUDE 100 Hz and the 50 Hz group kept lower
#: here: the agents ask for their own rates with SET_MESSAGE_INTERVAL, and three SITLs share two cores)
PX4_DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 5.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 25.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0, M.MAVLINK_MSG_ID_ATTITUDE: 25.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0, M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5, M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}

#: PX4 SITL instance I: its onboard link sends from UDP 14580+I to the companion at 14540+I
PX4_LOCAL_PORT = 14580
PX4_COMPANION_PORT = 14540


def base_mode(mode: Px4Mode, armed: bool) -> int:
    main = mode.value[0]
    base = BASE_AUTO if main == Px4Main.AUTO else BASE_OFFBOARD if main == Px4Main.OFFBOARD else BASE_MANUAL
    return base | (ARMED_BIT if armed else 0)


def px4_heartbeat(mav, v):
    """HEARTBEAT of a :class:`sitl.px4_vehicle.Px4Vehicle`: autopilot PX4, custom_mode main/sub."""
    status = (STATUS_FAILSAFE if v.failsafe else M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY)
    return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode(v.px4_mode, v.armed),
                                v.px4_mode.custom_mode, status)
