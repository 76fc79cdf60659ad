"""The mission file (TOML) -> a frozen :class:`Mission`; the contract is docs/mission-file.md.

``load_mission(path)`` reads and validates a mission; ``parse_mission(mapping,
file=...)`` does the same from an already-parsed table. Every problem is a
:class:`MissionError` naming the file, the dotted key and what is wrong:
missing or mistyped keys, unknown keys, a start or target outside the bounds
or inside an obstacle, and an impossible formation (members closer than
2 r_Q, or farther apart than the communication range, eq. 6.1).

Frames: local ENU of the site in metres, z up, origin at ``site.origin``
(WGS84 lat deg, lon deg, ellipsoidal alt m). Formation offsets are in the
formation frame of skynet/formation.py (x right, y forward, z up).
"""

from __future__ import annotations

import dataclasses
import enum

import pathlib
from typing import Any

import numpy as np

from skynet.config import ConfigError, build, read_toml
from skynet.frames import amsl_from_ellipsoid
from skynet.mission_checks import ALGORITHMS, SHAPES, MissionError, check_planner, validate
from skynet.takeoff_layout import default_takeoffs

__all__ = ["ALGORITHMS", "SHAPES", "MissionError", "Mission", "SiteSpec", "Leg", "Obstacle", "FormationSpec",
           "PlannerSpec", "Surface", "Inspection", "Camera", "ReconfigurationSpec", "AltitudeDatum",
           "load_mission", "parse_mission"]


Vec3 = tuple[float, float, float]


class AltitudeDatum(enum.Enum):
    """What an altitude is measured from."""

    AMSL = "amsl"              # mean sea level (the geoid): MAVLink's and SkyNet's wire datum
    ELLIPSOID = "ellipsoid"    # the WGS84 ellipsoid (what a GNSS receiver computes)


@dataclasses.dataclass(frozen=True, slots=True)
class SiteSpec:
    """``[site]``: name, WGS84 origin of the local ENU frame [lat deg, lon deg,
    alt m], ``origin_datum`` (what that altitude is measured from: "amsl", the
    default, or "ellipsoid"), ``geoid_separation_m`` (N, the geoid's height
    above the ellipsoid at the site, m; needed with an ellipsoidal origin, and
    given to the simulated vehicles' GNSS), and the bounds (ENU m). After
    loading, ``origin`` is always AMSL (the loader converts an ellipsoidal one)."""

    name: str
    origin: Vec3
    bounds_min: Vec3
    bounds_max: Vec3
    origin_datum: AltitudeDatum = AltitudeDatum.AMSL
    geoid_separation_m: float | None = None


@dataclasses.dataclass(frozen=True, slots=True)
class Leg:
    """``[mission]``: formation-centroid start/target (ENU m), the altitude band
    [z_min, z_max] of eq. 5.15 (m), the ground speed (m/s), plus optional
    ``id`` (default: the file's stem) and ``accel_mps2`` (speed ramp at both ends)."""

    start: Vec3
    target: Vec3
    altitude: tuple[float, float]
    ground_speed_mps: float
    id: str = ""
    accel_mps2: float = 1.0


@dataclasses.dataclass(frozen=True, slots=True)
class Obstacle:
    """``[[obstacle]]``: a vertical cylinder from the ground (section 5.2.3): centre
    (x, y) ENU m, radius m, height = top altitude z_k^max m. ``kind`` is free text
    (pier, pole, tree) for the renderer."""

    name: str
    center: tuple[float, float]
    radius: float
    height: float
    kind: str = ""


