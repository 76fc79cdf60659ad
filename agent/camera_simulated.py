"""The simulated companion camera: the synthetic site (skynet/world/) rendered from the frame's pose
with the renderer of the SITL's camera (skynet/render.py), JPEG-encoded with Pillow (the ``[sim]``
extra). A :class:`~agent.camera_sources.FrameSource`; loaded by agent.camera_companion only when
``camera.source = "simulated"``.
"""

from __future__ import annotations

import asyncio
import io
import multiprocessing
import pathlib
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from skynet.camera_model import CameraModel
from skynet.mission import load_mission
from skynet.render import Renderer
from skynet.world import World

from .camera_sources import CameraSourceError, Frame, FrameRequest, missing_extra

try:  # the simulated source encodes its JPEGs with Pillow (the [sim] extra)
    from PIL import Image
except ImportError:
    Image = None

#: The renderer of this worker process (built by :func:`_init_worker`; one per SimulatedSource's pool)
_WORKER: Renderer | None = None


def _init_worker(mission_file: str, world_seed: int, model: CameraModel) -> None:
    global _WORKER
    world = World.from_mission(load_mission(mission_file), seed=world_seed)
    world.mip                          # the texture now, not at the first photo
    _WORKER = Renderer(world, model)


def _render_jpeg(cam_pos_enu_m: tuple[float, float, float], rot_cam_to_enu: np.ndarray, noise_seed: int, index: int,
                 jpeg_quality: int) -> bytes:
    rng = np.random.default_rng([noise_seed, int(index)])
    img = _WORKER.render(np.asarray(cam_pos_enu_m, float), rot_cam_to_enu, rng)
    buf = io.BytesIO()
    Image.fromarray(img, "RGB").save(buf, "JPEG", quality=jpeg_quality)
    return buf.getvalue()


class SimulatedSource:
    """The synthetic site of ``mission_file`` (defects of ``world_seed``, as the loopback's ground truth)
    seen through ``model`` from each request's pose; per-frame noise seeded by ``noise_seed`` and the
    index, as the SITL camera's. It renders in one worker process of its own (spawned, not forked: the
    agent runs Zenoh's threads), so that ray casting never holds the agent's interpreter lock while
    it flies."""

    def __init__(self, mission_file: str | pathlib.Path, world_seed: int, model: CameraModel, *, noise_seed: int,
                 jpeg_quality: int) -> None:
        self.mission_file = str(mission_file)
        self.world_seed = int(world_seed)
        self.model = model
        self.noise_seed = int(noise_seed)
        self.jpeg_quality = int(jpeg_quality)
        self._pool: ProcessPoolExecutor | None = None

    async def __aenter__(self) -> SimulatedSource:
        if Image is None:
            raise CameraSourceError(missing_extra("simulated", "PIL", "sim"))
        self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
                                         initargs=(self.mission_file, self.world_seed, self.model))
        await self._run(int)            # the worker up, its world built
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    async def _run(self, fn, *args):
        try:
            return await asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)
        except BrokenProcessPool as exc:
            raise CameraSourceError(f"the simulated camera's renderer died: {exc}") from exc

    async def grab(self, req: FrameRequest) -> Frame:
        p = req.pose
        jpeg = await self._run(_render_jpeg, p.cam_pos_enu_m, p.rot_cam_to_enu, self.noise_seed, req.index,
                               self.jpeg_quality)
        m = self.model
        return Frame(jpeg, m.width_px, m.height_px, f"simulated frame {req.index}")
