"""Where defects go: seeded placement on a site's surfaces, away from edges and from each other."""

from __future__ import annotations

import math

import numpy as np

from skynet.site import Cylinder, Polygon, Site
from skynet.world.defects import DefectKind, DefectSpec, TrueDefect, crack_polyline, spall_radii

#: Attempts to place one defect before giving up on it
PLACE_ATTEMPTS = 60


def surface_area(s: Cylinder | Polygon) -> float:
    """Area of a surface, m^2."""
    if isinstance(s, Cylinder):
        return s.circumference_m * s.height_m
    uv = s.uv_polygon_m
    x, y = uv[:, 0], uv[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def place_defect(rng: np.random.Generator, site: Site, si: int, kind: DefectKind, spec: DefectSpec,
           placed: list[tuple[int, np.ndarray, float]], ident: int) -> TrueDefect | None:
    """One defect of ``kind`` on surface ``si``, clear of those ``placed``; None if none fits."""
    s = site.surfaces[si]
    ext = min(s.extent_uv_m())
    margin = min(spec.margin_m, 0.15 * ext)
    fit = max(0.05, 0.8 * (ext - 2 * margin))          # narrow surfaces get smaller defects
    if kind is DefectKind.CRACK:
        size = float(min(rng.uniform(*spec.crack_length_m), fit))
        width = float(np.exp(rng.uniform(math.log(spec.crack_width_m[0]), math.log(spec.crack_width_m[1]))))
        shape_arr = crack_polyline(rng, size)
        half = np.max(np.abs(shape_arr), axis=0)
        shape = tuple(tuple(map(float, p)) for p in shape_arr)
    else:
        size = float(min(rng.uniform(*spec.spall_diameter_m), fit))
        width = size
        radii = spall_radii(rng, size)
        half = np.array([radii.max(), radii.max()])
        shape = (tuple(map(float, radii)),)
    for attempt in range(PLACE_ATTEMPTS):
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


def generate_defects(site: Site, seed: int, spec: DefectSpec) -> list[TrueDefect]:
    """Defects on the site's surfaces (those ``spec.surfaces`` names, or all) at random (seeded)."""
    rng = np.random.default_rng([int(seed), 2])
    names = set(spec.surfaces)
    defects: list[TrueDefect] = []
    placed: list[tuple[int, np.ndarray, float]] = []
    for si, s in enumerate(site.surfaces):
        if names and s.name not in names:
            continue
        area = surface_area(s)
        for kind, density in ((DefectKind.CRACK, spec.cracks_per_m2), (DefectKind.SPALL, spec.spalls_per_m2)):
            n = max(spec.min_per_surface, int(round(density * area)))
            for _ in range(n):
                if len(defects) >= spec.max_total:
                    break
                d = place_defect(rng, site, si, kind, spec, placed, len(defects))
                if d is not None:
                    defects.append(d)
                    placed.append((si, np.asarray(d.pos_enu_m), d.size_m))
    return defects
