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
import math
import pathlib
from typing import Any

import numpy as np

from skynet import mission_limits
from skynet.config import ConfigError, build, read_toml
from skynet.formation import max_pair_distance, min_pair_distance
from skynet.frames import Origin, amsl_from_ellipsoid
from skynet.takeoff_layout import default_takeoffs

ALGORITHMS = ("theta-pso", "pso", "ga", "tlbo", "de")
SHAPES = ("shrink", "alignment", "rotation")

Vec3 = tuple[float, float, float]


class MissionError(ConfigError):
    """A bad mission file: ``.file``, ``.key`` and ``.problem`` say where and what.

    A ``ValueError`` (via :class:`skynet.config.ConfigError`)."""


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
        _check_planner(p, self.file)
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
    _validate(m)
    return m


# --- validation ---------------------------------------------------------------------------

def _err(m: Mission | str, key: str, problem: str) -> MissionError:
    return MissionError((m.file if isinstance(m, Mission) else m) or None, key, problem)


def _check_planner(p: PlannerSpec, file: str) -> None:
    if p.algorithm not in ALGORITHMS:
        raise _err(file, "planner.algorithm", f"unknown algorithm {p.algorithm!r} (one of {', '.join(ALGORITHMS)})")
    for key, val, lo in (("particles", p.particles, 4), ("waypoints", p.waypoints, 1),
                         ("iterations", p.iterations, 1), ("segments_per_leg", p.segments_per_leg, 1)):
        if val < lo:
            raise _err(file, f"planner.{key}", f"must be >= {lo}, got {val}")
    if p.margin_m < 0:
        raise _err(file, "planner.margin_m", "must be >= 0")
    if any(b < 0 for b in p.beta) or p.beta_r < 0:
        raise _err(file, "planner.beta", "weights must be >= 0")
    if not (0 < p.sample_spacing_m <= 0.5):
        raise _err(file, "planner.sample_spacing_m", "must be in (0, 0.5] m")


