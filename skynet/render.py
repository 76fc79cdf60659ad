"""The renderer of the synthetic site (skynet/world/): ray casting through a pinhole camera, with the
concrete texture filtered by each pixel's footprint and the defects drawn with their sub-pixel coverage.

The SITL's camera (sitl/camera/) and the agent's simulated companion camera (agent/camera_sources.py)
both render through it, so the same world seen from the same pose gives the same image.

Frames: the camera pose is in the site ENU frame (m); the rotation takes camera-frame vectors (x right,
y down, z forward along the optical axis) into ENU (skynet.pinhole).
"""

from __future__ import annotations

import numpy as np

from skynet.camera_model import CameraModel
from skynet.pinhole import pixel_rays
from skynet.world import World

_TINT_CONCRETE = np.array([1.0, 0.98, 0.94], np.float32)
_TINT_GROUND = np.array([0.80, 0.88, 0.62], np.float32)
_TINT_SKY = np.array([0.78, 0.86, 1.0], np.float32)
CHUNK_PX = 1 << 18      # pixels shaded at once: bounds memory at 12 MP, keeps arrays in cache
#: The per-pixel brightness noise of the sensor (std of a [0, 1] intensity)
DEFAULT_NOISE = 0.008


class Renderer:
    """Renders ``world`` through the pinhole ``model``; ``noise`` is the std of the per-pixel brightness
    noise added when :meth:`render` is given a generator."""

    def __init__(self, world: World, model: CameraModel = CameraModel(), noise: float = DEFAULT_NOISE) -> None:
        self.world = world
        self.model = model
        self.noise = float(noise)
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    def _pixels(self) -> tuple[np.ndarray, np.ndarray]:
        if self._grid is None:
            w, h = self.model.width_px, self.model.height_px
            rows, cols = np.mgrid[0:h, 0:w]
            self._grid = (cols.ravel() + 0.5, rows.ravel() + 0.5)
        return self._grid

    def render(self, cam_pos_enu_m: np.ndarray, rot_cam_to_enu: np.ndarray,
               rng: np.random.Generator | None = None) -> np.ndarray:
        """RGB image (H, W, 3) uint8 of the world from a camera pose (site ENU)."""
        w, h = self.model.width_px, self.model.height_px
        cols, rows = self._pixels()
        origin = np.asarray(cam_pos_enu_m, float)
        out = np.empty((w * h, 3), np.uint8)
        for a in range(0, w * h, CHUNK_PX):
            b = min(a + CHUNK_PX, w * h)
            rgb = self._shade(origin, pixel_rays(rot_cam_to_enu, self.model.intrinsics, cols[a:b], rows[a:b]))
            if rng is not None and self.noise > 0:
                rgb += rng.normal(0.0, self.noise, (b - a, 1)).astype(np.float32)
            out[a:b] = (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        return out.reshape(h, w, 3)

    def _shade(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Linear RGB (N, 3) float32 seen along rays ``dirs`` from ``origin``."""
        hits = self.world.site.raycast(origin, dirs)
        n = dirs.shape[0]
        rgb = np.empty((n, 3), np.float32)
        norm_d = np.sqrt(dirs[:, 0] ** 2 + dirs[:, 1] ** 2 + dirs[:, 2] ** 2)
        fpix = 1.0 / self.model.intrinsics[0]
        hit = hits.hit
        idx = np.flatnonzero(hit)
        if idx.size:
            nrm = hits.normal[idx]
            d = dirs[idx]
            cos_i = (nrm[:, 0] * d[:, 0] + nrm[:, 1] * d[:, 1] + nrm[:, 2] * d[:, 2]) / norm_d[idx]
            sun = self.world.sun_dir_enu
            n_sun = nrm[:, 0] * sun[0] + nrm[:, 1] * sun[1] + nrm[:, 2] * sun[2]
            n_sun = np.where(cos_i > 0, -n_sun, n_sun)         # back face of a thin polygon
            # pixel footprint on the surface: depth x angular pixel size / obliquity
            fp = hits.t[idx] * fpix / np.maximum(np.abs(cos_i), 0.25)
            alb = self.world.albedo(hits.surface[idx], hits.uv_m[idx], fp)
            light = 1.25 * (0.7 + 0.3 * np.maximum(0.0, n_sun))  # exposure x (ambient + sun)
            rgb[idx] = (alb * light.astype(np.float32))[:, None] * _TINT_CONCRETE
        miss = np.flatnonzero(~hit)
        if miss.size:
            down = dirs[miss, 2] < -1e-6
            gi = miss[down] if origin[2] > 0 else miss[:0]
            if gi.size:
                t = -origin[2] / dirs[gi, 2]
                xy = origin[:2] + t[:, None] * dirs[gi, :2]
                rgb[gi] = (0.85 * self.world.ground_albedo(xy, t * norm_d[gi] * fpix))[:, None] * _TINT_GROUND
            si = miss[~down] if origin[2] > 0 else miss
            el = np.clip(dirs[si, 2] / norm_d[si], 0.0, 1.0)
            rgb[si] = (0.78 + 0.15 * el)[:, None] * _TINT_SKY
        return rgb
