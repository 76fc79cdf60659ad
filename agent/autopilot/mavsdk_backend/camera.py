"""Capture reports and the capture command, through MAVSDK's camera plugin or mavlink_direct.

MAVSDK's camera plugin only talks to a separate MAVLink camera component; our
SITL's camera answers as the autopilot, which that plugin does not look at.
So capture reports are taken from both the plugin (``capture_info``) and
mavlink_direct (CAMERA_IMAGE_CAPTURED), de-duplicated, and without a camera
component MAV_CMD_IMAGE_START_CAPTURE goes to the autopilot as a raw
COMMAND_LONG. Altitudes: CAMERA_IMAGE_CAPTURED.alt is AMSL and relative_alt
above home, as MAVSDK's capture Position.
"""

from __future__ import annotations

import json
from typing import Any

from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage
from pymavlink.dialects.v20 import common as mavlink

from ..base import PhotoCaptured

CMD_IMAGE_START_CAPTURE = mavlink.MAV_CMD_IMAGE_START_CAPTURE
#: Captures remembered to drop the second report of one (plugin and mavlink_direct).
DEDUP_LEN = 64
DEGE7_PER_DEG = 1e7
MM_PER_M = 1000.0
NS_PER_US = 1000
#: CAMERA_IMAGE_CAPTURED.capture_result of a successful capture.
CAPTURE_OK = 1


def from_capture_info(ci) -> PhotoCaptured:
    """MAVSDK camera plugin's CaptureInfo as a PhotoCaptured."""
    p, q = ci.position, ci.attitude_quaternion
    return PhotoCaptured(index=ci.index, t_utc_ns=int(ci.time_utc_us) * NS_PER_US,
                         lat_deg=p.latitude_deg, lon_deg=p.longitude_deg,
                         alt_amsl_m=p.absolute_altitude_m, alt_rel_m=p.relative_altitude_m,
                         quat_wxyz=(q.w, q.x, q.y, q.z), file_url=ci.file_url, ok=bool(ci.is_success))


def from_image_captured(f: dict[str, Any]) -> PhotoCaptured:
    """CAMERA_IMAGE_CAPTURED's fields (mavlink_direct's JSON, decoded) as a PhotoCaptured."""
    url = f.get("file_url", "")
    if isinstance(url, list):  # char[] arrives as a list of codes
        url = bytes(int(c) for c in url).split(b"\x00")[0].decode("utf-8", "replace")
    return PhotoCaptured(index=int(f["image_index"]), t_utc_ns=int(f["time_utc"]) * NS_PER_US,
                         lat_deg=f["lat"] / DEGE7_PER_DEG, lon_deg=f["lon"] / DEGE7_PER_DEG,
                         alt_amsl_m=f["alt"] / MM_PER_M, alt_rel_m=f["relative_alt"] / MM_PER_M,
                         quat_wxyz=tuple(f["q"]), file_url=str(url).rstrip("\x00"),
                         ok=int(f["capture_result"]) == CAPTURE_OK)


class SeenCaptures:
    """The last DEDUP_LEN captures reported, to pass each one on once."""

    def __init__(self) -> None:
        self._seen: list[tuple[int, int]] = []

    def first_time(self, ev: PhotoCaptured) -> bool:
        key = (ev.index, ev.t_utc_ns)
        if key in self._seen:
            return False
        self._seen = (self._seen + [key])[-DEDUP_LEN:]
        return True


def start_capture_command(index: int, ours: tuple[int, int], autopilot: tuple[int, int]) -> MavlinkMessage:
    """COMMAND_LONG MAV_CMD_IMAGE_START_CAPTURE from ``ours`` to ``autopilot`` (system, component):
    param1 every camera, param2 interval 0, param3 one image, param4 our sequence number."""
    fields = {"target_system": autopilot[0], "target_component": autopilot[1],
              "command": CMD_IMAGE_START_CAPTURE, "confirmation": 0, "param1": 0, "param2": 0, "param3": 1,
              "param4": int(index), "param5": 0, "param6": 0, "param7": 0}
    return MavlinkMessage("COMMAND_LONG", ours[0], ours[1], autopilot[0], autopilot[1], json.dumps(fields))


def ack_result(ack) -> int:
    """The MAV_RESULT of mavlink_direct's COMMAND_ACK (FAILED when there is none)."""
    if ack is None or not ack.fields_json:
        return mavlink.MAV_RESULT_FAILED
    return int(json.loads(ack.fields_json).get("result", mavlink.MAV_RESULT_FAILED))
