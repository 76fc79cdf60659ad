"""From a camera's capture report to a geotagged Photo message.

A MAVLink camera reports each capture with CAMERA_IMAGE_CAPTURED (position,
attitude quaternion, image index and a ``file_url``). The image is read
from that file; its camera pose and intrinsics come from the capture's
metadata: the sidecar ``IMG_nnnn.json`` next to the JPEG, or the same JSON
in the JPEG's EXIF ImageDescription (what our SITL camera writes; see
sitl/camera.py). Positions are in the site's local ENU frame (m); the
quaternion (x, y, z, w) rotates camera-frame vectors (x right, y down,
z forward) into ENU.

A photo's ``photo_id`` is "{mission}/{uav}/{flight}/{index}": ``index`` is
the camera's image index (also ``photo_seq``), which starts again when the
camera or the autopilot reboots, and ``flight`` (:func:`flight_nonce`) is
fixed per agent process start, so that a second flight of the same mission
never reuses the ids of the first at the RCU.
"""

from __future__ import annotations

import io
import json
import pathlib
import secrets
import time
import urllib.parse

from skynet import frames, messages

from .autopilot.base import PhotoCaptured

EXIF_IMAGE_DESCRIPTION = 0x010E  # the EXIF (TIFF) ImageDescription tag
#: random bytes in a flight nonce: two agents started in the same second still differ (1 in 65536)
FLIGHT_NONCE_BYTES = 2


def flight_nonce(unix_s: float | None = None) -> str:
    """The flight part of photo ids: the agent's start as UTC "YYYYmmddTHHMMSSZ",
    a dash and 4 random hex digits, e.g. "20250612T081502Z-3fa9"."""
    t = time.time() if unix_s is None else unix_s
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(t)) + "-" + secrets.token_hex(FLIGHT_NONCE_BYTES)


def photo_id(mission_id: str, uav_id: int, flight: str, index: int) -> str:
    """ "{mission}/{uav}/{flight}/{index}" (see the module docstring)."""
    return f"{mission_id}/{uav_id}/{flight}/{index}"


def capture_path(file_url: str) -> pathlib.Path:
    """``file:///a/b.jpg`` or ``/a/b.jpg`` -> a local path."""
    if file_url.startswith("file:"):
        return pathlib.Path(urllib.parse.unquote(urllib.parse.urlparse(file_url).path))
    return pathlib.Path(file_url)


def read_meta(path: pathlib.Path, jpeg: bytes) -> dict:
    side = path.with_suffix(".json")
    if side.exists():
        return json.loads(side.read_text())
    try:  # imported here: only a camera that writes no sidecar needs it (2 MB of the board's memory)
        from PIL import Image
    except ImportError:
        raise ValueError(f"{path}: no sidecar {side.name}, and reading the camera pose from the EXIF "
                         "needs Pillow: pip install pillow") from None
    with Image.open(io.BytesIO(jpeg)) as im:
        desc = im.getexif().get(EXIF_IMAGE_DESCRIPTION)
    if not desc:
        raise ValueError(f"{path}: no sidecar {side.name} and no camera pose in the EXIF")
    return json.loads(desc)


def photo_from_capture(cap: PhotoCaptured, *, uav_id: int, mission_id: str, flight: str, origin: frames.Origin,
                       header: dict, att_rpy_rad) -> messages.Photo:
    """Build the Photo for one capture (blocking file I/O: run it in a thread)."""
    path = capture_path(cap.file_url)
    jpeg = path.read_bytes()
    meta = read_meta(path, jpeg)
    pos = frames.geodetic_to_enu(cap.lat_deg, cap.lon_deg, cap.alt_amsl_m, origin)
    return messages.Photo(
        **header, uav_id=uav_id, photo_seq=cap.index, photo_id=photo_id(mission_id, uav_id, flight, cap.index),
        mission_id=mission_id, capture_t_ns=int(meta.get("t_ns", cap.t_utc_ns)),
        lat_deg=cap.lat_deg, lon_deg=cap.lon_deg, alt_amsl_m=cap.alt_amsl_m,
        pos_enu_m=tuple(float(x) for x in pos), att_rpy_rad=tuple(float(x) for x in att_rpy_rad),
        cam_pos_enu_m=tuple(float(x) for x in meta["cam_pos_enu_m"]),
        cam_quat_xyzw=tuple(float(x) for x in meta["cam_quat_xyzw"]),
        intrinsics=tuple(float(x) for x in meta["intrinsics"]),
        width=int(meta["width"]), height=int(meta["height"]), jpeg=jpeg)
