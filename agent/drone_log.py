"""This drone in its agent's MCAP, as Foxglove's 3D, map and image panels read it.

Topics (frames: ``site`` the site's ENU, ``uavN`` the body, ``uavN_camera``
the camera; skynet.mcaptopics):

* ``/uavN/fix`` foxglove.LocationFix at TRANSFORM_HZ, only with a usable 3D position (no
  lat = lon = 0 before the autopilot's GPS lock);
* ``/uavN/tf`` foxglove.FrameTransform ``site`` -> ``uavN`` at TRANSFORM_HZ,
  and ``uavN`` -> ``uavN_camera`` at every photo (from the Photo's camera pose);
* ``/uavN/trail`` foxglove.PosesInFrame, the last TRAIL_POSES poses, at TRAIL_HZ;
* ``/uavN/scene`` foxglove.SceneUpdate at SCENE_HZ: the drone (in its own
  frame, so it moves with the transforms); every PLAN_SCENE_S also its
  planned path (decimated) and its slot;
* ``/uavN/camera/image`` foxglove.CompressedImage and
  ``/uavN/camera/calibration`` foxglove.CameraCalibration (the Photo's intrinsics).

The attitude is the UavState's roll, pitch, yaw (yaw ENU); the body frame
is x forward, y left, z up, so the autopilot's nose-up pitch is a negative
rotation about y.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from skynet import foxglove_msgs as fx
from skynet import messages
from skynet.mcaplog import McapLog
from skynet.mcaptopics import SITE_FRAME, camera_frame, uav_frame, uav_topic
from skynet.plan import Plan

#: Fix and body transform: at most this rate (Hz). A 3D panel interpolates between transforms, and
#: the full-rate track is in the log anyway (the UavState on the mesh topic): each record costs the
#: control loop's thread its building, and the log's thread its encoding and compression.
TRANSFORM_HZ = 10.0
#: Trail: poses kept (TRAIL_POSES / TRAIL_HZ = 60 s of flight) and their rate (Hz); a message holds them all.
TRAIL_POSES = 30
TRAIL_HZ = 0.5
#: The drone's scene entity is sent again at this rate (Hz), so a player seeking into the file finds it;
#: its planned path and slot (thousands of points, unchanging) only every PLAN_SCENE_S.
SCENE_HZ = 1.0
PLAN_SCENE_S = 30.0
#: The drawn planned path keeps at most this many points (a line in a 3D view, not the plan).
PATH_POINTS_MAX = 200
#: |lat| and |lon| below this (deg, ~1 cm) together are Null Island: an autopilot without a fix.
NULL_ISLAND_DEG = 1e-7
#: Drawn size of a drone (m): a Solo is ~0.5 m across its motors.
DRONE_SIZE_M = (0.5, 0.5, 0.2)
HEADING_ARROW_M = 1.0
DRONE_RGBA = fx.color(0.1, 0.5, 0.95)
PATH_RGBA = fx.color(0.2, 0.8, 0.3, 0.8)
SLOT_RGBA = fx.color(0.2, 0.8, 0.3, 0.4)
NS_PER_S = 1_000_000_000


def valid_fix(lat_deg: float, lon_deg: float, alt_m: float, position_ok: bool) -> bool:
    """A fix worth a map point: the autopilot reports a usable position, and it is not Null Island."""
    if not (position_ok and math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
        return False
    return not (abs(lat_deg) < NULL_ISLAND_DEG and abs(lon_deg) < NULL_ISLAND_DEG)


def body_quat(att_rpy_rad) -> fx.Quat:
    """The body (x forward, y left, z up) in the site's ENU, from roll, pitch (nose up), yaw (ENU)."""
    r, p, y = (float(a) for a in att_rpy_rad)
    return fx.quat_rpy(r, -p, y)


