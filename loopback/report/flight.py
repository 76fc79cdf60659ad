"""A formation flight judged by the world: shape error, tracking error and lag (pure numpy).

Every function takes arrays on one time grid of T instants (UTC ns) for N
members and returns arrays; nothing here reads a file. The positions are
the vehicles' true ones (the simulation's truth, else the autopilots'
telemetry: see metrics.py), never what the code under test says about
itself.

* **Shared plan time** s(t): the median over the members of each one's
  own plan time (its keeper's ``s``, interpolated over wall time). The
  formation's planned shape at one instant is one rigid body at one plan
  time; the median is that of the formation as a whole, and with three or
  more members it does not follow one member's bookkeeping (a member whose
  ``s`` runs ahead or behind is the code under test, and taking each
  member's own ``s`` for its own offset would bend the reference towards
  that member's error).
* **Shape error** (per member): the planned offsets ΔT_n(s) (eq. 5.18, with
  the reconfigurations of :meth:`skynet.plan.Plan.offset`) fitted to the
  true positions by least squares over translation and yaw
  (:func:`skynet.formation.fit`, the inverse kinematics of section 4.3.3);
  the error is each member's residual |P_n - P_F - R_OF ΔT_n| (m). A
  formation that lags or turns as a whole has none; one member out of its
  slot has one.
* **Tracking error**: the members' true centroid against the plan's at the
  shared plan time, |mean_n P_n - mean_n (T_F*(s) + R_OF(s) ΔT_n(s))| (m).
* **Lag** (plan seconds, positive = behind the plan): the time elapsed
  since the first instant of FORMATION minus the plan time gained since,
  elapsed(t) - (s(t) - s(t_0)). Elapsed time is on the world's clock (the
  simulations' time when there is one), so a keeper that slows its
  reference shows here even when its vehicle tracks that reference.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from skynet import formation
from skynet.plan import Plan


@dataclasses.dataclass(frozen=True, slots=True)
class FlightMetrics:
    """The instants of FORMATION and the errors at each.

    ``t_ns`` (T,) grid instants when every member was in FORMATION with a
    position and a plan time (UTC ns); ``uav_ids`` the N members, in the
    column order of ``shape_m``; ``s`` (T,) the shared plan time (s);
    ``shape_m`` (T, N) each member's shape residual (m); ``tracking_m`` (T,)
    the centroid's distance from the planned one (m); ``lag_s`` (T,) the lag
    behind the plan (plan s, positive = behind).
    """

    t_ns: np.ndarray
    uav_ids: tuple[int, ...]
    s: np.ndarray
    shape_m: np.ndarray
    tracking_m: np.ndarray
    lag_s: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(len(self.t_ns))


def interp_on(grid_ns: np.ndarray, t_ns: np.ndarray, values: np.ndarray, max_gap_s: float) -> np.ndarray:
    """``values`` (K,) or (K, D) sampled at ``t_ns`` (K,), linearly
    interpolated onto ``grid_ns``; NaN outside [t_ns[0], t_ns[-1]] and inside
    a gap between two samples longer than ``max_gap_s``. ``t_ns`` ascending."""
    grid = np.asarray(grid_ns, float)
    t = np.asarray(t_ns, float)
    v = np.asarray(values, float)
    flat = v.reshape(len(t), -1)
    out = np.stack([np.interp(grid, t, flat[:, k], left=np.nan, right=np.nan) for k in range(flat.shape[1])],
                   axis=1)
    if len(t) > 1:
        j = np.clip(np.searchsorted(t, grid, side="right"), 1, len(t) - 1)
        gap = (t[j] - t[j - 1]) > max_gap_s * 1e9
        out[gap & (grid > t[0]) & (grid < t[-1])] = np.nan
    return out.reshape((len(grid),) + v.shape[1:])


def step_on(grid_ns: np.ndarray, t_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The value of the last event at or before each grid instant (events
    ``values`` (K,) bool at ``t_ns`` (K,), ascending); False before the first."""
    grid = np.asarray(grid_ns, np.int64)
    t = np.asarray(t_ns, np.int64)
    v = np.asarray(values, bool)
    if not len(v):
        return np.zeros(len(grid), bool)
    i = np.searchsorted(t, grid, side="right") - 1
    return (i >= 0) & v[np.clip(i, 0, len(v) - 1)]


