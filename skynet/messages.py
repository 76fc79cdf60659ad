"""The messages of the SkyNet mesh (ARCHITECTURE.md, "Wire messages").

Each is a frozen dataclass on the common header of skynet.wire, which
encodes and validates them; this module declares their fields, units and
constraints, and the enums they carry.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import ClassVar

import msgpack

from skynet.wire import (MAX_ID, PHOTO_LIMIT, SCHEMA_VERSION, SMALL_LIMIT, FieldError, FormatError,  # noqa: F401
                         Message, SizeError, Vec3, WireError, fast_decode_any, field, sender_tag)


class Phase(enum.Enum):
    """Mission phases of an agent."""

    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    INITIALISE = "initialise"
    FORMATION = "formation"
    HOLD = "hold"
    LAND = "land"
    DONE = "done"
    ABORT = "abort"


class CommandAction(enum.Enum):
    """Commands an agent accepts on its cmd queryable."""

    TAKEOFF = "takeoff"
    START = "start"
    HOLD = "hold"
    RESUME = "resume"
    LAND = "land"
    ABORT = "abort"


# --------------------------------------------------------------------------- messages


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class UavState(Message):
    """Fast state of one UAV, 20-50 Hz on ``skynet/{site}/uav/{id}/state``.

    Positions in the site's local ENU frame (m) and WGS84 latitude and
    longitude (deg) with the altitude above mean sea level (``alt_amsl_m``,
    m: MAVLink's datum); velocity in ENU (m/s); attitude roll, pitch, yaw (rad, yaw
    ENU: 0 = east, counter-clockwise). ``progress_s`` is the agent's path
    progress along the formation reference (s, see agent/keeper).
    """

    KIND: ClassVar[str] = "uav_state"

    uav_id: int = field(lo=1, hi=MAX_ID)
    pos_enu_m: Vec3 = field(lo=-1e6, hi=1e6)
    lat_deg: float = field(lo=-90.0, hi=90.0)
    lon_deg: float = field(lo=-180.0, hi=180.0)
    alt_amsl_m: float = field(lo=-1000.0, hi=20000.0)
    vel_enu_mps: Vec3 = field(lo=-200.0, hi=200.0)
    att_rpy_rad: Vec3 = field(lo=-10.0, hi=10.0)
    mode: str = field(maxlen=32)
    armed: bool = field()
    battery_pct: float = field(lo=-1.0, hi=100.0)
    battery_v: float = field(lo=0.0, hi=100.0)
    progress_s: float = field(lo=-1e6, hi=1e7, default=0.0)
    mono_ns: int = field(lo=0, hi=2**63 - 1, default=0)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class UavStatus(Message):
    """Slow status of one UAV, 1-2 Hz on ``skynet/{site}/uav/{id}/status``."""

    KIND: ClassVar[str] = "uav_status"

    uav_id: int = field(lo=1, hi=MAX_ID)
    phase: Phase = field()
    formation_err_m: float = field(lo=0.0, hi=1e6)
    c_i: int = field(lo=0, hi=1)
    health: str = field(maxlen=256)
    photo_queue: int = field(lo=0, hi=2**31)
    photo_queue_bytes: int = field(lo=0, hi=2**62)
    drops: int = field(lo=0, hi=2**62)
    capture_enabled: bool = field(default=True)
    mission_id: str = field(maxlen=128, default="")
    at_slot: bool = field(default=False)
    progress_s: float = field(lo=-1e6, hi=1e7, default=0.0)
    photos_captured: int = field(lo=0, hi=2**31, default=0)
    photos_acked: int = field(lo=0, hi=2**31, default=0)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Command(Message):
    """A request on ``skynet/{site}/uav/{id}/cmd``; the reply is a CommandReply.
    ``alt_rel_m``: a takeoff's altitude above home (m; 0 = the agent's own choice)."""

    KIND: ClassVar[str] = "command"

    uav_id: int = field(lo=1, hi=MAX_ID)
    action: CommandAction = field()
    alt_rel_m: float = field(lo=0.0, hi=500.0, default=0.0)
    mission_id: str = field(maxlen=128, default="")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class CommandReply(Message):
    """The acknowledgement of a Command, sent once the autopilot accepted it
    (``accepted``) or refused it (``result`` is the MAVLink MAV_RESULT)."""

    KIND: ClassVar[str] = "command_reply"

    uav_id: int = field(lo=1, hi=MAX_ID)
    action: CommandAction = field()
    accepted: bool = field()
    result: int = field(lo=-1, hi=255)
    message: str = field(maxlen=512)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Photo(Message):
    """A geotagged photo on ``skynet/{site}/uav/{id}/photo/{seq}``.

    ``photo_id`` is unique per mission ("{mission}/{uav}/{flight}/{index}") and makes
    delivery idempotent. Camera pose: position in ENU (m) and orientation as
    a quaternion (x, y, z, w) rotating camera-frame vectors (x right, y down,
    z forward along the optical axis) into ENU. Intrinsics fx, fy, cx, cy in
    pixels for a width x height image. The capture position is WGS84
    latitude and longitude (deg) with the altitude above mean sea level
    (``alt_amsl_m``, m).
    """

    KIND: ClassVar[str] = "photo"
    LIMIT: ClassVar[int] = PHOTO_LIMIT

    uav_id: int = field(lo=1, hi=MAX_ID)
    photo_seq: int = field(lo=0, hi=2**31)
    photo_id: str = field(maxlen=256)
    mission_id: str = field(maxlen=128)
    capture_t_ns: int = field(lo=0, hi=2**63 - 1)
    lat_deg: float = field(lo=-90.0, hi=90.0)
    lon_deg: float = field(lo=-180.0, hi=180.0)
    alt_amsl_m: float = field(lo=-1000.0, hi=20000.0)
    pos_enu_m: Vec3 = field(lo=-1e6, hi=1e6)
    att_rpy_rad: Vec3 = field(lo=-10.0, hi=10.0)
    cam_pos_enu_m: Vec3 = field(lo=-1e6, hi=1e6)
    cam_quat_xyzw: tuple[float, float, float, float] = field(lo=-1.0, hi=1.0)
    intrinsics: tuple[float, float, float, float] = field(lo=0.0, hi=1e6)
    width: int = field(lo=1, hi=20000)
    height: int = field(lo=1, hi=20000)
    jpeg: bytes = field(maxlen=32 * 1024 * 1024)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class PhotoAck(Message):
    """The RCU's reply to a Photo query: sent only after the photo is stored
    durably. ``duplicate`` is true when it was already in the store."""

    KIND: ClassVar[str] = "photo_ack"

    photo_id: str = field(maxlen=256)
    stored: bool = field()
    duplicate: bool = field(default=False)
    sha256: str = field(maxlen=64, default="")
    message: str = field(maxlen=512, default="")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Defect:
    """One defect found in a photo: pixel box (x0, y0, x1, y1), its
    geolocation in ENU (m) and size (m), a detector score in [0, 1]."""

    kind: str = field(maxlen=32)
    bbox_px: tuple[float, float, float, float] = field(lo=-1e5, hi=1e5)
    pos_enu_m: Vec3 = field(lo=-1e6, hi=1e6)
    size_m: float = field(lo=0.0, hi=1e4)
    score: float = field(lo=0.0, hi=1.0)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Detection(Message):
    """Defects found in one photo, on ``skynet/{site}/rcu/detection/{id}/{seq}``."""

    KIND: ClassVar[str] = "detection"

    photo_id: str = field(maxlen=256)
    uav_id: int = field(lo=1, hi=MAX_ID)
    photo_seq: int = field(lo=0, hi=2**31)
    defects: tuple[Defect, ...] = field(maxlen=1024)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class LinkProbe(Message):
    """A latency probe on ``skynet/{site}/link/probe/{origin}/{target}``.

    The origin sends it with ``t_send_ns``; the target echoes it back with
    ``echo`` set (and ``t_echo_ns``). Delay = RTT/2 on the origin's clock."""

    KIND: ClassVar[str] = "link_probe"

    probe_id: int = field(lo=0, hi=2**63 - 1)
    origin: str = field(maxlen=64)
    target: str = field(maxlen=64)
    t_send_ns: int = field(lo=0, hi=2**63 - 1)
    echo: bool = field(default=False)
    t_echo_ns: int = field(lo=0, hi=2**63 - 1, default=0)
    pad: bytes = field(maxlen=8192, default=b"")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class LinkReport(Message):
    """Link statistics on ``skynet/{site}/link/report/{a}/{b}``: delay (RTT/2)
    mean, jitter (standard deviation of the delay), loss (%), over ``n`` probes."""

    KIND: ClassVar[str] = "link_report"

    a: str = field(maxlen=64)
    b: str = field(maxlen=64)
    n: int = field(lo=0, hi=2**31)
    delay_ms: float = field(lo=0.0, hi=1e6)
    jitter_ms: float = field(lo=0.0, hi=1e6)
    loss_pct: float = field(lo=0.0, hi=100.0)


