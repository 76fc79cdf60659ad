"""Intermediate waypoints for reconfiguration (section 6.2.2, eqs. 6.1-6.3).

A candidate IWP sits at the midpoint of the shortest segment P_p P_q between
two adjacent obstacle cylinders p, q (6.3) whose gap d_pq lets a single UAV
through but not the formation: 2 (r_Q + c) <= d_pq < 2 (r_Q + r_F), with c
the clearance of ``[reconfiguration]``. Both obstacles must reach into the
altitude band (otherwise the formation flies over), no third obstacle may
cut P_p P_q, and the IWP must lie within the corridor around the straight
start-target line.

The IWP's shape is the first of ``[reconfiguration] shapes`` whose lateral
half-width w (largest |x_F| of its offsets) passes: 2 (r_Q + w + c) <= d_pq.
Shrink uses the largest factor that fits (>= ``shrink_min``); alignment is a
single file (w = 0); rotation turns the shape about the forward axis.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from skynet import formation as fm
from skynet.mission import Mission

#: "shrink" scales the formation by a multiple of 1/SHRINK_STEPS, at most MAX_SHRINK_FACTOR
SHRINK_STEPS = 20
MAX_SHRINK_FACTOR = 0.95
#: "alignment" without a spacing in the mission: two UAV radii plus this gap between neighbours (m)
DEFAULT_ALIGNMENT_GAP_M = 1.0
#: without a corridor in the mission, IWPs are looked for within this fraction of the start-target distance
DEFAULT_CORRIDOR_FRAC = 0.3

@dataclasses.dataclass(frozen=True, slots=True)
class Iwp:
    """One IWP: horizontal position (ENU m), the obstacle pair and gap (m), the shape
    name and its offsets (formation frame, m), the lateral half-width (m) and the
    hold half-length (m of path either side of the IWP kept in the new shape).

    Its *corridor* is the rectangle centred on the IWP, ``gap_m`` wide along the
    P_p -> P_q axis and 2 ``hold_m`` long across it: the passage itself. Only
    there does the cost assume the new shape, and a path that enters it
    reconfigures."""

    xy: tuple[float, float]
    obstacles: tuple[str, str]
    gap_m: float
    shape: str
    offsets: tuple[tuple[float, float, float], ...]
    half_width_m: float
    hold_m: float
    segment: tuple[tuple[float, float], tuple[float, float]]   # P_p, P_q

    @property
    def axis(self) -> np.ndarray:
        """Unit vector P_p -> P_q (horizontal)."""
        a, b = np.asarray(self.segment[0]), np.asarray(self.segment[1])
        return (b - a) / max(float(np.linalg.norm(b - a)), 1e-12)

    def in_corridor(self, xy) -> np.ndarray:
        """Which horizontal points (..., 2) lie in the passage corridor."""
        d = np.asarray(xy, float) - np.asarray(self.xy)
        e = self.axis
        a = d @ e
        b = d @ np.array([-e[1], e[0]])
        return (np.abs(a) <= self.gap_m / 2) & (np.abs(b) <= self.hold_m)


def lateral_half_width(offsets) -> float:
    """Largest |x_F| (across the direction of travel) of a shape's offsets, m."""
    r = np.asarray(offsets, float)
    return float(np.max(np.abs(r[:, 0]))) if len(r) else 0.0


def choose_shape(m: Mission, gap_m: float) -> tuple[str, np.ndarray] | None:
    """The first allowed shape that fits through a gap of ``gap_m`` (see module doc)."""
    r = m.reconfiguration
    r_q = m.formation.uav_radius
    nom = m.offsets
    w_nom = lateral_half_width(nom)
    free = gap_m / 2 - r_q - r.clearance_m          # lateral room for the half-width
    for shape in r.shapes:
        if shape == "shrink":
            if w_nom <= 0:
                continue
            factor = math.floor(min(free / w_nom, MAX_SHRINK_FACTOR) * SHRINK_STEPS) / SHRINK_STEPS
            if factor >= r.shrink_min:
                off = fm.scaled(nom, factor)
                if fm.min_pair_distance(off) >= 2 * r_q:
                    return shape, off
        elif shape == "alignment":
            spacing = r.alignment_spacing_m or 2 * r_q + DEFAULT_ALIGNMENT_GAP_M
            off = fm.alignment(nom, spacing)
            if free >= lateral_half_width(off):
                return shape, off
        elif shape == "rotation":
            off = fm.rotated(nom, math.radians(r.rotation_deg))
            z0, z1 = m.leg.altitude
            if free >= lateral_half_width(off) and np.ptp(off[:, 2]) <= (z1 - z0):
                return shape, off
    return None