class DroneLog:
    """One drone's Foxglove messages (see the module docstring)."""

    def __init__(self, mcap: McapLog, uav_id: int) -> None:
        self.mcap = mcap
        self.id = uav_id
        self.frame = uav_frame(uav_id)
        self._topics = {part: uav_topic(uav_id, part) for part in ("fix", "tf", "trail", "scene")}
        self.trail: collections.deque = collections.deque(maxlen=TRAIL_POSES)
        self._next_trail_ns = 0
        self._next_transform_ns = 0
        self._next_scene_ns = 0
        self._next_plan_ns = 0
        self.path_enu_m: np.ndarray | None = None
        self.slot_enu_m: tuple[float, float, float] | None = None
        self.radius_m = DRONE_SIZE_M[0] / 2

    def set_plan(self, plan: Plan) -> None:
        """Draw this drone's planned path and slot (the plan's first sample) from now on."""
        for up in plan.uavs:
            if up.uav_id == self.id and len(up.samples):
                xyz = np.asarray(up.samples[:, 1:4], float)
                step = max(1, -(-len(xyz) // PATH_POINTS_MAX))
                self.path_enu_m = np.vstack([xyz[::step], xyz[-1:]])
                self.slot_enu_m = tuple(float(v) for v in up.samples[0, 1:4])
        self.radius_m = float(plan.uav_radius_m)

    def state(self, t_ns: int, pos_enu_m, att_rpy_rad, lat_deg: float, lon_deg: float, alt_amsl_m: float,
              position_ok: bool) -> None:
        """One telemetry state: at their rates fix, transform, trail and scene."""
        if t_ns < self._next_transform_ns:
            return
        self._next_transform_ns = t_ns + int(NS_PER_S / TRANSFORM_HZ)
        if valid_fix(lat_deg, lon_deg, alt_amsl_m, position_ok):
            self.mcap.location_fix(self._topics["fix"], t_ns, lat_deg, lon_deg, alt_amsl_m,
                                   frame_id=self.frame)
        x, y, z = pos_enu_m
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return
        q = body_quat(att_rpy_rad)
        self.mcap.foxglove(self._topics["tf"], t_ns,
                           *fx.frame_transform(t_ns, SITE_FRAME, self.frame, pos_enu_m, q))
        if t_ns >= self._next_trail_ns:
            self._next_trail_ns = t_ns + int(NS_PER_S / TRAIL_HZ)
            self.trail.append((tuple(float(v) for v in pos_enu_m), q))
            self.mcap.foxglove(self._topics["trail"], t_ns, *fx.poses_in_frame(t_ns, SITE_FRAME, self.trail))
        if t_ns >= self._next_scene_ns:
            self._next_scene_ns = t_ns + int(NS_PER_S / SCENE_HZ)
            with_plan = t_ns >= self._next_plan_ns
            if with_plan:
                self._next_plan_ns = t_ns + int(NS_PER_S * PLAN_SCENE_S)
            self.mcap.foxglove(self._topics["scene"], t_ns,
                               *fx.scene_update(self._entities(t_ns, with_plan)))

    def _entities(self, t_ns: int, with_plan: bool) -> list[dict]:
        name = f"uav{self.id}"
        out = [fx.entity(t_ns, self.frame, name,
                         cubes=[fx.cube((0, 0, 0), DRONE_SIZE_M, DRONE_RGBA)],
                         arrows=[fx.arrow((0, 0, 0), fx.IDENTITY, HEADING_ARROW_M, DRONE_RGBA)],
                         texts=[fx.text((0, 0, 0.4), name, DRONE_RGBA)])]
        if not with_plan:
            return out
        if self.path_enu_m is not None:
            out.append(fx.entity(t_ns, SITE_FRAME, f"{name}/path", lines=[fx.line(self.path_enu_m, PATH_RGBA)]))
        if self.slot_enu_m is not None:
            out.append(fx.entity(t_ns, SITE_FRAME, f"{name}/slot",
                                 spheres=[fx.sphere(self.slot_enu_m, 2 * self.radius_m, SLOT_RGBA)]))
        return out


def log_photo(mcap: McapLog, photo: messages.Photo) -> None:
    """A captured photo: image, calibration and the camera's transform from the body, at capture time."""
    uid, t = photo.uav_id, photo.capture_t_ns
    cam = camera_frame(uid)
    mcap.image(uav_topic(uid, "camera", "image"), t, photo.jpeg, cam)
    mcap.foxglove(uav_topic(uid, "camera", "calibration"), t,
                  *fx.camera_calibration(t, cam, photo.width, photo.height, photo.intrinsics))
    trans, rot = fx.relative_pose(photo.pos_enu_m, body_quat(photo.att_rpy_rad),
                                  photo.cam_pos_enu_m, tuple(photo.cam_quat_xyzw))
    mcap.foxglove(uav_topic(uid, "tf"), t, *fx.frame_transform(t, uav_frame(uid), cam, trans, rot))
