"""One capture of the SITL camera: its record, the sidecar JSON and the geotagged JPEG (EXIF GPS tags,
make/model, focal length, and the sidecar JSON again in ImageDescription, so the bytes alone carry their
pose).

Altitudes are AMSL: the EXIF GPSAltitude's reference is sea level, and the sidecar's ``alt_m`` is what
CAMERA_IMAGE_CAPTURED.alt reports.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import pathlib
from datetime import datetime, timezone
from typing import Any

import numpy as np
from PIL import Image

from skynet.fsio import atomic_write
from sitl.camera.model import CameraError, CameraModel

META_VERSION = 1
#: EXIF tags (TIFF/EXIF 2.3) and IFDs
TAG_IMAGE_DESCRIPTION, TAG_MAKE, TAG_MODEL, TAG_SOFTWARE = 0x010E, 0x010F, 0x0110, 0x0131
IFD_EXIF, IFD_GPS = 0x8769, 0x8825
TAG_FOCAL_LENGTH, TAG_DATETIME_ORIGINAL = 0x920A, 0x9003
GPS_VERSION_ID, GPS_LAT_REF, GPS_LAT, GPS_LON_REF, GPS_LON = 0x0000, 0x0001, 0x0002, 0x0003, 0x0004
GPS_ALT_REF, GPS_ALT, GPS_MAP_DATUM = 0x0005, 0x0006, 0x0012
GPS_VERSION_2_3 = b"\x02\x03\x00\x00"
GPS_ALT_ABOVE_SEA_LEVEL, GPS_ALT_BELOW_SEA_LEVEL = b"\x00", b"\x01"
NS_PER_S = 1e9


@dataclasses.dataclass(frozen=True, slots=True)
class Capture:
    """One photo: the file, when and where it was taken, and the camera pose.

    ``cam_quat_xyzw`` rotates camera-frame vectors (x right, y down, z
    forward) into site ENU, as skynet.messages.Photo wants; ``quat_xyzw``
    rotates the same camera frame into local NED (sent in
    CAMERA_IMAGE_CAPTURED.q). ``file_path`` and ``quat_xyzw`` make this a
    :class:`sitl.camera_api.CaptureResult` by duck typing. ``alt_amsl_m``:
    the fix's altitude above mean sea level (m)."""

    index: int
    t_ns: int
    path: pathlib.Path
    file_url: str
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    cam_pos_enu_m: tuple[float, float, float]
    cam_quat_xyzw: tuple[float, float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    intrinsics: tuple[float, float, float, float]
    width: int
    height: int

    @property
    def file_path(self) -> str:
        return str(self.path)

    def photo_fields(self) -> dict[str, Any]:
        """The camera fields of skynet.messages.Photo for this capture."""
        return {"cam_pos_enu_m": self.cam_pos_enu_m, "cam_quat_xyzw": self.cam_quat_xyzw,
                "intrinsics": self.intrinsics, "width": self.width, "height": self.height}

    def meta(self) -> dict[str, Any]:
        return {"version": META_VERSION, "index": self.index, "t_ns": self.t_ns,
                "lat_deg": self.lat_deg, "lon_deg": self.lon_deg, "alt_m": self.alt_amsl_m,
                "frame": "site ENU m; camera x right, y down, z forward",
                "cam_pos_enu_m": list(self.cam_pos_enu_m), "cam_quat_xyzw": list(self.cam_quat_xyzw),
                "quat_xyzw_ned": list(self.quat_xyzw), "intrinsics": list(self.intrinsics),
                "width": self.width, "height": self.height}


def read_capture_meta(jpeg_path: str | pathlib.Path) -> dict[str, Any]:
    """The sidecar metadata of a capture (``IMG_0001.jpg`` -> ``IMG_0001.json``):
    cam_pos_enu_m, cam_quat_xyzw, intrinsics, width, height, lat/lon/alt (AMSL), t_ns.
    Falls back to the JSON in the JPEG's EXIF ImageDescription."""
    p = pathlib.Path(jpeg_path)
    side = p.with_suffix(".json")
    try:
        return json.loads(side.read_text())
    except FileNotFoundError:
        pass
    with Image.open(p) as im:
        desc = im.getexif().get(TAG_IMAGE_DESCRIPTION)
    if not desc:
        raise CameraError(f"{p}: no sidecar {side.name} and no pose in EXIF")
    return json.loads(desc)


def _dms(value: float) -> tuple[float, float, float]:
    """Degrees, minutes, seconds of |value| (deg)."""
    v = abs(value)
    d = math.floor(v)
    m = math.floor((v - d) * 60)
    return float(d), float(m), round((v - d - m / 60) * 3600, 4)


def _exif(cap: Capture, model: CameraModel, description: str) -> Image.Exif:
    exif = Image.Exif()
    exif[TAG_MAKE] = "GoPro"
    exif[TAG_MODEL] = "HERO4 Black (SkyNet SITL)"
    exif[TAG_IMAGE_DESCRIPTION] = description
    exif[TAG_SOFTWARE] = "skynet sitl"
    ex = exif.get_ifd(IFD_EXIF)
    ex[TAG_FOCAL_LENGTH] = float(model.focal_length_mm)
    ex[TAG_DATETIME_ORIGINAL] = datetime.fromtimestamp(cap.t_ns / NS_PER_S, tz=timezone.utc).strftime(
        "%Y:%m:%d %H:%M:%S")
    gps = exif.get_ifd(IFD_GPS)
    gps[GPS_VERSION_ID] = GPS_VERSION_2_3
    gps[GPS_LAT_REF] = "N" if cap.lat_deg >= 0 else "S"
    gps[GPS_LAT] = _dms(cap.lat_deg)
    gps[GPS_LON_REF] = "E" if cap.lon_deg >= 0 else "W"
    gps[GPS_LON] = _dms(cap.lon_deg)
    gps[GPS_ALT_REF] = GPS_ALT_ABOVE_SEA_LEVEL if cap.alt_amsl_m >= 0 else GPS_ALT_BELOW_SEA_LEVEL
    gps[GPS_ALT] = abs(float(cap.alt_amsl_m))
    gps[GPS_MAP_DATUM] = "WGS-84"
    return exif


def write_capture(cap: Capture, img: np.ndarray, model: CameraModel, jpeg_quality: int) -> None:
    """Write the sidecar JSON, then the JPEG of ``img`` (H, W, 3) uint8, both atomically."""
    meta = json.dumps(cap.meta())
    buf = io.BytesIO()
    try:
        Image.fromarray(img, "RGB").save(buf, "JPEG", quality=jpeg_quality, exif=_exif(cap, model, meta))
        atomic_write(cap.path.with_suffix(".json"), meta.encode())
        atomic_write(cap.path, buf.getvalue())
    except OSError as exc:
        raise CameraError(f"cannot write {cap.path}: {exc}") from exc