def shared_plan_time(s_members: np.ndarray) -> np.ndarray:
    """(T,) median over the members of their plan times (T, N), s (see the module docstring)."""
    return np.median(np.asarray(s_members, float), axis=1)


def planned_formation(plan: Plan, uav_ids: tuple[int, ...], s: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plan at plan times ``s`` (T,): centroid T_F* (T, 3) ENU m, R_OF
    (T, 3, 3) (yaw-only) and the members' offsets ΔT_n(s) (T, N, 3) in {F}
    m. Interpolated as :meth:`Plan.centroid_reference` does (clamped to the
    plan's first and last sample)."""
    c = plan.centroid
    t = np.clip(np.asarray(s, float), c[0, 0], c[-1, 0])
    centroid = np.stack([np.interp(t, c[:, 0], c[:, k]) for k in (1, 2, 3)], axis=1)
    r_of = formation.yaw_rotation(np.interp(t, c[:, 0], c[:, 7]))
    offsets = np.stack([np.asarray(plan.offset(u, t), float).reshape(len(t), 3) for u in uav_ids], axis=1)
    return centroid, r_of, offsets


def shape_residuals(pos_enu_m: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(T, N) per member the residual (m) of the least-squares fit over
    translation and yaw of the ``offsets`` (T, N, 3) to the positions
    ``pos_enu_m`` (T, N, 3); every row must be finite."""
    p = np.asarray(pos_enu_m, float)
    r = np.asarray(offsets, float)
    out = np.zeros(p.shape[:2])
    for k in range(len(p)):
        f = formation.fit(p[k], r[k], yaw_only=True)
        out[k] = np.linalg.norm(p[k] - (f.pos_enu_m + r[k] @ f.r_of.T), axis=1)
    return out


def tracking_errors(pos_enu_m: np.ndarray, centroid_enu_m: np.ndarray, r_of: np.ndarray,
                    offsets: np.ndarray) -> np.ndarray:
    """(T,) the distance (m) of the members' true centroid (mean of
    ``pos_enu_m`` (T, N, 3)) from the planned members' centroid, T_F* (T, 3)
    + R_OF (T, 3, 3) · mean of the offsets (T, N, 3)."""
    planned = np.asarray(centroid_enu_m, float) + np.einsum("tij,tj->ti", r_of, np.mean(offsets, axis=1))
    return np.linalg.norm(np.mean(np.asarray(pos_enu_m, float), axis=1) - planned, axis=1)


def lag(elapsed_s: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(T,) elapsed time minus plan time gained, both from the first sample
    (s; positive = behind the plan)."""
    e = np.asarray(elapsed_s, float)
    s = np.asarray(s, float)
    return (e - e[0]) - (s - s[0]) if len(s) else np.zeros(0)


def evaluate(grid_ns: np.ndarray, pos_enu_m: np.ndarray, s_members: np.ndarray, in_formation: np.ndarray,
             clock_s: np.ndarray, plan: Plan, uav_ids: tuple[int, ...]) -> FlightMetrics:
    """The metrics of the grid instants at which every member is in
    FORMATION (``in_formation`` (T, N) bool) with a finite position
    (``pos_enu_m`` (T, N, 3), site ENU m) and plan time (``s_members`` (T, N),
    s). ``clock_s`` (T, N) is each member's world clock (s: its simulation's
    time, or wall time scaled to plan seconds); elapsed time is the median of
    the members' clocks since the first such instant."""
    pos = np.asarray(pos_enu_m, float)
    s_m = np.asarray(s_members, float)
    clock = np.asarray(clock_s, float)
    ok = (np.all(np.asarray(in_formation, bool), axis=1) & np.all(np.isfinite(pos), axis=(1, 2))
          & np.all(np.isfinite(s_m), axis=1) & np.all(np.isfinite(clock), axis=1))
    t, pos, s_m, clock = np.asarray(grid_ns)[ok], pos[ok], s_m[ok], clock[ok]
    s = shared_plan_time(s_m) if len(t) else np.zeros(0)
    if not len(t):
        return FlightMetrics(t, tuple(uav_ids), s, np.zeros((0, len(uav_ids))), np.zeros(0), np.zeros(0))
    centroid, r_of, offsets = planned_formation(plan, tuple(uav_ids), s)
    elapsed = np.median(clock - clock[0], axis=1)
    return FlightMetrics(t, tuple(uav_ids), s, shape_residuals(pos, offsets),
                         tracking_errors(pos, centroid, r_of, offsets), lag(elapsed, s))
