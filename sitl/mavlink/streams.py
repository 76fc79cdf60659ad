"""Telemetry streams: REQUEST_DATA_STREAM groups, MAV_CMD_SET_MESSAGE_INTERVAL, and sending what is due.

Rates are per link (:class:`sitl.mavlink.link.Link`) and reset on reconnect; all times are simulated
seconds, so a speedup changes nothing but the wall clock. A stream starts at once and then is due at
the multiples of its interval in simulated time since boot: streams of different rates fall due
together (25 Hz and 20 Hz share every 200 ms, 2 Hz lands on both), and the pacer wakes once for them.
"""

from __future__ import annotations

from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import MavResult
from sitl.mavlink.gcs_telemetry import GCS_MESSAGES
from sitl.mavlink.link import DEFAULT_RATES_HZ, Link
from sitl.mavlink.telemetry import Telemetry
from sitl.mavlink.wire import US_PER_S
from sitl.pacer import next_on_grid
from sitl.vehicle_config import Dialect

#: REQUEST_DATA_STREAM groups (ArduCopter's GCS_Mavlink.cpp stream membership, reduced to what we send)
STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_RC_CHANNELS),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_AHRS2),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_AHRS, M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_BATTERY_STATUS,
                               M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, M.MAVLINK_MSG_ID_VIBRATION),
}

#: What MAV_CMD_SET_MESSAGE_INTERVAL may stream on either dialect, and on ArduPilot's only
STREAMABLE = {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
              M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_GPS_RAW_INT,
              M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
              M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN}
ARDUPILOT_STREAMABLE = STREAMABLE | GCS_MESSAGES

#: Slack on "is this message due", s of simulated time
DUE_EPSILON_S = 1e-9


def request_data_stream(link: Link, msg, now_s: float) -> None:
    """REQUEST_DATA_STREAM: start (at req_message_rate Hz) or stop a group, or all of them."""
    if msg.req_stream_id == M.MAV_DATA_STREAM_ALL:
        ids = [i for group in STREAMS.values() for i in group]
    else:
        ids = STREAMS.get(msg.req_stream_id, ())
    hz = float(msg.req_message_rate) if msg.start_stop else 0.0
    for mid in ids:
        link.set_rate(mid, hz, now_s)


def streamable(msgid: int, dialect: Dialect) -> bool:
    """Whether MAV_CMD_SET_MESSAGE_INTERVAL can stream ``msgid`` on ``dialect``."""
    return msgid in (ARDUPILOT_STREAMABLE if dialect is Dialect.ARDUPILOT else STREAMABLE)


def set_message_interval(link: Link, msgid: int, interval_us: float, now_s: float,
                         dialect: Dialect = Dialect.ARDUPILOT) -> MavResult:
    """MAV_CMD_SET_MESSAGE_INTERVAL: interval in us; 0 restores the default rate, < 0 stops it."""
    if not streamable(msgid, dialect):
        return MavResult.FAILED
    if interval_us == 0:
        link.set_rate(msgid, DEFAULT_RATES_HZ.get(msgid, 0.0), now_s)
    else:
        link.set_rate(msgid, 0.0 if interval_us < 0 else US_PER_S / interval_us, now_s)
    return MavResult.ACCEPTED


def send_due(links: Iterable[Link], tel: Telemetry, now_s: float) -> None:
    """Send every link what :meth:`Telemetry.poll` has now and the streamed messages due at ``now_s``
    (each message built once for all links, and each link's written at once)."""
    cache: dict = {}
    links = list(links)
    events = tel.poll()
    for link in links:
        out = list(events)
        due_s = link.due_s
        for mid, interval in link.interval_s.items():
            due = due_s.get(mid, now_s)
            if now_s + DUE_EPSILON_S >= due:
                if mid not in cache:
                    cache[mid] = tel.build(mid)
                out.append(cache[mid])
                due_s[mid] = next_on_grid(interval, now_s)
        if out:
            link.send_all(out)
