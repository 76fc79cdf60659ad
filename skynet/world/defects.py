"""Synthetic defects: kinds, the ground-truth record, how many of which sizes (the spec), their shapes,
and how much of a pixel each covers (box-filtered, so cracks thinner than a pixel keep their contrast).
Surface coordinates (u, v) are metres on the surface; positions are site ENU metres."""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

import numpy as np

SPALL_OUTLINE_POINTS = 48
#: Crack polylines have a vertex about every this many metres
CRACK_STEP_M = 0.04


class DefectKind(enum.Enum):
    CRACK = "crack"
    SPALL = "spall"


@dataclasses.dataclass(frozen=True, slots=True)
class TrueDefect:
    """One synthetic defect. ``pos_enu_m`` is a point on the surface at the
    defect's centre (for a crack, the midpoint of its arc length); ``size_m``
    is a crack's length or a spall's mean diameter; ``width_m`` a crack's
    width (a spall's diameter). ``shape`` holds the geometry in surface
    coordinates relative to ``uv_m``: a crack's polyline vertices (K, 2), or
    a spall's outline radii (K,) at equally spaced angles."""

    id: int
    kind: DefectKind
    surface: int
    surface_name: str
    uv_m: tuple[float, float]
    pos_enu_m: tuple[float, float, float]
    size_m: float
    width_m: float
    shape: tuple[tuple[float, ...], ...]

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind.value, "surface": self.surface,
                "surface_name": self.surface_name, "uv_m": list(self.uv_m),
                "pos_enu_m": list(self.pos_enu_m), "size_m": self.size_m,
                "width_m": self.width_m, "shape": [list(s) for s in self.shape]}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "TrueDefect":
        return cls(int(d["id"]), DefectKind(d["kind"]), int(d["surface"]), str(d["surface_name"]),
                   (float(d["uv_m"][0]), float(d["uv_m"][1])), tuple(float(x) for x in d["pos_enu_m"]),
                   float(d["size_m"]), float(d["width_m"]), tuple(tuple(map(float, s)) for s in d["shape"]))


@dataclasses.dataclass(frozen=True, slots=True)
class DefectSpec:
    """How many defects of which sizes, and where. ``surfaces`` names the
    surfaces that get defects (empty: all); counts are per square metre of
    surface, at least ``min_per_surface`` each."""

    cracks_per_m2: float = 0.12
    spalls_per_m2: float = 0.08
    min_per_surface: int = 1
    max_total: int = 60
    crack_length_m: tuple[float, float] = (0.15, 1.0)
    crack_width_m: tuple[float, float] = (0.003, 0.012)
    spall_diameter_m: tuple[float, float] = (0.08, 0.30)
    margin_m: float = 0.3          # keep defects this far inside a surface's edges
    separation_m: float = 0.5      # ... and this far apart (beyond their sizes)
    surfaces: tuple[str, ...] = ()


def crack_polyline(rng: np.random.Generator, length_m: float) -> np.ndarray:
    """A random-walk crack of arc length ``length_m``, centred on the midpoint
    of its arc length (K, 2) in surface metres."""
    k = max(6, int(math.ceil(length_m / CRACK_STEP_M)))
    step = length_m / k
    heading = rng.uniform(0, math.pi) + np.cumsum(rng.normal(0.0, 0.3, k))
    pts = np.concatenate([[[0.0, 0.0]], np.cumsum(step * np.stack([np.cos(heading), np.sin(heading)], 1), 0)])
    return pts - pts[k // 2] if k % 2 == 0 else pts - 0.5 * (pts[k // 2] + pts[k // 2 + 1])


def spall_radii(rng: np.random.Generator, diameter_m: float, k: int = SPALL_OUTLINE_POINTS) -> np.ndarray:
    """An irregular outline: radius at k angles, mean radius diameter/2."""
    th = np.linspace(0, 2 * math.pi, k, endpoint=False)
    r = np.ones(k)
    for h in range(2, 7):
        r += rng.uniform(0.02, 0.12) / (h / 2) * np.cos(h * th + rng.uniform(0, 2 * math.pi))
    r = r / r.mean()
    return 0.5 * diameter_m * r


def crack_coverage(rel: np.ndarray, poly: np.ndarray, width_m: float, fp: np.ndarray) -> np.ndarray:
    """Fraction of each pixel (footprint fp m, box filter across the crack)
    covered by a crack of ``width_m`` along polyline ``poly`` (K, 2)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    ap = rel[:, None, :] - a[None, :, :]
    s = np.clip(np.sum(ap * ab[None], axis=2) / L2[None], 0.0, 1.0)
    dist = np.sqrt(np.min(np.sum((ap - s[..., None] * ab[None]) ** 2, axis=2), axis=1))
    w = 0.5 * width_m
    lo = np.maximum(dist - 0.5 * fp, -w)
    hi = np.minimum(dist + 0.5 * fp, w)
    return np.clip((hi - lo) / fp, 0.0, 1.0)


def spall_coverage(rel: np.ndarray, radii: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Fraction of each pixel (footprint fp m) inside a spall of outline ``radii`` (K,) about (0, 0)."""
    k = len(radii)
    th = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * math.pi) / (2 * math.pi) * k
    i0 = np.floor(th).astype(int) % k
    f = th - np.floor(th)
    r = radii[i0] * (1 - f) + radii[(i0 + 1) % k] * f
    rho = np.hypot(rel[:, 0], rel[:, 1])
    return np.clip((r - rho) / fp + 0.5, 0.0, 1.0)
