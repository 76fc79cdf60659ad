"""ArduCopter's MAVLink vocabulary, shared by the agent and our SITL.

One copy of what both ends of the autopilot link must agree on: the copter's
custom flight modes (ArduCopter/mode.h), MAV_RESULT codes and their names,
STATUSTEXT severities, and MAVLink 2 message signing (the check of the C
library's ``mavlink_signature_check`` in mavlink_helpers.h, which ArduPilot
runs on every incoming packet).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class CopterMode(enum.IntEnum):
    """ArduCopter ``custom_mode`` numbers (ArduCopter/mode.h)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    POSHOLD = 16
    BRAKE = 17
    SMART_RTL = 21


def mode_name(custom_mode: int) -> str:
    """The ArduCopter mode name of ``custom_mode``, or ``MODE<n>`` for one we do not know."""
    try:
        return CopterMode(custom_mode).name
    except ValueError:
        return f"MODE{custom_mode}"


class MavResult(enum.IntEnum):
    """MAV_RESULT: the outcome of a COMMAND_LONG / COMMAND_INT in its COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


def result_name(result: int) -> str:
    """The MAV_RESULT name of ``result``, or ``result <n>`` for an unknown code."""
    try:
        return MavResult(result).name
    except ValueError:
        return f"result {result}"


class Severity(enum.IntEnum):
    """MAV_SEVERITY of a STATUSTEXT."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


# ---------------------------------------------------------------- position targets

#: SET_POSITION_TARGET_* type_mask groups (POSITION_TARGET_TYPEMASK; a set bit means "ignore").
TYPEMASK_POSITION_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                            | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
TYPEMASK_VELOCITY_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                            | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
TYPEMASK_ACCEL_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
TYPEMASK_YAW_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
TYPEMASK_YAW_RATE_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


# ---------------------------------------------------------------- MAVLink 2 signing

#: Signing timestamps count 10 us units since 2015-01-01 00:00 UTC (this Unix time).
SIGNING_EPOCH_UNIX_S = 1_420_070_400
SIGNING_TICKS_PER_S = 100_000
#: A stream not seen before may be at most 60 s behind our timestamp (in 10 us ticks).
NEW_STREAM_WINDOW_TICKS = 60 * SIGNING_TICKS_PER_S
#: MAVLINK_MAX_SIGNING_STREAMS of the C library.
MAX_SIGNING_STREAMS = 16
#: Signed packets end with link id (1 byte), timestamp (6 bytes) and signature (6 bytes).
SIGNATURE_LEN = 6
SIGNATURE_BLOCK_LEN = 13
MIN_SIGNED_PACKET_LEN = 12 + SIGNATURE_BLOCK_LEN   # a v2 header with its CRC, and the block


def signing_timestamp_now(unix_s: float | None = None) -> int:
    """``unix_s`` (default: now) as a signing timestamp. A board clock before
    2015 (no RTC, no GPS yet) gives 0, never a negative number."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - SIGNING_EPOCH_UNIX_S) * SIGNING_TICKS_PER_S))


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 48-bit signature: the first 6 bytes of SHA-256(key + header + payload + CRC + link id + timestamp)."""
    return hashlib.sha256(key + signed_part).digest()[:SIGNATURE_LEN]


StreamId = tuple[int, int, int]   # (link id, sysid, compid)


def check_signed(key: bytes, buf: bytes, sysid: int, compid: int, streams: dict[StreamId, int],
                 now_ticks: int, max_streams: int | None = MAX_SIGNING_STREAMS) -> str | None:
    """Check one signed MAVLink 2 packet as mavlink_signature_check does: the
    signature first (compared in constant time), then its stream's timestamp,
    which must be newer than the last accepted one of that (link id, sysid,
    compid) stream or, for a new stream, no more than 60 s behind
    ``now_ticks``. Returns None when accepted (and records the stream's
    timestamp in ``streams``), else why not: "bad_signature", "replay" or
    "no_streams". Only an authentic packet updates ``streams``, so a forged
    one cannot lock out the genuine sender."""
    if len(buf) < MIN_SIGNED_PACKET_LEN:
        return "bad_signature"
    if not hmac.compare_digest(signature(key, buf[:-SIGNATURE_LEN]), buf[-SIGNATURE_LEN:]):
        return "bad_signature"
    link_id = buf[-SIGNATURE_BLOCK_LEN]
    tstamp = int.from_bytes(buf[-SIGNATURE_BLOCK_LEN + 1:-SIGNATURE_LEN], "little")
    stream = (link_id, sysid, compid)
    last = streams.get(stream)
    if last is None:
        if max_streams is not None and len(streams) >= max_streams:
            return "no_streams"
        if tstamp + NEW_STREAM_WINDOW_TICKS < now_ticks:
            return "replay"
    elif tstamp <= last:
        return "replay"
    streams[stream] = tstamp
    return None


def packet_timestamp(buf: bytes) -> int:
    """The signing timestamp of a signed packet."""
    return int.from_bytes(buf[-SIGNATURE_BLOCK_LEN + 1:-SIGNATURE_LEN], "little")
