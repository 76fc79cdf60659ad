"""Pinhole camera geometry, shared by the SITL camera and the RCU's detector.

Camera frame: x right, y down, z forward along the optical axis (the Photo
message's convention). Pixel (col, row) index i covers [i, i+1), so its
centre is at i + 0.5; the principal point (cx, cy) is in the same units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def camera_rotation_enu(yaw_enu_rad: float, pitch_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """Camera -> ENU rotation (3, 3) for an optical axis pointing at ENU yaw
    (0 = east, counter-clockwise) and pitch (positive up, e.g. a gimbal at
    -pi/2 looks straight down), optionally rolled by ``roll_rad`` about the
    optical axis (0 for a stabilised gimbal: image rows stay horizontal)."""
    cy, sy = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    fwd = np.array([cp * cy, cp * sy, sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(fwd, right)
    if roll_rad:
        cr, sr = math.cos(roll_rad), math.sin(roll_rad)
        right, down = cr * right - sr * down, sr * right + cr * down
    return np.stack([right, down, fwd], axis=1)


def quat_xyzw_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> rotation matrix (3, 3)."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0:
        raise ValueError("zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat_xyzw(r: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix (3, 3) -> unit quaternion (x, y, z, w), w >= 0."""
    m = np.asarray(r, float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    qa = np.asarray(q)
    qa = qa / np.linalg.norm(qa)
    if qa[3] < 0:
        qa = -qa
    return tuple(float(v) for v in qa)  # type: ignore[return-value]


def pixel_rays(rot_cam_to_enu: np.ndarray, intrinsics: Sequence[float],
               cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """ENU directions (N, 3) through pixel positions (cols, rows in pixels,
    centre of pixel i at i + 0.5) for intrinsics (fx, fy, cx, cy). The
    directions have unit z in the camera frame, so a hit's ``t`` is its depth."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    x = (np.asarray(cols, float) - cx) / fx
    y = (np.asarray(rows, float) - cy) / fy
    r = np.asarray(rot_cam_to_enu, float)
    return x[..., None] * r[:, 0] + y[..., None] * r[:, 1] + r[:, 2]


def project(points_enu_m: np.ndarray, cam_pos_enu_m: Sequence[float], rot_cam_to_enu: np.ndarray,
            intrinsics: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """ENU points (N, 3) -> pixel positions (N, 2) and depth (N,) m (<= 0: behind)."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    pc = (np.asarray(points_enu_m, float).reshape(-1, 3) - np.asarray(cam_pos_enu_m, float)) @ np.asarray(rot_cam_to_enu)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        px = np.stack([fx * pc[:, 0] / z + cx, fy * pc[:, 1] / z + cy], axis=-1)
    return px, z
