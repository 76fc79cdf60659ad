"""Where a photo was taken from: the camera pose and intrinsics a Photo carries."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from skynet.pinhole import quat_xyzw_to_matrix


@dataclasses.dataclass(frozen=True, slots=True)
class CameraPose:
    """Camera position in site ENU (m), the camera -> ENU rotation as a
    quaternion (x, y, z, w; camera x right, y down, z forward), intrinsics
    (fx, fy, cx, cy) px for width x height px."""

    cam_pos_enu_m: tuple[float, float, float]
    cam_quat_xyzw: tuple[float, float, float, float]
    intrinsics: tuple[float, float, float, float]
    width: int
    height: int

    @classmethod
    def of(cls, photo: Any) -> "CameraPose":
        """From a skynet.messages.Photo (or anything with the same fields, or a dict)."""
        g = (lambda k: photo[k]) if isinstance(photo, dict) else (lambda k: getattr(photo, k))
        return cls(tuple(map(float, g("cam_pos_enu_m"))), tuple(map(float, g("cam_quat_xyzw"))),
                   tuple(map(float, g("intrinsics"))), int(g("width")), int(g("height")))

    @property
    def rotation(self) -> np.ndarray:
        """The camera -> ENU rotation matrix (3, 3)."""
        return quat_xyzw_to_matrix(self.cam_quat_xyzw)
