"""The separation guard (pure): the last line of eq. 6.1, ||P_i - P_j|| >= 2 r_Q, on measured positions.

Formation keeping (agent/keeper) and the initialisation checks (agent/initcheck) keep the members
apart by construction: the plan's references are apart, and the members follow them. That fails
when a vehicle falls far behind its reference (a starved simulator or agent, wind, a slow vehicle)
while the member behind it keeps to its own, or when a neighbour stops where the others presumed it
flying on. The guard does not care why. Every tick, against every fresh neighbour's position
(extrapolated by its velocity over the state's age), it asks whether this vehicle could still stop
short of 2 r_Q + a margin at the speed the two are closing; if not, it

* takes out of the command every component that moves this vehicle toward that neighbour, in the
  position target and in the velocity feed-forward,
* and adds a push away, growing with the intrusion into the band (``push_gain_per_s`` times the
  intrusion, in m/s, and the intrusion itself in the position target), so the vehicle brakes at its
  acceleration limit and then opens the gap.

The band is a stopping distance: 2 r_Q + margin + v_c·t_react + v_c² / (2 a_pair), with v_c the
speed at which the two close (their relative velocity along the line between them) and a_pair the
pair's braking: twice a vehicle's while the neighbour is heard on time (it runs this guard too and
brakes its share), one vehicle's when its state is older than the reaction time (its agent may be
gone; its vehicle coasts, then stops by itself). Members of a formation that keep their shape do not
close on each other, so the band is then 2 r_Q + margin, inside the plan's spacing; members the plan
brings together (into a single file) close at what the plan allows, which stays outside the band.
Each member of a pair acts on its own (both see each other), so the pair opens symmetrically.

Positions ENU m, velocities ENU m/s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

import numpy as np

#: Beyond 2 r_Q the band always keeps (m): the GNSS/EKF position noise between two vehicles (~0.1 m)
#: and one state period of closing at 1 m/s at 25 Hz (0.04 m), rounded up to what a crew would call a
#: near miss between 1 m hulls
GUARD_MARGIN_M = 0.5
#: From a neighbour's state to this vehicle braking (s): its age on arrival (~0.1 s), one control tick
#: at 20 Hz (0.05 s) and the autopilot's jerk-limited ramp to full braking (a/j = 2.5/5 s, half of it)
REACTION_S = 0.4
#: The braking the band allows for (m/s^2): ArduCopter's WPNAV_ACCEL default, 2.5 m/s^2
BRAKE_MPS2 = 2.5
#: The push away per metre of intrusion into the band (m/s per m)
PUSH_GAIN_PER_S = 1.0
#: A neighbour's position is extrapolated by its velocity for at most this long (s): longer and its
#: vehicle has braked (GUID_TIMEOUT), so its last velocity says nothing any more
MAX_EXTRAPOLATION_S = 1.0


@dataclasses.dataclass(frozen=True, slots=True)
class Guarded:
    """The command after the guard, and the neighbour deepest inside its band (None: none)."""

    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray | None
    closest_uav: int | None
    closest_m: float


def predicted(pos_enu_m, vel_enu_mps, age_s: float) -> np.ndarray:
    """A neighbour's position now, from a state ``age_s`` old (its velocity, for at most MAX_EXTRAPOLATION_S)."""
    p = np.asarray(pos_enu_m, float)
    if vel_enu_mps is None:
        return p
    return p + np.asarray(vel_enu_mps, float) * min(max(age_s, 0.0), MAX_EXTRAPOLATION_S)


def band_m(r_q_m: float, closing_mps: float, braking_mps2: float, margin_m: float = GUARD_MARGIN_M) -> float:
    """How close (m) a neighbour closing at ``closing_mps`` may come before the guard acts: eq. 6.1
    plus the distance the pair covers while it reacts and sheds the closing speed at ``braking_mps2``."""
    v = max(closing_mps, 0.0)
    return 2.0 * r_q_m + margin_m + v * REACTION_S + v * v / (2.0 * braking_mps2)


def guard(pos_enu_m, vel_enu_mps, target_pos_enu_m, target_vel_enu_mps,
          neighbours: Iterable[tuple[int, np.ndarray, np.ndarray | None, float]], r_q_m: float,
          margin_m: float = GUARD_MARGIN_M, push_gain_per_s: float = PUSH_GAIN_PER_S) -> Guarded:
    """The command (position target, velocity feed-forward or None) with the guard applied against
    ``neighbours`` (uav id, predicted position, velocity or None, the state's age in s: infinite for
    a neighbour whose vehicle does not fly its agent's targets), from this vehicle's measured
    position and velocity (None: taken as still)."""
    pos = np.asarray(pos_enu_m, float)
    own_vel = np.zeros(3) if vel_enu_mps is None else np.asarray(vel_enu_mps, float)
    tgt = np.asarray(target_pos_enu_m, float).copy()
    vel = None if target_vel_enu_mps is None else np.asarray(target_vel_enu_mps, float).copy()
    closest_uav, closest_m, deepest = None, math.inf, 0.0
    for uid, p_j, v_j, age_s in neighbours:
        away = pos - np.asarray(p_j, float)
        d = float(np.linalg.norm(away))
        # coincident (d = 0): no direction to open along; push up, the one axis a formation never shares
        n = away / d if d > 1e-6 else np.array([0.0, 0.0, 1.0])
        v_rel = own_vel - (np.zeros(3) if v_j is None else np.asarray(v_j, float))
        # both brake while the neighbour's agent is heard (it runs this guard too), else only we do
        braking = BRAKE_MPS2 * (2.0 if age_s <= REACTION_S else 1.0)
        intrusion = band_m(r_q_m, -float(v_rel @ n), braking, margin_m) - d
        if intrusion <= 0.0:
            continue
        if intrusion > deepest:
            closest_uav, closest_m, deepest = uid, d, intrusion
        step = tgt - pos
        toward = float(step @ n)
        if toward < 0.0:
            step -= toward * n                   # no part of the position target toward the neighbour
        tgt = pos + step + intrusion * n
        if vel is not None:
            v_n = float(vel @ n)
            if v_n < 0.0:
                vel -= v_n * n                   # nor of the velocity feed-forward
            vel += push_gain_per_s * intrusion * n
    return Guarded(tgt, vel, closest_uav, closest_m)
