"""The concrete texture of the synthetic site: a seeded, tileable albedo tile (mottling, grain, pores),
its mipmaps, and a large-scale staining layer. Texels are TEXEL_M (m) on the surface."""

from __future__ import annotations

import functools

import numpy as np
from scipy import ndimage

TEXEL_M = 0.002           # finest texture sample: 2 mm
TILE_PX = 1024            # texture tile: 2.048 m, wraps
LOWFREQ_TEXEL_M = 0.08    # large-scale staining: 8 cm samples, 20 m tile
LOWFREQ_PX = 256
CONCRETE = 0.62           # mean albedo of the concrete
MIP_LEVELS = 7


def _tileable_noise(rng: np.random.Generator, n: int, sigma_px: float) -> np.ndarray:
    """Gaussian-filtered white noise on an n x n torus, unit std."""
    f = ndimage.gaussian_filter(rng.standard_normal((n, n)), sigma_px, mode="wrap")
    return f / (f.std() + 1e-12)


def concrete_tile(rng: np.random.Generator, n: int = TILE_PX) -> np.ndarray:
    """A tileable concrete albedo texture (n x n float32, TEXEL_M per texel):
    mottling, grain and sparse dark pores."""
    t = (CONCRETE + 0.035 * _tileable_noise(rng, n, 40.0) + 0.025 * _tileable_noise(rng, n, 6.0)
         + 0.02 * _tileable_noise(rng, n, 1.0))
    pores = ndimage.grey_dilation((rng.random((n, n)) < 0.0015).astype(float), size=2, mode="wrap")
    t = t - 0.18 * ndimage.gaussian_filter(pores, 0.7, mode="wrap")
    return np.clip(t, 0.05, 0.95).astype(np.float32)


def mipmaps(tile: np.ndarray, levels: int = MIP_LEVELS) -> list[np.ndarray]:
    """2x2 box-averaged pyramid: level k has texels of TEXEL_M * 2**k."""
    out = [tile]
    for _ in range(levels - 1):
        t = out[-1]
        if t.shape[0] < 4:
            break
        out.append(0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2]))
    return out


@functools.lru_cache(maxsize=4)
def texture(seed: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The concrete mipmaps and the large-scale staining of a seed (cached:
    building them takes most of a world's construction time; read-only)."""
    rng = np.random.default_rng([seed, 1])
    mip = mipmaps(concrete_tile(rng))
    lowfreq = (0.06 * _tileable_noise(rng, LOWFREQ_PX, 10.0)).astype(np.float32)
    for a in (*mip, lowfreq):
        a.setflags(write=False)
    return mip, lowfreq


def bilinear_wrap(tex: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear sample of a square tile at texel coordinates ``xy`` (N, 2), wrapping."""
    size = tex.shape[0]
    x, y = xy[:, 0], xy[:, 1]
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
    i0, j0 = x0.astype(np.int64) % size, y0.astype(np.int64) % size
    i1, j1 = (i0 + 1) % size, (j0 + 1) % size
    return ((tex[j0, i0] * (1 - fx) + tex[j0, i1] * fx) * (1 - fy)
            + (tex[j1, i0] * (1 - fx) + tex[j1, i1] * fx) * fy)
