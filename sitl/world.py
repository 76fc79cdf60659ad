"""The synthetic inspection site: structures, concrete texture, defects.

A :class:`World` is a :class:`skynet.site.Site` (the geometry, shared with
the RCU) plus how it looks: a seeded, tileable procedural concrete texture
and a seeded set of defects with known positions and sizes - the ground
truth the RCU's detector is scored against.

* cracks: thin dark polylines (random walks), widths mm to cm, lengths 0.1-1 m;
* spalls: irregular darker, rougher patches 5-30 cm across.

:meth:`World.albedo` tells the camera (sitl/camera.py) the reflectance of
surface points given each pixel's footprint on the surface (m), so thin
cracks are drawn with their true sub-pixel coverage (a box filter) instead
of aliasing. Everything is in site ENU metres.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import ndimage

from skynet.site import Cylinder, Polygon, Site, inspection_surfaces

GROUND_TRUTH_VERSION = 1
TEXEL_M = 0.002           # finest texture sample: 2 mm
TILE_PX = 1024            # texture tile: 2.048 m, wraps
LOWFREQ_TEXEL_M = 0.08    # large-scale staining: 8 cm samples, 20 m tile
CONCRETE = 0.62           # mean albedo of the concrete
CRACK_DARKEN = 0.8        # a fully covered crack pixel keeps 20 % of its albedo
SPALL_DARKEN = 0.55       # spall albedo factor (exposed aggregate, shadowed)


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


def mipmaps(tile: np.ndarray, levels: int = 7) -> list[np.ndarray]:
    """2x2 box-averaged pyramid: level k has texels of TEXEL_M * 2**k."""
    out = [tile]
    for _ in range(levels - 1):
        t = out[-1]
        if t.shape[0] < 4:
            break
        out.append(0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2]))
    return out


@functools.lru_cache(maxsize=4)
def _texture(seed: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The concrete mipmaps and the large-scale staining of a seed (cached:
    building them takes most of a world's construction time; read-only)."""
    rng = np.random.default_rng([seed, 1])
    mip = mipmaps(concrete_tile(rng))
    lowfreq = (0.06 * _tileable_noise(rng, 256, 10.0)).astype(np.float32)
    for a in (*mip, lowfreq):
        a.setflags(write=False)
    return mip, lowfreq