#: Every message type by kind, for generic decoding and tests.
MESSAGE_TYPES: dict[str, type[Message]] = {
    c.KIND: c for c in (UavState, UavStatus, Command, CommandReply, Photo, PhotoAck,
                        Detection, LinkProbe, LinkReport)
}


def decode_any(data: bytes | bytearray | memoryview) -> Message:
    """Decode a message of any kind (by its ``k`` field)."""
    msg = fast_decode_any(data, MESSAGE_TYPES)
    if msg is not None:
        return msg
    if len(data) > PHOTO_LIMIT:
        raise SizeError("payload", f"{len(data)} bytes exceeds {PHOTO_LIMIT}")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True,
                              max_bin_len=PHOTO_LIMIT, max_array_len=65536, max_map_len=4096)
    except Exception as exc:
        raise FormatError("payload", f"not a msgpack message ({type(exc).__name__})") from None
    if not isinstance(obj, dict):
        raise FormatError("payload", "payload is not a map")
    cls = MESSAGE_TYPES.get(obj.get("k"))  # type: ignore[arg-type]
    if cls is None:
        raise FormatError("k", f"unknown message kind {obj.get('k')!r}")
    if len(data) > cls.LIMIT:
        raise SizeError(cls.KIND, f"payload of {len(data)} bytes exceeds {cls.LIMIT}")
    return cls.from_dict(obj)
