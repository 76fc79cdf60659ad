"""The synthetic inspection site: a :class:`World` is a :class:`skynet.site.Site` (the geometry, shared
with the RCU) plus how it looks: the concrete texture (:mod:`skynet.world.texture`) and a seeded set of
defects with known positions and sizes (:mod:`skynet.world.defects`), the ground truth the RCU's detector
is scored against.

:meth:`World.albedo` tells the renderer (skynet/render.py) the reflectance of surface points given each
pixel's footprint on the surface (m), so thin cracks are drawn with their true sub-pixel coverage (a box
filter) instead of aliasing. Everything is in site ENU metres.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Sequence

import numpy as np

from skynet.mission import Mission
from skynet.site import Site
from skynet.world.defects import DefectKind, DefectSpec, TrueDefect, crack_coverage, spall_coverage
from skynet.world.ground_truth import save_ground_truth
from skynet.world.placement import generate_defects
from skynet.world.texture import CONCRETE, LOWFREQ_TEXEL_M, TEXEL_M, TILE_PX, bilinear_wrap, texture

CRACK_DARKEN = 0.8        # a fully covered crack pixel keeps 20 % of its albedo
SPALL_DARKEN = 0.55       # spall albedo factor (exposed aggregate, shadowed)
GROUND_TEXEL_M = 0.25     # the ground samples the coarsest mipmap at this spacing
GROUND_LOWFREQ_M = 0.5    # ... and the staining layer at this one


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
        return texture(self.seed)[0]

    @property
    def lowfreq(self) -> np.ndarray:
        return texture(self.seed)[1]

    # ---- construction -------------------------------------------------

    @classmethod
    def generate(cls, site: Site, seed: int, spec: DefectSpec = DefectSpec()) -> "World":
        """Place defects on the site's surfaces at random (seeded), away
        from edges and from each other."""
        defects = generate_defects(site, seed, spec)
        return cls(site, defects, seed)

    @classmethod
    def from_mission(cls, mission: Mission, seed: int = 0, spec: DefectSpec | None = None) -> "World":
        """The world of a mission: geometry from :meth:`Site.from_mission`; defects on the inspection
        surfaces if the mission names them, else on every structure; crack widths no thinner than the
        mission's smallest feature s_f (eq. 4.1)."""
        site = Site.from_mission(mission)
        surfaces = mission.inspection.surface if mission.inspection is not None else ()
        names = tuple(s.name for s in surfaces if any(x.name == s.name for x in site.surfaces))
        # The planner photographs the inspection surfaces: that is where defects
        # must be, densely enough that recall/precision mean something.
        spec = spec or (DefectSpec(cracks_per_m2=1.0, spalls_per_m2=0.6, min_per_surface=2, separation_m=0.3)
                        if names else DefectSpec())
        s_f = mission.camera.smallest_feature_m if mission.camera is not None else None
        lo, hi = spec.crack_width_m
        if s_f:
            lo = max(lo, float(s_f))
            hi = max(hi, 3 * lo)
        spec = dataclasses.replace(spec, surfaces=names or spec.surfaces, crack_width_m=(lo, hi))
        return cls.generate(site, seed, spec)

    # ---- ground truth -------------------------------------------------

    def ground_truth(self) -> tuple[TrueDefect, ...]:
        return self.defects

    def save_ground_truth(self, path: str | pathlib.Path) -> None:
        """Write the defects as JSON (:func:`skynet.world.ground_truth.save_ground_truth`)."""
        save_ground_truth(path, self.seed, self.defects)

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
                    cov = crack_coverage(rel, np.asarray(d.shape), d.width_m, fp[j])
                    out[j] *= (1.0 - CRACK_DARKEN * cov).astype(np.float32)
                else:
                    cov = spall_coverage(rel, np.asarray(d.shape[0]), fp[j])
                    rough = self.mip[min(1, len(self.mip) - 1)]
                    size = rough.shape[0]
                    iu = np.floor((rel[:, 0] + 0.37) / (2 * TEXEL_M)).astype(np.int64) % size
                    iv = np.floor((rel[:, 1] + 0.71) / (2 * TEXEL_M)).astype(np.int64) % size
                    rough_v = SPALL_DARKEN * CONCRETE + 2.0 * (rough[iv, iu] - CONCRETE)
                    out[j] = ((1 - cov) * out[j] + cov * rough_v).astype(np.float32)
        return np.clip(out, 0.0, 1.0)

    def ground_albedo(self, xy_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """Reflectance (N,) of the ground (z = 0) at ENU (x, y): gravel and grass,
        sampled from a coarse mipmap level so it never looks like a defect."""
        tex = self.mip[-1]
        size = tex.shape[0]
        g = tex[(np.floor(xy_m[:, 1] / GROUND_TEXEL_M).astype(np.int64)) % size,
                (np.floor(xy_m[:, 0] / GROUND_TEXEL_M).astype(np.int64)) % size]
        return 0.45 * g + bilinear_wrap(self.lowfreq, xy_m / GROUND_LOWFREQ_M)