@dataclasses.dataclass(frozen=True, slots=True)
class FormationSpec:
    """``[formation]``: slot offsets ΔT_n in the formation frame (m, one row per
    UAV), UAV radius r_Q incl. propellers (m), communication range d_com (m).
    Optional: ``takeoff`` positions (ENU m, one per UAV, row i = UAV ``uav_ids[i]``),
    ``uav_ids`` (default 1..N), ``transfer_speed_mps`` for the initialisation."""

    offsets: tuple[Vec3, ...]
    uav_radius: float
    comm_range: float
    takeoff: tuple[Vec3, ...] | None = None
    uav_ids: tuple[int, ...] | None = None
    transfer_speed_mps: float = 1.5

    @property
    def ids(self) -> tuple[int, ...]:
        return self.uav_ids or tuple(range(1, len(self.offsets) + 1))


@dataclasses.dataclass(frozen=True, slots=True)
class PlannerSpec:
    """``[planner]``: optimiser and its budget. Optional tuning keys are documented
    in docs/mission-file.md (β weights of eq. 5.6/6.4, PSO gains, discretisation)."""

    algorithm: str
    particles: int
    waypoints: int
    iterations: int
    seed: int
    segments_per_leg: int = 10
    beta: tuple[float, float, float] = (1.0, 1.0e5, 1.0)
    margin_m: float = 0.5
    beta_r: float = 0.1
    inertia: tuple[float, float] = (0.9, 0.4)
    c1: float = 1.5
    c2: float = 1.5
    init_spread: float = 0.05
    sample_spacing_m: float = 0.25
    smoothing_m: float = 3.0


@dataclasses.dataclass(frozen=True, slots=True)
class Surface:
    """``[[inspection.surface]]``: a planar polygon to photograph (ENU m, >= 3
    vertices) with its outward unit ``normal``; ``obstacle`` names the structure
    it belongs to (optional)."""

    name: str
    polygon: tuple[Vec3, ...]
    normal: Vec3
    obstacle: str = ""


@dataclasses.dataclass(frozen=True, slots=True)
class Inspection:
    """``[inspection]``: stand-off band [d_min, d_max] (m) of eq. 6.2 and the surfaces."""

    standoff: tuple[float, float]
    surface: tuple[Surface, ...] = ()


@dataclasses.dataclass(frozen=True, slots=True)
class Camera:
    """``[camera]``: resolution (px), focal length and sensor size (mm), smallest
    feature s_f (m) and photo overlap o_p (fraction), eqs. 4.1-4.3."""

    resolution_px: tuple[int, int]
    focal_length_mm: float
    sensor_size_mm: tuple[float, float]
    smallest_feature_m: float
    overlap: float


@dataclasses.dataclass(frozen=True, slots=True)
class ReconfigurationSpec:
    """``[reconfiguration]``: allowed shapes in order of preference, transition length
    (t1->t2 and t3->t4, m of centroid path), hold margin around the passage (m),
    smallest shrink factor, alignment spacing (m, default 2 r_Q + 1), rotation angle
    (deg), clearance kept from passage obstacles (m), corridor for candidate IWPs
    (m from the straight start-target line; default 30 % of its length)."""

    shapes: tuple[str, ...] = SHAPES
    transition_m: float = 6.0
    hold_m: float = 1.0
    shrink_min: float = 0.5
    alignment_spacing_m: float | None = None
    rotation_deg: float = 90.0
    clearance_m: float = 0.3
    corridor_m: float | None = None


@dataclasses.dataclass(frozen=True, slots=True)
class _File:
    site: SiteSpec
    mission: Leg
    formation: FormationSpec
    planner: PlannerSpec
    obstacle: tuple[Obstacle, ...] = ()
    inspection: Inspection | None = None
    camera: Camera | None = None
    reconfiguration: ReconfigurationSpec = ReconfigurationSpec()