def _surface_area(s: Cylinder | Polygon) -> float:
    if isinstance(s, Cylinder):
        return s.circumference_m * s.height_m
    uv = s.uv_polygon_m
    x, y = uv[:, 0], uv[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _crack_polyline(rng: np.random.Generator, length_m: float) -> np.ndarray:
    """A random-walk crack of arc length ``length_m``, centred on the midpoint
    of its arc length (K, 2) in surface metres."""
    k = max(6, int(math.ceil(length_m / 0.04)))
    step = length_m / k
    heading = rng.uniform(0, math.pi) + np.cumsum(rng.normal(0.0, 0.3, k))
    pts = np.concatenate([[[0.0, 0.0]], np.cumsum(step * np.stack([np.cos(heading), np.sin(heading)], 1), 0)])
    return pts - pts[k // 2] if k % 2 == 0 else pts - 0.5 * (pts[k // 2] + pts[k // 2 + 1])


def _spall_radii(rng: np.random.Generator, diameter_m: float, k: int = 48) -> np.ndarray:
    """An irregular outline: radius at k angles, mean radius diameter/2."""
    th = np.linspace(0, 2 * math.pi, k, endpoint=False)
    r = np.ones(k)
    for h in range(2, 7):
        r += rng.uniform(0.02, 0.12) / (h / 2) * np.cos(h * th + rng.uniform(0, 2 * math.pi))
    r = r / r.mean()
    return 0.5 * diameter_m * r


class World:
    """The site, its texture and defects. Build with :meth:`generate` or
    :meth:`from_mission`; the same seed gives the same world."""

    def __init__(self, site: Site, defects: Sequence[TrueDefect], seed: int,
                 sun_dir_enu: Sequence[float] = (0.4, -0.5, 0.75)) -> None:
        self.site = site
        self.defects = tuple(defects)
        self.seed = int(seed)
        # Each surface samples the tile at its own offset so piers differ.
        rng = np.random.default_rng([self.seed, 3])
        self.tile_offset_m = rng.uniform(0, TILE_PX * TEXEL_M, (max(1, len(site.surfaces)), 2))
        sun = np.asarray(sun_dir_enu, float)
        self.sun_dir_enu = sun / np.linalg.norm(sun)
        self._by_surface: dict[int, list[TrueDefect]] = {}
        self._half_extent: dict[int, np.ndarray] = {}
        for d in self.defects:
            self._by_surface.setdefault(d.surface, []).append(d)
            if d.kind is DefectKind.CRACK:
                pts = np.asarray(d.shape)
                self._half_extent[d.id] = np.max(np.abs(pts), axis=0) + d.width_m
            else:
                self._half_extent[d.id] = np.full(2, max(d.shape[0]))

    @property
    def mip(self) -> list[np.ndarray]:
        """Concrete texture mipmaps (built on first use: ground truth alone needs none)."""
        return _texture(self.seed)[0]

    @property
    def lowfreq(self) -> np.ndarray:
        return _texture(self.seed)[1]

    # ---- construction -------------------------------------------------

    @classmethod
    def generate(cls, site: Site, seed: int, spec: DefectSpec = DefectSpec()) -> "World":
        """Place defects on the site's surfaces at random (seeded), away
        from edges and from each other."""
        rng = np.random.default_rng([int(seed), 2])
        names = set(spec.surfaces)
        defects: list[TrueDefect] = []
        placed: list[tuple[int, np.ndarray, float]] = []
        for si, s in enumerate(site.surfaces):
            if names and s.name not in names:
                continue
            area = _surface_area(s)
            for kind, density in ((DefectKind.CRACK, spec.cracks_per_m2), (DefectKind.SPALL, spec.spalls_per_m2)):
                n = max(spec.min_per_surface, int(round(density * area)))
                for _ in range(n):
                    if len(defects) >= spec.max_total:
                        break
                    d = _place(rng, site, si, kind, spec, placed, len(defects))
                    if d is not None:
                        defects.append(d)
                        placed.append((si, np.asarray(d.pos_enu_m), d.size_m))
        return cls(site, defects, seed)

    @classmethod
    def from_mission(cls, mission: Any, seed: int | None = None, spec: DefectSpec | None = None) -> "World":
        """The world of a mission (duck-typed skynet.mission.Mission):
        geometry from :meth:`Site.from_mission`; defects on the inspection
        surfaces if the mission names them, else on every structure; crack
        widths no thinner than the mission's smallest feature s_f (eq. 4.1)."""
        site = Site.from_mission(mission)
        insp = getattr(mission, "inspection", None)
        names = tuple(getattr(s, "name", "") for s in inspection_surfaces(insp))
        names = tuple(n for n in names if any(x.name == n for x in site.surfaces))
        # The planner photographs the inspection surfaces: that is where defects
        # must be, densely enough that recall/precision mean something.
        spec = spec or (DefectSpec(cracks_per_m2=1.0, spalls_per_m2=0.6, min_per_surface=2, separation_m=0.3)
                        if names else DefectSpec())
        cam = getattr(mission, "camera", None)
        s_f = getattr(cam, "smallest_feature_m", None) or getattr(cam, "s_f_m", None)
        lo, hi = spec.crack_width_m
        if s_f:
            lo = max(lo, float(s_f))
            hi = max(hi, 3 * lo)
        spec = dataclasses.replace(spec, surfaces=names or spec.surfaces, crack_width_m=(lo, hi))
        if seed is None:
            seed = int(getattr(mission, "seed", 0) or 0)
        return cls.generate(site, seed, spec)

    # ---- ground truth -------------------------------------------------

    def ground_truth(self) -> tuple[TrueDefect, ...]:
        return self.defects

    def save_ground_truth(self, path: str | pathlib.Path) -> None:
        """Write the defects as JSON: {"version", "seed", "defects": [...]}, each
        defect with kind, pos_enu_m, size_m (plus its geometry). Read by
        :func:`load_ground_truth` and rcu.detect.load_truth."""
        doc = {"version": GROUND_TRUTH_VERSION, "seed": self.seed, "frame": "site ENU, m",
               "defects": [d.to_json() for d in self.defects]}
        p = pathlib.Path(path)
        tmp = p.with_suffix(p.suffix + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1))
        tmp.replace(p)

    # ---- appearance ---------------------------------------------------

    def albedo(self, surface: np.ndarray, uv_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """Reflectance (N,) in [0, 1] of surface points (surface ids (N,),
        uv (N, 2) m), each seen by a pixel covering ``footprint_m`` (N,) of
        surface (m): texture from the matching mipmap level, defects with
        their box-filtered coverage."""
        n = len(surface)
        out = np.empty(n, np.float32)
        fp = np.maximum(np.asarray(footprint_m, float), 1e-4)
        level = np.clip(np.floor(np.log2(fp / TEXEL_M) + 0.5), 0, len(self.mip) - 1).astype(int)
        off = self.tile_offset_m[np.clip(surface, 0, len(self.tile_offset_m) - 1)]
        uvo = uv_m + off
        for k in np.unique(level):
            m = level == k
            tex = self.mip[k]
            size = tex.shape[0]
            texel = TEXEL_M * TILE_PX / size
            iu = np.floor(uvo[m, 0] / texel).astype(np.int64) % size
            iv = np.floor(uvo[m, 1] / texel).astype(np.int64) % size
            out[m] = tex[iv, iu]
        # nearest sample: the staining is smooth over many texels (no visible steps)
        size = self.lowfreq.shape[0]
        out += self.lowfreq[np.floor(uvo[:, 1] / LOWFREQ_TEXEL_M).astype(np.int64) % size,
                            np.floor(uvo[:, 0] / LOWFREQ_TEXEL_M).astype(np.int64) % size]
        for si, defects in self._by_surface.items():
            idx = np.flatnonzero(surface == si)
            if idx.size == 0:
                continue
            uv_s = uv_m[idx]
            fp_margin = 0.5 * float(np.max(fp[idx])) + 0.005
            for d in defects:
                reach = self._half_extent[d.id] + fp_margin
                dv = uv_s[:, 1] - d.uv_m[1]
                near = np.abs(dv) < reach[1]
                du = uv_s[near, 0] - d.uv_m[0]
                du = self.site.wrap_du(si, du)
                ok = np.abs(du) < reach[0]
                if not np.any(ok):
                    continue
                sel = np.flatnonzero(near)[ok]
                j = idx[sel]
                rel = np.stack([du[ok], dv[sel]], axis=-1)
                if d.kind is DefectKind.CRACK:
                    cov = _crack_coverage(rel, np.asarray(d.shape), d.width_m, fp[j])
                    out[j] *= (1.0 - CRACK_DARKEN * cov).astype(np.float32)
                else:
                    cov = _spall_coverage(rel, np.asarray(d.shape[0]), fp[j])
                    rough = self.mip[min(1, len(self.mip) - 1)]
                    size = rough.shape[0]
                    iu = np.floor((rel[:, 0] + 0.37) / (2 * TEXEL_M)).astype(np.int64) % size
                    iv = np.floor((rel[:, 1] + 0.71) / (2 * TEXEL_M)).astype(np.int64) % size
                    rough_v = SPALL_DARKEN * CONCRETE + 2.0 * (rough[iv, iu] - CONCRETE)
                    out[j] = ((1 - cov) * out[j] + cov * rough_v).astype(np.float32)
        return np.clip(out, 0.0, 1.0)

    @staticmethod
    def _bilinear_wrap(tex: np.ndarray, xy: np.ndarray) -> np.ndarray:
        size = tex.shape[0]
        x, y = xy[:, 0], xy[:, 1]
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
        i0, j0 = x0.astype(np.int64) % size, y0.astype(np.int64) % size
        i1, j1 = (i0 + 1) % size, (j0 + 1) % size
        return ((tex[j0, i0] * (1 - fx) + tex[j0, i1] * fx) * (1 - fy)
                + (tex[j1, i0] * (1 - fx) + tex[j1, i1] * fx) * fy)

    def ground_albedo(self, xy_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """Reflectance (N,) of the ground (z = 0) at ENU (x, y): gravel and grass,
        sampled from a coarse mipmap level so it never looks like a defect."""
        tex = self.mip[-1]
        size = tex.shape[0]
        g = tex[(np.floor(xy_m[:, 1] / 0.25).astype(np.int64)) % size,
                (np.floor(xy_m[:, 0] / 0.25).astype(np.int64)) % size]
        return 0.45 * g + self._bilinear_wrap(self.lowfreq, xy_m / 0.5)


def _crack_coverage(rel: np.ndarray, poly: np.ndarray, width_m: float, fp: np.ndarray) -> np.ndarray:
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


def _spall_coverage(rel: np.ndarray, radii: np.ndarray, fp: np.ndarray) -> np.ndarray:
    k = len(radii)
    th = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * math.pi) / (2 * math.pi) * k
    i0 = np.floor(th).astype(int) % k
    f = th - np.floor(th)
    r = radii[i0] * (1 - f) + radii[(i0 + 1) % k] * f
    rho = np.hypot(rel[:, 0], rel[:, 1])
    return np.clip((r - rho) / fp + 0.5, 0.0, 1.0)


def _place(rng: np.random.Generator, site: Site, si: int, kind: DefectKind, spec: DefectSpec,
           placed: list[tuple[int, np.ndarray, float]], ident: int) -> TrueDefect | None:
    s = site.surfaces[si]
    ext = min(s.extent_uv_m())
    margin = min(spec.margin_m, 0.15 * ext)
    fit = max(0.05, 0.8 * (ext - 2 * margin))          # narrow surfaces get smaller defects
    if kind is DefectKind.CRACK:
        size = float(min(rng.uniform(*spec.crack_length_m), fit))
        width = float(np.exp(rng.uniform(math.log(spec.crack_width_m[0]), math.log(spec.crack_width_m[1]))))
        shape_arr = _crack_polyline(rng, size)
        half = np.max(np.abs(shape_arr), axis=0)
        shape = tuple(tuple(map(float, p)) for p in shape_arr)
    else:
        size = float(min(rng.uniform(*spec.spall_diameter_m), fit))
        width = size
        radii = _spall_radii(rng, size)
        half = np.array([radii.max(), radii.max()])
        shape = (tuple(map(float, radii)),)
    for attempt in range(60):
        if kind is DefectKind.CRACK and attempt:
            a = rng.uniform(0, 2 * math.pi)              # another orientation of the same crack
            rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            shape_arr = shape_arr @ rot.T
            half = np.max(np.abs(shape_arr), axis=0)
            shape = tuple(tuple(map(float, p)) for p in shape_arr)
        if isinstance(s, Cylinder):
            if s.height_m - 2 * (margin + half[1]) <= 0:
                return None
            uv = np.array([rng.uniform(0, s.circumference_m),
                           rng.uniform(margin + half[1], s.height_m - margin - half[1])])
        else:
            box = s.uv_polygon_m
            lo, hi = box.min(0) + margin + half, box.max(0) - margin - half
            if np.any(hi <= lo):
                continue
            uv = rng.uniform(lo, hi)
            pts = uv + np.array([[0, 0], [half[0], half[1]], [-half[0], half[1]],
                                 [half[0], -half[1]], [-half[0], -half[1]]])
            if not np.all(s.contains_uv(pts)):
                continue
        pos = s.point_at(uv)
        if all(np.linalg.norm(pos - p) > spec.separation_m + 0.5 * (size + sz) for _, p, sz in placed):
            return TrueDefect(ident, kind, si, s.name, (float(uv[0]), float(uv[1])),
                              tuple(map(float, pos)), size, width, shape)
    return None


def load_ground_truth(path: str | pathlib.Path) -> tuple[TrueDefect, ...]:
    """Read a file written by :meth:`World.save_ground_truth`."""
    doc = json.loads(pathlib.Path(path).read_text())
    if doc.get("version") != GROUND_TRUTH_VERSION:
        raise ValueError(f"{path}: ground truth version {doc.get('version')!r}, expected {GROUND_TRUTH_VERSION}")
    return tuple(TrueDefect.from_json(d) for d in doc["defects"])
