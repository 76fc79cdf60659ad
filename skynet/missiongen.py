"""Random missions that are feasible by construction (``skynet mission random``).

:func:`random_mission` draws, from an explicit ``np.random.Generator``, one
mission table in the schema of docs/mission-file.md (local ENU m, z up, the
site's SW corner at the origin):

* a leg of random heading and length between a start and a target zone,
  each a disc kept free of obstacles: the start zone holds the formation's
  slots at t = 0, the take-off positions (given, or the loader's default
  row, skynet/takeoff_layout.py) and the transfers between them; the target
  zone holds the slots at the end and the landings;
* usually a row of piers across the leg (a viaduct) with one main gap near
  the straight line: either narrow (one UAV fits, the formation does not, so
  the planner puts an IWP there, eq. 6.3) or wide enough for the whole
  formation with the planner's margin; the other gaps of the row are closed,
  narrow or wide;
* scattered poles, trees and buildings clear of both zones and of the row's
  passage, 5-20 obstacles in all;
* sometimes surfaces to inspect: faces of the main gap's piers (outward
  normals, in the altitude band the formation flies through), a camera and a
  stand-off band;
* a formation of K slots (triangular lattice or line abreast) spaced at
  least 2 r_Q plus a margin (6.1), a modest θ-PSO budget and reconfiguration
  allowed (alignment always among the shapes, so every narrow gap has one).

Pure: no I/O, no global RNG. :mod:`skynet.mission_toml` writes the table.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from skynet import formation as fm
from skynet.takeoff_layout import row_spacing_m

#: UAVs a generated formation may have.
MIN_UAVS, MAX_UAVS = 2, 6
#: r_Q of a 3DR Solo with propellers (m).
UAV_RADIUS_M = 0.5
#: Obstacles in a generated site.
MIN_OBSTACLES, MAX_OBSTACLES = 5, 20
#: Slot spacing beyond 2 r_Q (m): keeper error plus GNSS noise of two neighbours.
SPACING_MARGIN_M = (1.5, 3.0)
#: Clearance the IWP shapes keep in a gap (m), [reconfiguration] clearance_m.
IWP_CLEARANCE_M = 0.3
#: The planner's cost margin added to r_Q (m), [planner] margin_m (its default).
PLANNER_MARGIN_M = 0.5
#: A narrow gap is at least a single file's 2 (r_Q + clearance) plus this (m): corner rounding of
#: the path and the keepers' lateral error in the passage.
NARROW_SLACK_M = 1.2
#: A wide gap exceeds the formation's planned width 2 (r_Q + margin + r_F) by this (m).
WIDE_SLACK_M = (2.5, 6.0)
#: A closed gap (no UAV fits: below 2 (r_Q + clearance)), m.
CLOSED_GAP_M = (0.2, 1.2)
#: Free disc around the start beyond the formation radius (m): the default take-off row
#: stands 6 m behind the start (takeoff_layout.BACK_STEPS_M) and spans (K - 1) row spacings.
START_ZONE_EXTRA_M = 10.0
#: Free disc around the target beyond r_F + r_Q (m): end of the path, hover and landing.
TARGET_ZONE_EXTRA_M = 4.0
#: Site margin around the start-target box (m): take-off room and detours round the row's ends.
SITE_MARGIN_M = (16.0, 28.0)
#: Distance of the row from either end of the leg beyond the reconfiguration's needs (m).
ROW_END_ROOM_M = 4.0
#: Scattered obstacles keep this much more than the formation's width from the row's passage (m).
PASSAGE_KEEP_M = 3.0
#: Minimum gap between two scattered obstacles, or one and a pier (m).
OBSTACLE_GAP_M = 1.0
#: A surface spans this far above and below the altitude the leg crosses the row at (m):
#: a level camera at 1.6 m sees about ±1.25 m (docs/mission-file.md, the assessment).
SURFACE_HALF_HEIGHT_M = 1.5
#: Height step between the agents' transfer layers (m), rounded up: D = 2 r_Q + 1 m transfer
#: margin, plus the 0.6 m slot tolerance (agent/transfer.py, agent/initcheck/routes.py). The
#: highest layer is K steps above the highest slot, and a UAV above bounds_max holds (the
#: bounds failsafe), so the site's ceiling must clear it.
TRANSFER_LAYER_STEP_M = 2.7
#: Room above the highest transfer layer (m): the climb's overshoot.
CEILING_ROOM_M = 2.0
#: 3DR Solo's GoPro (as in deploy/missions/bridge-ch6.toml).
CAMERA = {"resolution_px": [4000, 3000], "focal_length_mm": 2.92, "sensor_size_mm": [6.17, 4.55],
          "smallest_feature_m": 0.002, "overlap": 0.6}
#: Scattered obstacle kinds: (kind, radius range m, height range m).
KINDS = (("pole", (0.2, 0.5), (6.0, 20.0)), ("power pole", (0.3, 0.4), (10.0, 16.0)),
         ("tree", (1.5, 5.0), (5.0, 16.0)), ("building", (4.0, 10.0), (10.0, 40.0)))
#: Tries to place one scattered obstacle before giving up on it.
PLACE_TRIES = 200


def _r(x: float, nd: int = 2) -> float:
    return round(float(x), nd)


def _pt(p, nd: int = 2) -> list[float]:
    return [_r(v, nd) for v in p]


def formation_offsets(rng: np.random.Generator, k: int, spacing_m: float) -> tuple[str, np.ndarray]:
    """(shape name, (k, 3) offsets in {F}, centroid 0): the first k points of a triangular
    lattice (leader forward) or a line abreast; every pair at least ``spacing_m`` apart."""
    if k == 2 or rng.random() < 0.3:
        x = (np.arange(k) - (k - 1) / 2) * spacing_m
        pts = np.column_stack([x, np.zeros(k), np.zeros(k)])
        shape = "line"
    else:
        rows = []
        r = 0
        while sum(len(x) for x in rows) < k:
            rows.append([((j - r / 2) * spacing_m, -r * spacing_m * math.sqrt(3) / 2) for j in range(r + 1)])
            r += 1
        flat = [p for row in rows[:-1] for p in row]
        last = rows[-1]
        need = k - len(flat)
        picks = sorted(rng.choice(len(last), size=need, replace=False)) if need < len(last) else range(len(last))
        flat += [last[i] for i in picks]
        pts = np.column_stack([np.array(flat), np.zeros(k)])
        shape = "triangle"
    pts[:, :2] -= pts[:, :2].mean(axis=0)
    return shape, pts


def _gap(rng: np.random.Generator, kind: str, r_f: float) -> float:
    """Edge-to-edge width (m) of a gap of ``kind`` (closed, narrow, wide) for a formation of radius r_F."""
    single = 2 * (UAV_RADIUS_M + IWP_CLEARANCE_M) + NARROW_SLACK_M
    iwp_max = 2 * (UAV_RADIUS_M + r_f)           # at or above this the formation passes whole (no IWP)
    if kind == "closed":
        return float(rng.uniform(*CLOSED_GAP_M))
    if kind == "narrow":
        return float(rng.uniform(single, max(single, iwp_max - 0.4)))
    return 2 * (UAV_RADIUS_M + PLANNER_MARGIN_M + r_f) + float(rng.uniform(*WIDE_SLACK_M))


def _pier_row(rng, origin_xy: np.ndarray, axis: np.ndarray, main_gap: float, r_f: float):
    """Piers along ``axis`` either side of a main gap centred on ``origin_xy``: [(centre, radius)]."""
    radius = float(rng.uniform(0.8, 2.5))
    piers = []
    for side in (-1.0, 1.0):
        edge = main_gap / 2                      # distance of the next pier's near edge from the gap centre
        for _ in range(int(rng.integers(1, 5))):
            r = radius * float(rng.uniform(0.85, 1.15))
            c = origin_xy + side * (edge + r) * axis
            piers.append((c, r))
            kind = rng.choice(["closed", "closed", "narrow", "wide"])
            edge += 2 * r + _gap(rng, str(kind), r_f)
    return piers


def _seg_dist(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + t * ab - p))


def _takeoffs(rng, start: np.ndarray, k: int) -> np.ndarray:
    """(k, 3) ground positions around the start (within the start zone), 2 r_Q + margin apart."""
    spacing = row_spacing_m(UAV_RADIUS_M)
    pts: list[np.ndarray] = []
    while len(pts) < k:
        ang = rng.uniform(0, 2 * math.pi)
        d = rng.uniform(3.0, START_ZONE_EXTRA_M - 2.0)
        p = start[:2] + d * np.array([math.cos(ang), math.sin(ang)])
        if all(np.linalg.norm(p - q) >= spacing for q in pts):
            pts.append(p)
    return np.column_stack([np.array(pts), np.zeros(k)])


@dataclasses.dataclass(frozen=True, slots=True)
class GeneratedMission:
    """A generated mission: its ``table`` (the TOML document, docs/mission-file.md) and what
    was drawn: the formation ``shape`` ("triangle" or "line"), the row's main ``gap``
    ("narrow", "wide" or "none": no row), whether take-off positions are given, and the
    start-target distance (m)."""

    table: dict[str, Any]
    shape: str
    gap: str
    takeoffs_given: bool
    length_m: float

    def describe(self) -> str:
        t = self.table
        n_s = len(t.get("inspection", {}).get("surface", []))
        return (f"{len(t['formation']['offsets'])} UAVs ({self.shape}), {len(t['obstacle'])} obstacles, "
                f"main gap {self.gap}, {n_s} surfaces, take-offs {'given' if self.takeoffs_given else 'default'}, "
                f"leg {self.length_m:g} m")


def random_mission(rng: np.random.Generator, n_uavs: int = 3, *, name: str = "random") -> GeneratedMission:
    """One mission for ``n_uavs`` UAVs, drawn from ``rng``; ``name`` is the site name and
    mission id. Raises ValueError for n_uavs outside 2..6."""
    if not MIN_UAVS <= n_uavs <= MAX_UAVS:
        raise ValueError(f"n_uavs must be in {MIN_UAVS}..{MAX_UAVS}, got {n_uavs}")
    r_q = UAV_RADIUS_M
    spacing = 2 * r_q + float(rng.uniform(*SPACING_MARGIN_M))
    shape, offsets = formation_offsets(rng, n_uavs, spacing)
    r_f = fm.formation_radius(offsets)
    align_spacing = 2 * r_q + float(rng.uniform(1.0, 2.0))
    transition = float(rng.uniform(5.0, 7.0))
    hold = 1.0
    # the row keeps the reconfiguration's whole span off both ends of the leg (iwp.py's hold
    # half-length with the single file, then one transition), and stays outside both zones
    file_half = align_spacing * (n_uavs - 1) / 2
    pier_r_max = 2.5 * 1.15
    span = transition + hold + pier_r_max + file_half + r_q + IWP_CLEARANCE_M + r_f + ROW_END_ROOM_M
    start_zone = r_f + START_ZONE_EXTRA_M
    target_zone = r_f + r_q + TARGET_ZONE_EXTRA_M
    row_min = max(span, start_zone + pier_r_max + 1.0)
    row_min_t = max(span, target_zone + pier_r_max + 1.0)
    length = float(rng.uniform(row_min + row_min_t + 2.0, row_min + row_min_t + 30.0))
    heading = float(rng.uniform(0, 2 * math.pi))
    fwd = np.array([math.cos(heading), math.sin(heading)])
    z_min = float(rng.uniform(5.0, 25.0))
    z_max = z_min + float(rng.uniform(4.0, 10.0))
    z_s, z_t = (float(rng.uniform(z_min + 0.5, z_max - 0.5)) for _ in range(2))
    margin = float(rng.uniform(*SITE_MARGIN_M)) + r_f
    s_xy, t_xy = np.zeros(2), length * fwd
    lo_xy = np.minimum(s_xy, t_xy) - margin
    s_xy, t_xy = s_xy - lo_xy, t_xy - lo_xy
    hi_xy = np.maximum(s_xy, t_xy) + margin
    z_top = max(z_max + float(rng.uniform(4.0, 10.0)), z_max + n_uavs * TRANSFER_LAYER_STEP_M + CEILING_ROOM_M)
    start, target = np.array([*s_xy, z_s]), np.array([*t_xy, z_t])

    def inside(c, r) -> bool:
        return bool(np.all(c - r >= 0.0) and np.all(c + r <= hi_xy))

    def zones_clear(c, r) -> bool:
        return (np.linalg.norm(c - s_xy) >= r + start_zone and np.linalg.norm(c - t_xy) >= r + target_zone)

    obstacles: list[dict[str, Any]] = []
    surfaces: list[dict[str, Any]] = []
    n_total = int(rng.integers(MIN_OBSTACLES, MAX_OBSTACLES + 1))
    gap_kind = "none"
    passage = None                               # (gap centre, row axis) of the main gap
    if rng.random() < 0.85:
        frac_lo, frac_hi = row_min / length, 1.0 - row_min_t / length
        at = float(rng.uniform(frac_lo, frac_hi)) * length
        skew = math.radians(float(rng.uniform(-20.0, 20.0)))
        across = np.array([fwd[1], -fwd[0]])
        axis = math.cos(skew) * across + math.sin(skew) * fwd
        gap_kind = "narrow" if rng.random() < 0.6 else "wide"
        main_gap = _gap(rng, gap_kind, r_f)
        centre = s_xy + at * fwd + float(rng.uniform(-1.0, 1.0)) * axis
        passage = (centre, axis)
        z_row = z_s + (z_t - z_s) * at / length
        height = max(z_max + float(rng.uniform(2.0, 8.0)), 1.0)
        piers = [(c, r) for c, r in _pier_row(rng, centre, axis, main_gap, r_f)
                 if inside(c, r) and zones_clear(c, r)]
        piers = sorted(piers, key=lambda p: float(np.linalg.norm(p[0] - centre)))[:max(n_total - 2, 2)]
        for i, (c, r) in enumerate(piers):
            obstacles.append({"name": f"pier {i + 1}", "kind": "pier", "center": _pt(c), "radius": _r(r),
                              "height": _r(height)})
        if rng.random() < 0.6:
            surfaces = _gap_surfaces(rng, piers, obstacles, centre, axis, fwd, z_row)
    want = max(n_total - len(obstacles), MIN_OBSTACLES - len(obstacles))
    for j in range(want):
        for _ in range(PLACE_TRIES):
            kind, (r0, r1), (h0, h1) = KINDS[int(rng.integers(len(KINDS)))]
            r, h = float(rng.uniform(r0, r1)), float(rng.uniform(h0, h1))
            c = rng.uniform([0.0, 0.0], hi_xy)
            if not (inside(c, r) and zones_clear(c, r)):
                continue
            if any(np.linalg.norm(c - np.array(o["center"])) < r + o["radius"] + OBSTACLE_GAP_M for o in obstacles):
                continue
            if passage is not None:
                pc, axis = passage
                keep = r + 2 * r_f + align_spacing * n_uavs + PASSAGE_KEEP_M
                # off the row's line (its gaps stay open) and off the approach to the main gap
                row_a, row_b = pc - 200.0 * axis, pc + 200.0 * axis
                if _seg_dist(row_a, row_b, c) < r + 2 * r_q + PASSAGE_KEEP_M or np.linalg.norm(c - pc) < keep:
                    continue
            obstacles.append({"name": f"{kind} {j + 1}", "kind": kind, "center": _pt(c), "radius": _r(r),
                              "height": _r(h)})
            break
    given_takeoffs = rng.random() < 0.5
    form: dict[str, Any] = {"offsets": [_pt(o, 3) for o in offsets], "uav_radius": r_q, "comm_range": 50.0,
                            "transfer_speed_mps": _r(rng.uniform(1.2, 2.0))}
    if given_takeoffs:
        form["takeoff"] = [_pt(p) for p in _takeoffs(rng, start, n_uavs)]
    shapes = [["shrink", "alignment", "rotation"], ["alignment"], ["alignment", "shrink"],
              ["shrink", "alignment"]][int(rng.integers(4))]
    doc: dict[str, Any] = {
        "site": {"name": name, "origin": [_r(rng.uniform(-60, 60), 6), _r(rng.uniform(-180, 180), 6),
                                          _r(rng.uniform(0, 400), 1)],
                 "bounds_min": [0.0, 0.0, 0.0], "bounds_max": [*_pt(hi_xy), _r(z_top)]},
        "mission": {"id": name, "start": _pt(start), "target": _pt(target), "altitude": [_r(z_min), _r(z_max)],
                    "ground_speed_mps": _r(rng.uniform(2.0, 4.0))},
        "obstacle": obstacles,
        "formation": form,
        "planner": {"algorithm": "theta-pso", "particles": int(rng.integers(40, 81)),
                    "waypoints": int(rng.integers(3, 7)), "iterations": int(rng.integers(60, 121)),
                    "seed": int(rng.integers(0, 2**31))},
        "reconfiguration": {"shapes": shapes, "transition_m": _r(transition), "hold_m": hold,
                            "alignment_spacing_m": _r(align_spacing), "clearance_m": IWP_CLEARANCE_M},
        "camera": dict(CAMERA),
    }
    if surfaces:
        doc["inspection"] = {"standoff": [1.0, _r(rng.uniform(4.5, 6.0))], "surface": surfaces}
    return GeneratedMission(doc, shape, gap_kind, given_takeoffs, _r(length, 1))


def _gap_surfaces(rng, piers, obstacles, centre, axis, fwd, z_row) -> list[dict[str, Any]]:
    """Faces of the two piers flanking the main gap: the side facing the gap (the file flies past
    it) and sometimes the face towards the approach, each the pier's bounding-square face."""
    out = []
    z0, z1 = max(z_row - SURFACE_HALF_HEIGHT_M, 0.5), z_row + SURFACE_HALF_HEIGHT_M
    side = [float((c - centre) @ axis) for c, _r_ in piers]
    flanks = [min((i for i in range(len(piers)) if sgn * side[i] > 0), key=lambda i: abs(side[i]), default=None)
              for sgn in (-1.0, 1.0)]
    for i in (f for f in flanks if f is not None):
        c, r = piers[i]
        faces = [("gap face", axis * math.copysign(1.0, -side[i]))]
        if rng.random() < 0.5:
            faces.append(("approach face", -fwd))
        for label, n in faces:
            t = np.array([-n[1], n[0]])
            mid = c + r * n
            a, b = np.round(mid - r * t, 2), np.round(mid + r * t, 2)
            # the normal of the rounded rectangle itself, so the file's polygon is exactly planar
            e = b - a
            n_rect = np.array([e[1], -e[0]]) / np.linalg.norm(e)
            n_rect *= math.copysign(1.0, float(n_rect @ n))
            poly = [[*_pt(a), _r(z0)], [*_pt(b), _r(z0)], [*_pt(b), _r(z1)], [*_pt(a), _r(z1)]]
            out.append({"name": f"{obstacles[i]['name']} {label}", "obstacle": obstacles[i]["name"],
                        "polygon": poly, "normal": [_r(n_rect[0], 6), _r(n_rect[1], 6), 0.0]})
    return out
