"""The SITL camera: a GoPro Hero 4 on a 1-axis (pitch) gimbal that renders
the synthetic site (skynet/world/) by ray casting (skynet/render.py).

The gimbal stabilises roll and pitch and follows the vehicle's yaw, like the
Solo gimbal (thesis 4.4.6): the optical axis points at the vehicle's heading,
tilted by the gimbal pitch (0 = horizontal, -pi/2 = straight down).

Frames. The vehicle pose given to :meth:`SiteCamera.capture` is in the
vehicle's home-relative ENU frame; the world is in the site ENU frame. The
camera is placed explicitly: ``home_enu_m`` is the vehicle's home in site
ENU (the SITL knows it: it spawns the vehicle there), or, with
``site_origin`` given, the WGS84 fix (lat, lon, alt AMSL, the datum of the
mission's origin) is converted by skynet.frames instead. Attitude:
``att_rpy_rad`` is roll, pitch, yaw with yaw in ``attitude_frame`` "enu"
(0 = east, counter-clockwise: what sitl.mavlink passes, and
skynet.messages.UavState) or "ned" (compass heading).

Each capture writes ``IMG_{index:04d}.jpg`` and, first, the sidecar
``IMG_{index:04d}.json`` (:mod:`sitl.camera.capture`).
"""

from __future__ import annotations

import enum
import math
import pathlib
from collections.abc import Sequence

import numpy as np

from skynet import frames
from skynet.pinhole import camera_rotation_enu, matrix_to_quat_xyzw
from skynet.render import DEFAULT_NOISE, Renderer
from sitl.camera.capture import Capture, write_capture
from sitl.camera.model import CameraError, CameraModel
from sitl.world import World

_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class AttitudeFrame(enum.StrEnum):
    """The frame of a capture's yaw: ENU (from east, counter-clockwise) or NED (compass heading)."""

    ENU = "enu"
    NED = "ned"


class SiteCamera:
    """Renders the world from a vehicle's pose and writes geotagged JPEGs
    (a :class:`sitl.camera_api.TriggeredCamera`).

    ``home_enu_m``: the vehicle's home-relative frame origin in site ENU (m).
    ``site_origin``: if given, the capture's WGS84 fix places the camera
    instead (via skynet.frames). ``mount_offset_m``: camera position relative
    to the vehicle centre in the vehicle's yaw frame (forward, left, up), m.
    """

    def __init__(self, world: World, out_dir: str | pathlib.Path, model: CameraModel = CameraModel(), *,
                 home_enu_m: Sequence[float] = (0.0, 0.0, 0.0), site_origin: frames.Origin | None = None,
                 gimbal_pitch_rad: float = 0.0, attitude_frame: AttitudeFrame | str = AttitudeFrame.ENU,
                 mount_offset_m: Sequence[float] = (0.05, 0.0, -0.1), noise: float = DEFAULT_NOISE,
                 jpeg_quality: int = 90, seed: int = 0) -> None:
        try:
            attitude_frame = AttitudeFrame(attitude_frame)
        except ValueError:
            raise CameraError(f"attitude_frame must be 'ned' or 'enu', not {attitude_frame!r}") from None
        self.world = world
        self.out_dir = pathlib.Path(out_dir)
        self.model = model
        self.home_enu_m = np.asarray(home_enu_m, float)
        self.site_origin = site_origin
        self.gimbal_pitch_rad = float(gimbal_pitch_rad)
        self.attitude_frame = attitude_frame
        self.mount_offset_m = np.asarray(mount_offset_m, float)
        self.noise = float(noise)
        self.jpeg_quality = int(jpeg_quality)
        self.seed = int(seed)
        self.renderer = Renderer(world, model, self.noise)

    # ---- gimbal ---------------------------------------------------------

    def set_gimbal_pitch(self, pitch_rad: float) -> None:
        """Gimbal pitch (rad, 0 = horizontal, negative = down), clamped to the
        Solo gimbal's range [-90 deg, 0 deg]."""
        self.gimbal_pitch_rad = float(np.clip(pitch_rad, -math.pi / 2, 0.0))

    # ---- pose -----------------------------------------------------------

    def pose(self, pos_enu_m: Sequence[float], att_rpy_rad: Sequence[float],
             lat_deg: float | None = None, lon_deg: float | None = None,
             alt_amsl_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Camera position in site ENU (3,) m and camera -> ENU rotation (3, 3)
        for a vehicle at home-relative ENU ``pos_enu_m`` with ``att_rpy_rad``
        (or, with ``site_origin``, at the WGS84 fix: AMSL, as the site origin)."""
        yaw = float(att_rpy_rad[2])
        yaw_enu = (frames.heading_to_yaw_enu(yaw) if self.attitude_frame == AttitudeFrame.NED
                   else frames.wrap_pi(yaw))
        if self.site_origin is not None and lat_deg is not None:
            body = frames.geodetic_to_enu(lat_deg, lon_deg, alt_amsl_m, self.site_origin).reshape(3)
        else:
            body = self.home_enu_m + np.asarray(pos_enu_m, float)
        c, s = math.cos(yaw_enu), math.sin(yaw_enu)
        f, l, u = self.mount_offset_m
        cam = body + np.array([c * f - s * l, s * f + c * l, u])
        return cam, camera_rotation_enu(yaw_enu, self.gimbal_pitch_rad)

    # ---- rendering ------------------------------------------------------

    def render(self, cam_pos_enu_m: np.ndarray, rot_cam_to_enu: np.ndarray,
               rng: np.random.Generator | None = None) -> np.ndarray:
        """RGB image (H, W, 3) uint8 of the world from a camera pose (site ENU), by
        :meth:`skynet.render.Renderer.render`."""
        return self.renderer.render(cam_pos_enu_m, rot_cam_to_enu, rng)

    # ---- capture --------------------------------------------------------

    def capture(self, index: int, t_ns: int, pos_enu_m: Sequence[float], att_rpy_rad: Sequence[float],
                lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Capture:
        """Render and write photo ``index`` taken at ``t_ns`` (UTC ns) by a
        vehicle at home-relative ENU ``pos_enu_m`` (m) with ``att_rpy_rad``
        and WGS84 fix (lat_deg, lon_deg; alt_amsl_m above mean sea level, m).
        Returns the :class:`Capture` (file path and url, camera pose for
        MAVLink and the Photo message)."""
        cam_pos, rot = self.pose(pos_enu_m, att_rpy_rad, lat_deg, lon_deg, alt_amsl_m)
        rng = np.random.default_rng([self.seed, int(index)])
        img = self.render(cam_pos, rot, rng)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = (self.out_dir / f"IMG_{int(index):04d}.jpg").resolve()
        cap = Capture(int(index), int(t_ns), path, path.as_uri(), float(lat_deg), float(lon_deg), float(alt_amsl_m),
                      tuple(map(float, cam_pos)), matrix_to_quat_xyzw(rot), matrix_to_quat_xyzw(_ENU_TO_NED @ rot),
                      tuple(map(float, self.model.intrinsics)), self.model.width_px, self.model.height_px)
        write_capture(cap, img, self.model, self.jpeg_quality)
        return cap