def _validate(m: Mission) -> None:
    for key, problem in mission_limits.violations(m):
        raise _err(m, key, problem)
    lo, hi = m.bounds
    if not np.all(lo < hi):
        raise _err(m, "site.bounds_max", f"must exceed bounds_min {tuple(lo)} on every axis")
    try:
        Origin.from_seq(m.site.origin)
    except ValueError as exc:
        raise _err(m, "site.origin", str(exc)) from None
    z_min, z_max = m.leg.altitude
    if not (0 <= z_min < z_max):
        raise _err(m, "mission.altitude", f"expected 0 <= z_min < z_max, got {m.leg.altitude}")
    if m.leg.ground_speed_mps <= 0:
        raise _err(m, "mission.ground_speed_mps", "must be > 0")
    if m.leg.accel_mps2 <= 0:
        raise _err(m, "mission.accel_mps2", "must be > 0")
    names = set()
    for i, o in enumerate(m.obstacles):
        if o.radius <= 0 or o.height <= 0:
            raise _err(m, f"obstacle[{i}]", f"{o.name!r}: radius and height must be > 0")
        if o.name in names:
            raise _err(m, f"obstacle[{i}].name", f"duplicate obstacle name {o.name!r}")
        names.add(o.name)
    f = m.formation
    r_q = f.uav_radius
    if len(f.offsets) < 1:
        raise _err(m, "formation.offsets", "needs at least one UAV")
    if r_q <= 0 or f.comm_range <= 0:
        raise _err(m, "formation", "uav_radius and comm_range must be > 0")
    off = m.offsets
    if min_pair_distance(off) < 2 * r_q:
        raise _err(m, "formation.offsets", f"impossible formation: two UAVs closer than 2 r_Q = {2 * r_q} m (6.1)")
    if max_pair_distance(off) > f.comm_range:
        raise _err(m, "formation.offsets", f"impossible formation: UAVs {max_pair_distance(off):.2f} m apart "
                   f"exceed comm_range {f.comm_range} m (6.1)")
    if f.uav_ids is not None and (len(f.uav_ids) != len(off) or len(set(f.uav_ids)) != len(off)
                                  or min(f.uav_ids) < 1):
        raise _err(m, "formation.uav_ids", f"expected {len(off)} distinct positive ids")
    if f.transfer_speed_mps <= 0:
        raise _err(m, "formation.transfer_speed_mps", "must be > 0")
    for key, p in (("mission.start", m.start), ("mission.target", m.target)):
        _check_point(m, key, p, r_q, altitude=True)
    if f.takeoff is None:
        m.takeoff  # noqa: B018 - the default layout must exist: raises MissionError naming formation.takeoff
    if f.takeoff is not None:
        if len(f.takeoff) != len(off):
            raise _err(m, "formation.takeoff", f"expected {len(off)} positions (one per UAV), got {len(f.takeoff)}")
        tk = m.takeoff
        for i, p in enumerate(tk):
            _check_point(m, f"formation.takeoff[{i}]", p, r_q, altitude=False)
        if min_pair_distance(tk) < 2 * r_q:
            raise _err(m, "formation.takeoff", f"two take-off positions closer than 2 r_Q = {2 * r_q} m")
    _check_planner(m.planner, m.file)
    if m.inspection is not None:
        d0, d1 = m.inspection.standoff
        if not (0 < d0 <= d1):
            raise _err(m, "inspection.standoff", f"expected 0 < d_min <= d_max, got {m.inspection.standoff}")
        for i, s in enumerate(m.inspection.surface):
            poly = np.array(s.polygon, float)
            n = np.array(s.normal, float)
            key = f"inspection.surface[{i}]"
            if len(poly) < 3:
                raise _err(m, key + ".polygon", "needs at least 3 vertices")
            if np.linalg.norm(n) < 1e-9:
                raise _err(m, key + ".normal", "must be a non-zero vector")
            n = n / np.linalg.norm(n)
            if np.max(np.abs((poly - poly[0]) @ n)) > 1e-3 * (1 + np.ptp(poly)):
                raise _err(m, key + ".normal", f"{s.name!r}: polygon is not planar or normal not perpendicular to it")
    if m.camera is not None:
        c = m.camera
        if min(c.resolution_px) <= 0 or c.focal_length_mm <= 0 or min(c.sensor_size_mm) <= 0 \
                or c.smallest_feature_m <= 0:
            raise _err(m, "camera", "resolution, focal length, sensor size and smallest feature must be > 0")
        if not (0 <= c.overlap < 1):
            raise _err(m, "camera.overlap", "must be in [0, 1)")
    r = m.reconfiguration
    bad = [s for s in r.shapes if s not in SHAPES]
    if bad:
        raise _err(m, "reconfiguration.shapes", f"unknown shape {bad[0]!r} (allowed: {', '.join(SHAPES)})")
    if r.transition_m <= 0 or r.hold_m < 0 or not (0 < r.shrink_min < 1) or r.clearance_m < 0:
        raise _err(m, "reconfiguration", "need transition_m > 0, hold_m >= 0, 0 < shrink_min < 1, clearance_m >= 0")


def _check_point(m: Mission, key: str, p: np.ndarray, r_q: float, *, altitude: bool) -> None:
    lo, hi = m.bounds
    if np.any(p < lo) or np.any(p > hi):
        raise _err(m, key, f"{tuple(float(x) for x in p)} is out of bounds {tuple(lo)}..{tuple(hi)}")
    for o in m.obstacles:
        d = math.hypot(p[0] - o.center[0], p[1] - o.center[1])
        if d < o.radius + r_q and p[2] < o.height + r_q:
            raise _err(m, key, f"{tuple(float(x) for x in p)} is inside obstacle {o.name!r} "
                       f"(within r_Q = {r_q} m of its cylinder)")
    if altitude and p[2] <= 0:
        raise _err(m, key, "altitude must be > 0")
