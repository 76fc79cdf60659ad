"""Formation keeping: shared path progress and bounded error correction (pure).

Each agent flies its own reference T_n = T_F*(s) + ΔT_n (5.18), i.e. the
plan's P_n*(s) (6.8), at the path progress ``s`` (seconds of plan time).

**Shared progress, decentralised.** Every member publishes its own ``s`` in
UavState. Each tick a member advances its ``s`` at a rate in [0, 1] of plan
time per second, the product of two factors:

* its own lag: when its tracking error exceeds ``err_free_m`` the rate falls,
  reaching 0 at ``err_stop_m``, so a member that cannot keep up (wind, a slow
  vehicle) slows its own reference instead of running away from itself;
* consensus: before advancing, its ``s`` is capped at the slowest fresh
  member's ``s`` plus ``lead_max_s``, so no member gets ahead of the slowest
  by more than ``lead_max_s`` of plan time plus one tick. The cap leaves room
  for the state messages' latency (a member reading the others' ``s`` one
  tick late is not held back), and is tight enough that members in single
  file (an alignment IWP) stay on the same plan time: 0.15 s is 0.45 m at
  3 m/s. A member's ``s`` is taken as it is *now* (:func:`progress_now`):
  the value it last published, advanced by the time since at the shared
  rate. A member that went silent for half a second (its agent starved of
  CPU) flies on meanwhile, on its last target, and must not stop the
  others' reference dead under vehicles doing 3 m/s; one that really lags
  says so with fresh messages whose ``s`` grows slowly.

So when one UAV lags, its ``s`` lags, and the others slow down rather than
stretch the shape. There is no leader: each member runs the same rule on
the members it hears from, and a member whose state is stale (lost) drops
out of the minimum, so losing any one member does not stop the others (the
failsafe decides whether they hold first). A member that rejoins adopts the
slowest fresh ``s`` it hears (:func:`rejoin_progress`).

**Acceleration feed-forward.** GUIDED position+velocity targets carry no
acceleration (we send none: not every autopilot honours it), so a vehicle
lags its reference while the plan accelerates or brakes. The velocity fed
forward is therefore the plan's velocity ``vel_lead_s`` ahead, v(s + τ) ≈
v(s) + a·τ: the same as v(s) at constant speed, ahead of it while the
reference speeds up or slows down.

**Error correction.** The command sent to the autopilot is the reference
plus a bounded correction of the inertial error e_n (5.16): the position
target leads by ``k_pos·e_n`` and the velocity feed-forward adds ``k_vel·e_n``,
each clipped to a maximum length, so a large error never yields a violent
command. e_n^F (5.17) is reported in the formation frame fitted from the
members' measured positions (the inverse kinematics of 4.3.3).

Units: positions ENU m, velocities ENU m/s, ``s`` and times in seconds.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from skynet import formation


@dataclasses.dataclass(frozen=True, slots=True)
class KeeperParams:
    """Tuning of formation keeping (see module docstring)."""

    err_free_m: float = 1.0
    err_stop_m: float = 4.0
    lead_max_s: float = 0.15
    k_pos: float = 0.2
    k_vel: float = 0.0
    max_pos_corr_m: float = 1.5
    max_vel_corr_mps: float = 1.0
    rate_slew_per_s: float = 0.25   # how fast the progress rate may change (1/s)
    brake_slew_per_s: float = 0.6   # ... when braking to wait (HOLD, a member rejoining): 1.8 m/s² at 3 m/s
    vel_lead_s: float = 0.5         # velocity feed-forward taken this far ahead on the plan (s)

    def __post_init__(self) -> None:
        if not 0 <= self.err_free_m < self.err_stop_m:
            raise ValueError("need 0 <= err_free_m < err_stop_m")
        if self.lead_max_s <= 0:
            raise ValueError("lead_max_s must be positive")


@dataclasses.dataclass(frozen=True, slots=True)
class VelocityCommand:
    """What to send the autopilot: position and velocity targets (ENU)."""

    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    err_enu_m: np.ndarray
    rate: float


def progress_rate(err_m: float, p: KeeperParams) -> float:
    """This member's own rate of plan time per second, in [0, 1], from its
    tracking error (the lag factor)."""
    lag = 1.0 - (float(err_m) - p.err_free_m) / (p.err_stop_m - p.err_free_m)
    return min(max(lag, 0.0), 1.0)   # scalars: plain floats, no numpy call per tick


def advance(s_self: float, s_fresh_others, err_m: float, dt_s: float, duration_s: float,
            p: KeeperParams, rate_prev: float | None = None, wait: bool = False) -> tuple[float, float]:
    """Advance own progress by one tick; returns (new s, rate). Clamped to [0, duration].

    ``s`` is first capped at min(fresh others' s) + lead_max_s (consensus),
    then advanced by rate·dt. With ``rate_prev`` the rate changes by at most
    ``rate_slew_per_s``·dt: the reference then accelerates and brakes within
    what the autopilot can follow (at 3 m/s plan speed, 0.25/s is 0.75 m/s²,
    below ArduCopter's WPNAV_ACCEL), so a member slowing down for a lagging
    one never stops the reference dead under a vehicle still doing 3 m/s.
    ``wait`` brakes the reference to a stop, at ``brake_slew_per_s``: as hard
    as a vehicle that lost its agent stops (GUID_TIMEOUT, then WPNAV_ACCEL), so
    the members behind it do not close in on it."""
    others = [float(x) for x in s_fresh_others]
    if others:
        s_self = min(s_self, min(others) + p.lead_max_s)
    rate = 0.0 if wait else progress_rate(err_m, p)  # wait: a member is rejoining
    if rate_prev is not None:
        step = (p.brake_slew_per_s if wait else p.rate_slew_per_s) * dt_s
        rate = min(max(rate, rate_prev - step), rate_prev + step)
    return float(min(max(s_self + rate * dt_s, 0.0), duration_s)), rate


def progress_now(s_heard: float, age_s: float, rate: float) -> float:
    """A member's progress now (plan s), from the ``s_heard`` it published
    ``age_s`` (plan seconds) ago, presumed to advance at ``rate`` meanwhile.
    Bounded in time by the caller: only fresh members (failsafe stale_s) count."""
    return float(s_heard) + max(float(age_s), 0.0) * max(float(rate), 0.0)


def rejoin_progress(s_fresh_others, fallback_s: float = 0.0) -> float:
    """The progress a (re)joining member adopts: the slowest fresh member's."""
    others = [float(s) for s in s_fresh_others]
    return min(others) if others else fallback_s


def _clip_norm(v: np.ndarray, max_len: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= max_len or n == 0.0 else v * (max_len / n)


def correct(ref_pos_enu_m, ref_vel_enu_mps, pos_enu_m, rate: float, p: KeeperParams) -> VelocityCommand:
    """Bounded correction of the inertial error e_n = P_n,d - P_n (5.16).

    The reference velocity is scaled by the progress ``rate`` (the reference
    moves at that fraction of plan speed)."""
    ref = np.asarray(ref_pos_enu_m, float)
    err = formation.error_inertial(ref, np.asarray(pos_enu_m, float))
    pos_cmd = ref + _clip_norm(p.k_pos * err, p.max_pos_corr_m)
    vel_cmd = rate * np.asarray(ref_vel_enu_mps, float) + _clip_norm(p.k_vel * err, p.max_vel_corr_mps)
    return VelocityCommand(pos_cmd, vel_cmd, err, rate)


def formation_frame_error(err_enu_m, members_enu_m, offsets, yaw_hint_rad: float) -> np.ndarray:
    """e_n^F = R_FO e_n (5.17), with R_OF fitted from the members' measured
    positions (rows NaN for members not heard from)."""
    fit = formation.fit(members_enu_m, offsets, yaw_hint_rad=yaw_hint_rad)
    return formation.error_formation(err_enu_m, fit.r_of)


def progress_at(hist, t_s: float) -> float:
    """The progress s at time ``t_s`` from the (time, s) history, oldest first: linear between the
    entries around it, clamped to the first and the last (``np.interp``'s result). Searched from
    the newest, where a telemetry sample's time falls, in scalars: it runs at every tick."""
    newer = None
    for t, s in reversed(hist):
        if t <= t_s:
            if newer is None or t == t_s:
                return s
            t1, s1 = newer
            return s + (s1 - s) * (t_s - t) / (t1 - t)
        newer = (t, s)
    return hist[0][1]