@dataclasses.dataclass(frozen=True, slots=True)
class Mission:
    """A validated mission (local ENU metres, z up; origin = ``site.origin``).

    Fields: ``id`` (``[mission] id`` or the file stem), ``file`` (path or ""),
    ``site`` (:class:`SiteSpec`), ``leg`` (the ``[mission]`` table: start/target of
    the formation centroid, altitude band, ground speed), ``obstacles``
    (cylinders), ``formation`` (slot offsets ΔT_n, r_Q, d_com, take-off
    positions), ``planner`` (optimiser settings), ``inspection`` and
    ``camera`` (None when absent), ``reconfiguration`` (IWP settings).
    Array helpers return fresh numpy arrays.
    """

    id: str
    file: str
    site: SiteSpec
    leg: Leg
    obstacles: tuple[Obstacle, ...]
    formation: FormationSpec
    planner: PlannerSpec
    inspection: Inspection | None
    camera: Camera | None
    reconfiguration: ReconfigurationSpec

    # numpy views -----------------------------------------------------------------------
    @property
    def start(self) -> np.ndarray:
        return np.array(self.leg.start, float)

    @property
    def target(self) -> np.ndarray:
        return np.array(self.leg.target, float)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.site.bounds_min, float), np.array(self.site.bounds_max, float)

    @property
    def offsets(self) -> np.ndarray:
        return np.array(self.formation.offsets, float)

    @property
    def takeoff(self) -> np.ndarray:
        """(N, 3) ENU m: ``[formation] takeoff``, or the default row behind the
        start (skynet/takeoff_layout.py) when the file gives none."""
        t = self.formation.takeoff
        if t is not None:
            return np.array(t, float)
        c, r, _h = self.obstacle_arrays()
        lo, hi = self.bounds
        layout = default_takeoffs(self.start, self.target, len(self.formation.offsets),
                                  self.formation.uav_radius, lo, hi, c, r)
        if layout is None:
            raise MissionError(self.file or None, "formation.takeoff",
                               "not given, and the default row behind the start does not fit inside the "
                               "bounds clear of the obstacles: give the take-off positions")
        return layout

    def obstacle_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centres (K, 2), radii (K,), heights (K,)) in m."""
        k = len(self.obstacles)
        c = np.array([o.center for o in self.obstacles], float).reshape(k, 2)
        return c, np.array([o.radius for o in self.obstacles], float), \
            np.array([o.height for o in self.obstacles], float)

    def replace_planner(self, **changes: Any) -> "Mission":
        """A copy with ``[planner]`` keys overridden (None values ignored), validated."""
        real = {k: v for k, v in changes.items() if v is not None}
        if not real:
            return self
        p = dataclasses.replace(self.planner, **real)
        check_planner(p, self.file)
        return dataclasses.replace(self, planner=p)


def load_mission(path: str | pathlib.Path) -> Mission:
    """Read and validate a mission TOML file; raises :class:`MissionError`."""
    try:
        data = read_toml(path)
    except ConfigError as exc:
        raise MissionError(exc.file, exc.key, exc.problem) from None
    return parse_mission(data, file=str(path), default_id=pathlib.Path(path).stem)


def parse_mission(data: dict[str, Any], *, file: str | None = None, default_id: str = "mission") -> Mission:
    """Validate an already-parsed mission table; raises :class:`MissionError`."""
    try:
        raw = build(_File, data, file=file)
    except MissionError:
        raise
    except ConfigError as exc:
        raise MissionError(exc.file, exc.key, exc.problem) from None
    site = raw.site
    if site.origin_datum is AltitudeDatum.ELLIPSOID:
        if site.geoid_separation_m is None:
            raise MissionError(file, "site.geoid_separation_m",
                               "an origin given above the ellipsoid needs the geoid separation N (m) "
                               "to convert it to the AMSL datum SkyNet flies on")
        lat, lon, alt = site.origin
        site = dataclasses.replace(site, origin=(lat, lon, float(amsl_from_ellipsoid(alt, site.geoid_separation_m))),
                                   origin_datum=AltitudeDatum.AMSL)
    m = Mission(id=raw.mission.id or default_id, file=file or "", site=site, leg=raw.mission,
                obstacles=raw.obstacle, formation=raw.formation, planner=raw.planner,
                inspection=raw.inspection, camera=raw.camera, reconfiguration=raw.reconfiguration)
    validate(m)
    return m
