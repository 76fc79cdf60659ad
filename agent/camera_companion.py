"""A camera on the agent's own board (``[camera] backend = "companion"``): the agent takes each of the
plan's photos itself and geotags it from its own telemetry.

At a trigger (:meth:`CompanionCamera.trigger`, called from the flight tick: no I/O, no waiting) the
pose of that moment is computed from the autopilot's newest state (agent/camera_geotag) and queued as a
:class:`~agent.camera_sources.FrameRequest`. :meth:`CompanionCamera.run` (the supervised photo task)
opens the frame source, takes each request's frame and hands the geotagged Photo on. A trigger whose
frame does not come in time is logged and skipped; a source that fails is reopened by the task's
supervision policy, with the requests still queued.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import math
import time
import types
from collections.abc import Awaitable, Callable, Sequence

from skynet import frames, messages
from skynet.camera_model import CameraModel
from skynet.mission import load_mission
from skynet.pinhole import matrix_to_quat_xyzw
from skynet.plan import Trigger

from . import camera_sources as sources
from .autopilot.base import VehicleState
from .camera import photo_id
from .camera_geotag import Mount, geotag
from .camera_sources import CameraSourceError, Frame, FrameRequest, FrameSource, FrameTimeout
from .config import CameraBackend, CameraConfig, CameraSource

log = logging.getLogger("agent.camera")

#: Triggers waiting for their frame at most; more are refused (a source that stopped delivering must
#: not grow the queue without bound: a mission has a few hundred photos)
MAX_PENDING = 256
#: Simulated noise seeds: world seed * this + instance (uav id - 1), as the SITL camera's
SEED_STRIDE = 1000
NS_PER_S = 1e9
#: The simulated source's module (see :func:`simulated`)
SIMULATED_MODULE = "agent.camera_simulated"


def mount_of(cfg: CameraConfig) -> Mount:
    """The :class:`Mount` of ``[camera]`` (degrees -> radians)."""
    return Mount(math.radians(cfg.mount_pitch_deg), math.radians(cfg.mount_yaw_deg),
                 tuple(float(v) for v in cfg.mount_offset_m), cfg.stabilised)


def simulated() -> types.ModuleType:
    """agent.camera_simulated, loaded on first use: only an agent whose ``camera.source`` is
    "simulated" pays for the world, the renderer, scipy and Pillow."""
    return importlib.import_module(SIMULATED_MODULE)


def library_problem(cfg: CameraConfig) -> str | None:
    """Why ``[camera]`` cannot work on this install (its source's library is absent), or None."""
    if cfg.backend is not CameraBackend.COMPANION:
        return None
    if cfg.source is CameraSource.V4L2 and sources.Device is None:
        return sources.missing_extra("v4l2", "linuxpy", "camera")
    if cfg.source is CameraSource.SIMULATED and simulated().Image is None:
        return sources.missing_extra("simulated", "PIL", "sim")
    return None


def make_source(cfg: CameraConfig, uav_id: int) -> tuple[FrameSource, CameraModel]:
    """The frame source of ``[camera]`` and its lens (scaled to each frame's size when tagging)."""
    lens = CameraModel(cfg.width, cfg.height, cfg.focal_length_mm, *cfg.sensor_size_mm)
    mission = load_mission(cfg.mission_file) if cfg.mission_file is not None else None
    if mission is not None:
        lens = CameraModel.from_mission(mission).scaled(cfg.width, cfg.height)
    if cfg.source is CameraSource.V4L2:
        return sources.V4l2Source(cfg.device, cfg.width, cfg.height, cfg.timeout_s), lens
    if cfg.source is CameraSource.DIRECTORY:
        return sources.DirectorySource(cfg.directory, cfg.timeout_s), lens
    return simulated().SimulatedSource(cfg.mission_file, cfg.world_seed, lens,
                                   noise_seed=cfg.world_seed * SEED_STRIDE + uav_id - 1,
                                   jpeg_quality=cfg.jpeg_quality), lens


def photo_from_frame(req: FrameRequest, frame: Frame, lens: CameraModel, *, uav_id: int, mission_id: str,
                     flight: str, header: dict) -> messages.Photo:
    """The Photo of one frame: its pose from the request, the intrinsics of ``lens`` at the frame's size."""
    p = req.pose
    return messages.Photo(
        **header, uav_id=uav_id, photo_seq=req.index, photo_id=photo_id(mission_id, uav_id, flight, req.index),
        mission_id=mission_id, capture_t_ns=req.t_utc_ns, lat_deg=p.lat_deg, lon_deg=p.lon_deg,
        alt_amsl_m=p.alt_amsl_m, pos_enu_m=p.pos_enu_m, att_rpy_rad=p.att_rpy_rad, cam_pos_enu_m=p.cam_pos_enu_m,
        cam_quat_xyzw=matrix_to_quat_xyzw(p.rot_cam_to_enu),
        intrinsics=tuple(float(v) for v in lens.scaled(frame.width, frame.height).intrinsics),
        width=frame.width, height=frame.height, jpeg=frame.jpeg)


class CompanionCamera:
    """Triggers -> poses -> frames of one UAV's companion camera (see the module docstring).

    ``state()``: the autopilot's newest state (None before the first); ``triggers``: the plan's, whose
    pitch points the gimbal with ``pitch_from_plan``; ``origin``: the plan's site origin."""

    def __init__(self, cfg: CameraConfig, source: FrameSource, lens: CameraModel, *, triggers: Sequence[Trigger],
                 origin: frames.Origin, state: Callable[[], VehicleState | None]) -> None:
        self.cfg = cfg
        self.source = source
        self.lens = lens
        self.mount = mount_of(cfg)
        self.triggers = tuple(triggers)
        self.origin = origin
        self.state = state
        self.requests: asyncio.Queue[FrameRequest] = asyncio.Queue(MAX_PENDING)

    def trigger(self, index: int, ordinal: int) -> str | None:
        """Queue the frame of trigger ``ordinal`` (1-based in the plan's list) as camera ``index``, posed
        now; the reason when it cannot be taken (no telemetry yet, too many waiting), else None."""
        st = self.state()
        if st is None:
            return "no telemetry yet: the frame could not be geotagged"
        t_mono = time.monotonic_ns()
        trig = self.triggers[ordinal - 1] if 0 < ordinal <= len(self.triggers) else None
        pitch = trig.pitch_rad if self.cfg.pitch_from_plan and trig is not None else None
        pose = geotag(st.lat_deg, st.lon_deg, st.alt_amsl_m, st.vel_ned_mps, st.att_rpy_rad, self.origin,
                      self.mount, age_s=(t_mono - st.t_mono_ns) / NS_PER_S, pitch_rad=pitch)
        try:
            self.requests.put_nowait(FrameRequest(index, time.time_ns(), t_mono, pose))
        except asyncio.QueueFull:
            return f"{MAX_PENDING} triggers already wait for their frames"
        return None

    async def run(self, on_frame: Callable[[FrameRequest, Frame], Awaitable[None]],
                  on_missed: Callable[[FrameRequest, str], None]) -> None:
        """Open the source and deliver each request's frame to ``on_frame`` (runs until cancelled); a
        frame that did not come in time goes to ``on_missed``. A failing source raises
        :class:`CameraSourceError` with the request put back at the head of the queue's order."""
        async with self.source:
            log.info("companion camera: %s open", type(self.source).__name__)
            while True:
                req = await self.requests.get()
                try:
                    frame = await self.source.grab(req)
                except FrameTimeout as exc:
                    on_missed(req, str(exc))
                    continue
                except CameraSourceError:
                    self._requeue_first(req)
                    raise
                await on_frame(req, frame)

    def _requeue_first(self, req: FrameRequest) -> None:
        rest = []
        while not self.requests.empty():
            rest.append(self.requests.get_nowait())
        for r in (req, *rest)[:MAX_PENDING]:
            self.requests.put_nowait(r)