def find_iwps(m: Mission) -> list[Iwp]:
    """Candidate IWPs of mission ``m`` (6.3) with their shapes; empty if none allowed."""
    if not m.reconfiguration.shapes or len(m.offsets) < 2:
        return []
    c, rad, h = m.obstacle_arrays()
    r_q = m.formation.uav_radius
    r_f = fm.formation_radius(m.offsets)
    clr = m.reconfiguration.clearance_m
    z_min = m.leg.altitude[0]
    s, t = m.start[:2], m.target[:2]
    corridor = m.reconfiguration.corridor_m
    if corridor is None:
        corridor = DEFAULT_CORRIDOR_FRAC * float(np.linalg.norm(t - s))
    out: list[Iwp] = []
    k = len(rad)
    for p in range(k):
        for q in range(p + 1, k):
            d = float(np.linalg.norm(c[q] - c[p]))
            gap = d - rad[p] - rad[q]
            if not (2 * (r_q + clr) <= gap < 2 * (r_q + r_f)):
                continue
            if min(h[p], h[q]) + r_q < z_min:       # the band passes over one of them
                continue
            u = (c[q] - c[p]) / d
            pp, pq = c[p] + rad[p] * u, c[q] - rad[q] * u
            mid = 0.5 * (pp + pq)                                         # (6.3)
            others = [i for i in range(k) if i not in (p, q)]
            if any(_seg_point_dist(pp, pq, c[i]) < rad[i] + r_q for i in others):
                continue                                                  # not adjacent
            if _seg_point_dist(s, t, mid) > corridor:
                continue
            choice = choose_shape(m, gap)
            if choice is None:
                continue
            shape, off = choice
            along = max(float(np.ptp(m.offsets[:, 1])), float(np.ptp(off[:, 1]))) / 2
            hold = m.reconfiguration.hold_m + max(rad[p], rad[q]) + along + r_q + clr
            out.append(Iwp((float(mid[0]), float(mid[1])), (m.obstacles[p].name, m.obstacles[q].name),
                           float(gap), shape, tuple(tuple(float(v) for v in row) for row in off),
                           lateral_half_width(off), float(hold),
                           ((float(pp[0]), float(pp[1])), (float(pq[0]), float(pq[1])))))
    return out


def passes(iwp: Iwp, path_xy) -> bool:
    """Whether the horizontal path ``path_xy`` (N, 2), densely sampled, enters the
    IWP's corridor: there the cost assumed the new shape, so the formation must
    reconfigure."""
    return bool(np.any(iwp.in_corridor(path_xy)))


def crossed(iwp: Iwp, path_xy) -> bool:
    """Whether the horizontal polyline ``path_xy`` (N, 2) crosses the IWP's gap P_p P_q."""
    a, b = np.asarray(iwp.segment[0]), np.asarray(iwp.segment[1])
    p = np.asarray(path_xy, float)
    for i in range(len(p) - 1):
        if _segments_intersect(p[i], p[i + 1], a, b):
            return True
    return False


def _seg_point_dist(a, b, p) -> float:
    a, b, p = (np.asarray(v, float) for v in (a, b, p))
    ab = b - a
    L2 = float(ab @ ab)
    t = 0.0 if L2 == 0 else float(np.clip((p - a) @ ab / L2, 0, 1))
    return float(np.linalg.norm(a + t * ab - p))


def _segments_intersect(p1, p2, q1, q2) -> bool:
    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    d1, d2 = cross(q1, q2, p1), cross(q1, q2, p2)
    d3, d4 = cross(p1, p2, q1), cross(p1, p2, q2)
    return (d1 * d2 <= 0) and (d3 * d4 <= 0) and not (d1 == d2 == 0)
