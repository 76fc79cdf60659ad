"""Where a companion camera was and where it looked: the pose of a frame from the agent's own telemetry.

Pure math (numpy), no I/O. Inputs are the autopilot's last state (WGS84 fix with the altitude AMSL,
velocity NED m/s, attitude as MAVLink ATTITUDE gives it: roll, pitch, yaw of the FRD body in NED, yaw =
compass heading) and the camera's :class:`Mount`. Outputs are in the site's ENU frame (m) with the
camera frame of skynet.pinhole: x right, y down, z forward along the optical axis.

Two mounts:

* stabilised (a gimbal, the Solo's and the SITL camera's): roll and pitch of the vehicle are taken out,
  the optical axis points at the vehicle's heading plus ``yaw_rad``, tilted by ``pitch_rad`` above the
  horizon; image rows stay horizontal (:func:`skynet.pinhole.camera_rotation_enu`).
* hard-mounted (a board camera fixed to the frame): the same axis in the body frame, then the vehicle's
  full attitude applied.

The camera sits ``offset_m`` (forward, left, up) from the vehicle's centre in its yaw frame, as the SITL
camera's ``mount_offset_m``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from skynet import frames
from skynet.pinhole import camera_rotation_enu

#: NED <-> ENU (its own inverse)
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: A state older than this is not extrapolated further (s): beyond it the velocity says little of where
#: the vehicle is, and the telemetry is stale anyway (the agent's telemetry arrives at >= 10 Hz)
MAX_EXTRAPOLATION_S = 0.5
NS_PER_S = 1e9


@dataclasses.dataclass(frozen=True, slots=True)
class Mount:
    """How the camera is carried. ``pitch_rad``: the optical axis above the horizon (gimbal) or above the
    body's forward axis (hard mount), negative down; ``yaw_rad``: right of the vehicle's heading
    (clockwise seen from above); ``offset_m``: (forward, left, up) from the vehicle's centre, m, in its
    yaw frame; ``stabilised``: a gimbal takes out roll and pitch."""

    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    offset_m: tuple[float, float, float] = (0.05, 0.0, -0.1)
    stabilised: bool = True


@dataclasses.dataclass(frozen=True, slots=True)
class CameraPose:
    """A frame's pose: the vehicle (``pos_enu_m`` site ENU m, its WGS84 fix with ``alt_amsl_m``,
    ``att_rpy_rad`` as the autopilot reported it) and the camera (``cam_pos_enu_m``, ``rot_cam_to_enu``
    (3, 3) taking camera-frame vectors into ENU)."""

    pos_enu_m: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    att_rpy_rad: tuple[float, float, float]
    cam_pos_enu_m: tuple[float, float, float]
    rot_cam_to_enu: np.ndarray


def body_to_ned(att_rpy_rad: Sequence[float]) -> np.ndarray:
    """FRD body -> NED rotation (3, 3) of ZYX Euler angles (roll, pitch, yaw = heading), rad."""
    r, p, y = (float(a) for a in att_rpy_rad)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]])


def cam_to_body(pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Camera -> FRD body rotation (3, 3) of a camera whose optical axis is ``yaw_rad`` right of the nose
    and ``pitch_rad`` above it; its image rows parallel to the body's right-forward plane."""
    cp, sp, cy, sy = math.cos(pitch_rad), math.sin(pitch_rad), math.cos(yaw_rad), math.sin(yaw_rad)
    fwd = np.array([cp * cy, cp * sy, -sp])
    right = np.array([-sy, cy, 0.0])
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd], axis=1)


def camera_rotation(att_rpy_rad: Sequence[float], mount: Mount, pitch_rad: float | None = None) -> np.ndarray:
    """Camera -> ENU rotation (3, 3) for a vehicle at ``att_rpy_rad`` (roll, pitch, heading; rad) with
    ``mount``; ``pitch_rad`` replaces the mount's pitch (a gimbal pointed per photo)."""
    pitch = mount.pitch_rad if pitch_rad is None else float(pitch_rad)
    if mount.stabilised:
        yaw_enu = float(frames.heading_to_yaw_enu(float(att_rpy_rad[2]) + mount.yaw_rad))
        return camera_rotation_enu(yaw_enu, pitch)
    return NED_TO_ENU @ body_to_ned(att_rpy_rad) @ cam_to_body(pitch, mount.yaw_rad)


def mount_position(pos_enu_m: Sequence[float], heading_rad: float, offset_m: Sequence[float]) -> np.ndarray:
    """The camera's position (3,) site ENU m: ``offset_m`` (forward, left, up) from the vehicle at
    ``pos_enu_m`` heading ``heading_rad`` (compass)."""
    yaw_enu = float(frames.heading_to_yaw_enu(heading_rad))
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    f, left, u = (float(v) for v in offset_m)
    return np.asarray(pos_enu_m, float) + np.array([c * f - s * left, s * f + c * left, u])


def extrapolate(pos_enu_m: Sequence[float], vel_ned_mps: Sequence[float], dt_s: float) -> np.ndarray:
    """Where the vehicle at ``pos_enu_m`` flying ``vel_ned_mps`` is ``dt_s`` later (clamped to
    [0, MAX_EXTRAPOLATION_S]): the shutter fires between two telemetry samples."""
    dt = min(max(float(dt_s), 0.0), MAX_EXTRAPOLATION_S)
    return np.asarray(pos_enu_m, float) + dt * (NED_TO_ENU @ np.asarray(vel_ned_mps, float))


def geotag(lat_deg: float, lon_deg: float, alt_amsl_m: float, vel_ned_mps: Sequence[float],
           att_rpy_rad: Sequence[float], origin: frames.Origin, mount: Mount, *, age_s: float = 0.0,
           pitch_rad: float | None = None) -> CameraPose:
    """The pose of a frame taken ``age_s`` after a telemetry state (fix, velocity, attitude), about the
    site ``origin``: the vehicle moved on by its velocity, the camera placed and turned by ``mount``."""
    here = frames.geodetic_to_enu(lat_deg, lon_deg, alt_amsl_m, origin).reshape(3)
    pos = extrapolate(here, vel_ned_mps, age_s)
    lat, lon, alt = (float(v) for v in frames.enu_to_geodetic(pos, origin).reshape(3))
    att = tuple(float(a) for a in att_rpy_rad)
    cam = mount_position(pos, att[2], mount.offset_m)
    return CameraPose(tuple(float(v) for v in pos), lat, lon, alt, att,
                      tuple(float(v) for v in cam), camera_rotation(att, mount, pitch_rad))
