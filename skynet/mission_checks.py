"""The checks a mission must pass at load (docs/mission-file.md, "Mandatory keys"):
bounds of every number (skynet/mission_limits.py), then geometry: points
inside the site and outside obstacles, a possible formation (6.1), take-off
positions, planner settings, surfaces, camera, reconfiguration. Every
problem raises MissionError naming the key."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from skynet import mission_limits
from skynet.config import ConfigError
from skynet.formation import max_pair_distance, min_pair_distance, transfer_layer_step_m, transfer_top_m
from skynet.frames import Origin

if TYPE_CHECKING:
    from skynet.mission import Mission, PlannerSpec

ALGORITHMS = ("theta-pso", "pso", "ga", "tlbo", "de")
SHAPES = ("shrink", "alignment", "rotation")


class MissionError(ConfigError):
    """A bad mission file: ``.file``, ``.key`` and ``.problem`` say where and what.

    A ``ValueError`` (via :class:`skynet.config.ConfigError`)."""



def _err(m: "Mission | str", key: str, problem: str) -> MissionError:
    return MissionError((m if isinstance(m, str) else m.file) or None, key, problem)


def check_planner(p: "PlannerSpec", file: str) -> None:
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


def validate(m: "Mission") -> None:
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
    # the agents fly their transfers to the slots on stacked layers above the highest slot
    # (agent/initcheck/routes.py) and hold wherever their position leaves the bounds: a layer
    # above the ceiling would hold that UAV for good
    slots_z = m.start[2] + off[:, 2]
    top = transfer_top_m(float(slots_z.max()), float(m.takeoff[:, 2].max()), len(off), r_q)
    if top > hi[2]:
        raise _err(m, "site.bounds_max", f"the ceiling {hi[2]:g} m is below the agents' highest transfer layer "
                   f"({top:.2f} m: {len(off)} layers {transfer_layer_step_m(r_q):.2f} m apart above the "
                   f"highest slot): raise it or lower mission.start")
    if f.takeoff is not None:
        if len(f.takeoff) != len(off):
            raise _err(m, "formation.takeoff", f"expected {len(off)} positions (one per UAV), got {len(f.takeoff)}")
        tk = m.takeoff
        for i, p in enumerate(tk):
            _check_point(m, f"formation.takeoff[{i}]", p, r_q, altitude=False)
        if min_pair_distance(tk) < 2 * r_q:
            raise _err(m, "formation.takeoff", f"two take-off positions closer than 2 r_Q = {2 * r_q} m")
    check_planner(m.planner, m.file)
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


def _check_point(m: "Mission", key: str, p: np.ndarray, r_q: float, *, altitude: bool) -> None:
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
