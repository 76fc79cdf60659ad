"""The camera of a ``skynet sitl`` vehicle, from its arguments (``--camera-mission`` and the camera group
of :func:`sitl.cli.add_camera_arguments`): the mission's synthetic site, seen from the vehicle's home."""

from __future__ import annotations

import argparse
import math
import pathlib

from skynet import frames
from skynet.mission import load_mission
from sitl.camera.model import CameraError, CameraModel
from sitl.camera.site_camera import AttitudeFrame, SiteCamera
from sitl.defaults import DEMO_RESOLUTION
from sitl.world import World

#: Per-instance camera noise seeds: world seed * this + instance
SEED_STRIDE = 1000
#: --camera-resolution value for the mission's own [camera] resolution
MISSION_RESOLUTION = "mission"


def _resolution(text: str) -> tuple[int, int] | None:
    """WxH from ``--camera-resolution``; None for 'mission'."""
    res = str(text or "").lower()
    if res == MISSION_RESOLUTION:
        return None
    try:
        w, h = (int(v) for v in (res or "x".join(map(str, DEMO_RESOLUTION))).split("x"))
    except ValueError:
        raise CameraError(f"--camera-resolution {res!r} is not WxH or 'mission'") from None
    return w, h


def camera_from_args(args: argparse.Namespace, home: frames.Origin, instance: int) -> SiteCamera | None:
    """The camera of SITL instance ``instance`` with home ``home`` (WGS84, altitude AMSL), or None without
    ``--camera-mission``. Its home offset in site ENU is the home fix converted about the mission's site
    origin (whose altitude is AMSL too)."""
    path = getattr(args, "camera_mission", None)
    if not path:
        return None
    mission = load_mission(path)
    origin = frames.Origin.from_seq(mission.site.origin)
    home_enu = frames.geodetic_to_enu(home.lat_deg, home.lon_deg, home.alt_amsl_m, origin).reshape(3)
    model = CameraModel.from_mission(mission)
    size = _resolution(getattr(args, "camera_resolution", ""))
    if size is not None:
        model = model.scaled(*size)
    world_seed = int(getattr(args, "world_seed", 1))
    world = World.from_mission(mission, seed=world_seed)
    world.mip                       # build the texture now, not during the first capture
    cam = SiteCamera(world, pathlib.Path(getattr(args, "camera_dir", "photos")), model, home_enu_m=home_enu,
                     attitude_frame=AttitudeFrame.ENU, seed=world_seed * SEED_STRIDE + int(instance))
    cam.set_gimbal_pitch(math.radians(float(getattr(args, "gimbal_pitch_deg", 0.0))))
    return cam
