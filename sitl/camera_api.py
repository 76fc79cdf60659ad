"""What the SITL needs of a camera: :class:`TriggeredCamera`, and the :class:`CaptureResult` it returns.

The MAVLink edge (:mod:`sitl.mavlink.camera_trigger`) calls it; :class:`sitl.camera.SiteCamera`
implements it by rendering the mission's synthetic site.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np


@dataclasses.dataclass(frozen=True, slots=True)
class CaptureResult:
    """What a camera returns for one image.

    ``file_path``: where the image was written (sent as CAMERA_IMAGE_CAPTURED.file_url).
    ``quat_xyzw``: the camera's orientation, the rotation from the camera frame (x right, y down, z along
    the optical axis) to local NED, as (x, y, z, w); sent in CAMERA_IMAGE_CAPTURED.q as (w, x, y, z)."""

    file_path: str
    quat_xyzw: tuple


@runtime_checkable
class TriggeredCamera(Protocol):
    """A camera the SITL can trigger.

    ``capture`` is called in a worker thread, once per image, with:
      index        image_index, 0, 1, 2 ... per vehicle
      t_ns         capture time, UTC nanoseconds (boot wall time + simulated time since boot)
      pos_enu_m    vehicle position (3,), m, in its home-relative ENU frame (z up = height above home)
      att_rpy_rad  vehicle attitude (3,), rad: roll, pitch, yaw, ZYX Euler angles of the FLU body in ENU
                   (yaw from east, counter-clockwise; heading = pi/2 - yaw; NED pitch = -pitch)
      lat_deg, lon_deg  the same position in WGS84, deg
      alt_amsl_m   its altitude above mean sea level (home AMSL + height), m
    It returns a :class:`CaptureResult` or raises (the capture is then reported with capture_result 0)."""

    def capture(self, index: int, t_ns: int, pos_enu_m: np.ndarray, att_rpy_rad: np.ndarray,
                lat_deg: float, lon_deg: float, alt_amsl_m: float) -> CaptureResult: ...
