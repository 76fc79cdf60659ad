"""The check an agent runs on a plan it receives (skynet.plan.Plan.validate).

Pure: every number finite, timestamps increasing, uav ids unique and this
agent's present, and, against the :class:`SiteLimits` of the agent's own
config (``[site_limits]``), the plan's origin near the site origin and its
site bounds and every planned position inside the configured box. A refusal
is a :class:`PlanError` naming the field. Frames: a plan's positions are ENU
(m) about its own origin; the limits' box is ENU (m) about the limits' origin.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from skynet import frames

#: slack (m) when comparing a plan's bounds with the site limits: float noise of the frame shift
BOUNDS_SLACK_M = 0.01


class PlanError(ValueError):
    """A malformed or refused plan; ``field`` names what is wrong ("origin", "uavs[2].samples[14][3]")."""

    def __init__(self, field: str, problem: str) -> None:
        self.field, self.problem = field, problem
        super().__init__(f"plan {field}: {problem}")


@dataclasses.dataclass(frozen=True, slots=True)
class SiteLimits:
    """What an agent's config allows a plan (its ``[site_limits]`` table).

    ``origin`` is the site's ENU origin (WGS84 lat deg, lon deg, altitude m
    AMSL); a plan's origin may lie at most ``max_origin_offset_m`` (m, 3D)
    from it. ``bounds_min_enu_m`` / ``bounds_max_enu_m`` (ENU m about
    ``origin``) are the box the plan's site bounds and every planned position
    must stay inside. Unset fields check nothing."""

    origin: tuple[float, float, float] | None = None
    max_origin_offset_m: float = 50.0
    bounds_min_enu_m: tuple[float, float, float] | None = None
    bounds_max_enu_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.origin is not None:
            frames.Origin.from_seq(self.origin)   # a WGS84 point, or ValueError
        if not (math.isfinite(self.max_origin_offset_m) and self.max_origin_offset_m > 0):
            raise ValueError("max_origin_offset_m must be a positive number of metres")
        lo, hi = self.bounds_min_enu_m, self.bounds_max_enu_m
        if (lo is None) != (hi is None):
            raise ValueError("bounds_min_enu_m and bounds_max_enu_m go together")
        if lo is not None and self.origin is None:
            raise ValueError("bounds_min_enu_m/bounds_max_enu_m are about origin: set origin too")
        if lo is not None and not all(math.isfinite(a) and math.isfinite(b) and a < b for a, b in zip(lo, hi)):
            raise ValueError(f"bounds_min_enu_m {lo} must be finite and below bounds_max_enu_m {hi}")


def validate(plan, limits: SiteLimits | None = None, uav_id: int | None = None) -> None:
    """Raise PlanError (naming the field) unless every number of ``plan`` (a
    skynet.plan.Plan) is finite, the timestamps increase, ``uav_id`` has a
    trajectory, and the origin and every bound and position lie inside ``limits``."""
    arrays = [("origin", plan.origin), ("ground_speed_mps", plan.ground_speed_mps),
              ("uav_radius_m", plan.uav_radius_m), ("centroid.waypoints", plan.waypoints),
              ("centroid.samples", plan.centroid), ("site_bounds.min", plan.bounds_min),
              ("site_bounds.max", plan.bounds_max), ("altitude", plan.altitude)]
    for k, u in enumerate(plan.uavs):
        arrays += [(f"uavs[{k}].offset", u.offset), (f"uavs[{k}].samples", u.samples),
                   (f"uavs[{k}].takeoff", u.takeoff), (f"uavs[{k}].transfer", u.transfer)]
        arrays += [(f"uavs[{k}].triggers[{j}]", (t.t_s, *t.pos_enu_m, t.yaw_rad, t.pitch_rad, t.distance_m))
                   for j, t in enumerate(u.triggers)]
    for k, r in enumerate(plan.iwps):
        arrays += [(f"iwps[{k}].position", r.position), (f"iwps[{k}].t", r.t), (f"iwps[{k}].gap_m", r.gap_m)]
        arrays += [(f"iwps[{k}].offsets.{m}", v) for m, v in r.offsets.items()]
    for name, value in arrays:
        _finite(name, value)
    _increasing("centroid.samples", plan.centroid[:, 0], strict=True)
    for k, u in enumerate(plan.uavs):
        _increasing(f"uavs[{k}].samples", u.samples[:, 0], strict=True)
        _increasing(f"uavs[{k}].transfer", u.transfer[:, 0], strict=True)
    for k, r in enumerate(plan.iwps):
        _increasing(f"iwps[{k}].t", np.asarray(r.t, float), strict=False)
    if len(set(ids := plan.uav_ids)) != len(ids):
        raise PlanError("uavs", f"uav ids repeat: {ids}")
    if uav_id is not None and uav_id not in ids:
        raise PlanError("uavs", f"no trajectory for uav{uav_id} (the plan has {ids})")
    if limits is not None:
        _check_site(plan, limits)


def _check_site(plan, lim: SiteLimits) -> None:
    """The plan's origin near the site's, and its bounds and positions inside the box."""
    if lim.origin is None:
        return
    try:
        shift = frames.geodetic_to_enu(*plan.origin, frames.Origin.from_seq(lim.origin))
    except ValueError as exc:
        raise PlanError("origin", str(exc)) from None
    dist = float(np.linalg.norm(shift))
    if dist > lim.max_origin_offset_m:
        raise PlanError("origin", f"{list(plan.origin)} is {dist:.0f} m from the site origin "
                                  f"{list(lim.origin)} (allowed: {lim.max_origin_offset_m:g} m)")
    if lim.bounds_min_enu_m is not None and plan.bounds_min is None:
        raise PlanError("site_bounds", "missing, and this agent's site limits require them")
    if lim.bounds_min_enu_m is not None:
        _check_box(plan, lim, shift)


def _check_box(plan, lim: SiteLimits, shift: np.ndarray) -> None:
    # the plan's frame is the site's shifted by its origin's offset (a translation: the
    # rotation between two ENU frames this close is far below a centimetre over a site)
    lo = np.asarray(lim.bounds_min_enu_m, float) - shift - BOUNDS_SLACK_M
    hi = np.asarray(lim.bounds_max_enu_m, float) - shift + BOUNDS_SLACK_M
    for name, box in (("site_bounds.min", plan.bounds_min), ("site_bounds.max", plan.bounds_max)):
        if np.any(np.asarray(box) < lo) or np.any(np.asarray(box) > hi):
            raise PlanError(name, f"{list(box)} (site frame {list(np.asarray(box) + shift)}) exceeds "
                                  f"the site limits {list(lim.bounds_min_enu_m)}..{list(lim.bounds_max_enu_m)}")
    paths = [("centroid.samples", plan.centroid[:, 1:4])]
    for k, u in enumerate(plan.uavs):
        paths += [(f"uavs[{k}].samples", u.samples[:, 1:4]), (f"uavs[{k}].transfer", u.transfer[:, 1:4])]
        if u.takeoff is not None:
            paths.append((f"uavs[{k}].takeoff", np.asarray(u.takeoff, float)[None]))
    for name, xyz in paths:
        bad = np.flatnonzero(np.any((xyz < lo) | (xyz > hi), axis=1))
        if bad.size:
            raise PlanError(f"{name}[{bad[0]}]", f"position {list(xyz[bad[0]])} is outside the site limits")


def _finite(name: str, value) -> None:
    """PlanError naming the first non-finite number of ``value`` (None: nothing to check)."""
    if value is None:
        return
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError):
        raise PlanError(name, f"not numbers: {value!r}") from None
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        idx = "".join(f"[{i}]" for i in bad[0])
        raise PlanError(f"{name}{idx}", f"{a[tuple(bad[0])]} is not a finite number")


def _increasing(name: str, t: np.ndarray, *, strict: bool) -> None:
    """PlanError naming the first row (of ``name``) whose time ``t`` does not increase."""
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0 if strict else d < 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise PlanError(f"{name}[{i}]", f"time {t[i]} s does not come after {t[i - 1]} s")
