"""The separation guard (agent/guard.py): untouched outside its band, never toward a neighbour inside
it, and, flown by a vehicle model written here (a position loop with velocity feed-forward and
ArduCopter's acceleration limit), it keeps two members >= 2 r_Q apart whose references run head on
into each other, and members in single file behind a leader that stops dead. Without it, the same
models collide: the guard is what makes the difference."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from agent import guard

R_Q_M = 0.5
BAND_M = 2 * R_Q_M + guard.GUARD_MARGIN_M
coord = st.floats(-5.0, 5.0, allow_nan=False)
vec = st.tuples(coord, coord, coord).map(np.array)

#: The vehicle model: ArduCopter's position P gain (PSC_POSXY_P = 1 /s), WPNAV_ACCEL (2.5 m/s^2), the
#: agent's 20 Hz control tick, and a neighbour's state 0.1 s old (its latency plus one period at 25 Hz)
POS_P_PER_S = 1.0
ACCEL_MPS2 = 2.5
DT_S = 0.05
STATE_AGE_S = 0.1


@settings(max_examples=200)
@given(vec, vec, vec, vec)
def test_outside_the_band_the_command_is_untouched(pos, tgt, vel, other):
    # both still: the band is 2 r_Q + margin
    if np.linalg.norm(pos - other) < BAND_M:
        return
    g = guard.guard(pos, None, tgt, vel, [(2, other, None, 0.0)], R_Q_M)
    assert g.closest_uav is None
    np.testing.assert_array_equal(g.pos_enu_m, tgt)
    np.testing.assert_array_equal(g.vel_enu_mps, vel)


@settings(max_examples=200)
@given(vec, vec, vec, st.floats(0.05, BAND_M - 0.01), st.tuples(coord, coord, coord))
def test_inside_the_band_nothing_moves_toward_the_neighbour(pos, tgt, vel, d, direction):
    u = np.array(direction)
    if np.linalg.norm(u) < 1e-3:
        return
    n = u / np.linalg.norm(u)                      # from the neighbour to us
    other = pos - d * n
    g = guard.guard(pos, None, tgt, vel, [(2, other, None, 0.0)], R_Q_M)
    assert g.closest_uav == 2 and abs(g.closest_m - d) < 1e-9
    intrusion = BAND_M - d
    # the target and the velocity both lead away, by at least the push
    assert (g.pos_enu_m - pos) @ n >= intrusion - 1e-9
    assert g.vel_enu_mps @ n >= guard.PUSH_GAIN_PER_S * intrusion - 1e-9


def _fly(refs, guarded: bool, seconds: float, vel0=None) -> float:
    """Fly N model vehicles after their reference functions t -> (pos, vel), from velocities ``vel0``
    (default: the references'); the least pair distance."""
    n = len(refs)
    pos = np.array([refs[i](0.0)[0] for i in range(n)], float)
    vel = np.array(vel0 if vel0 is not None else [refs[i](0.0)[1] for i in range(n)], float)
    seen = [(pos.copy(), vel.copy())]                # the states the others hear, STATE_AGE_S old
    lag = int(round(STATE_AGE_S / DT_S))
    least = np.inf
    for k in range(int(seconds / DT_S)):
        t = k * DT_S
        old_pos, old_vel = seen[max(0, len(seen) - 1 - lag)]
        new_vel = vel.copy()
        for i in range(n):
            tgt, vff = refs[i](t)
            if guarded:
                near = [(j, guard.predicted(old_pos[j], old_vel[j], STATE_AGE_S), old_vel[j], STATE_AGE_S)
                        for j in range(n) if j != i]
                g = guard.guard(pos[i], vel[i], tgt, vff, near, R_Q_M)
                tgt, vff = g.pos_enu_m, g.vel_enu_mps
            want = vff + POS_P_PER_S * (np.asarray(tgt) - pos[i])
            dv = want - vel[i]
            dv_max = ACCEL_MPS2 * DT_S
            if np.linalg.norm(dv) > dv_max:
                dv *= dv_max / np.linalg.norm(dv)
            new_vel[i] = vel[i] + dv
        vel = new_vel
        pos = pos + vel * DT_S
        seen.append((pos.copy(), vel.copy()))
        least = min(least, min(np.linalg.norm(pos[i] - pos[j]) for i in range(n) for j in range(i + 1, n)))
    return least


def _line(start, velocity):
    s, v = np.asarray(start, float), np.asarray(velocity, float)
    return lambda t: (s + v * t, v)


def test_two_references_head_on_stay_apart_only_with_the_guard():
    # two references on one line toward each other at 1.5 m/s each, 0.2 m apart sideways: a plan error
    refs = [_line([-6.0, 0.0, 10.0], [1.5, 0.0, 0.0]), _line([6.0, 0.2, 10.0], [-1.5, 0.0, 0.0])]
    assert _fly(refs, guarded=False, seconds=8.0) < 2 * R_Q_M       # the fault is real
    assert _fly(refs, guarded=True, seconds=8.0) >= 2 * R_Q_M


def test_single_file_behind_a_leader_that_stops_dead():
    # three members 3 m apart at 3 m/s, the plan's single file; the leader's reference stops dead at
    # t = 0 (its vehicle brakes at WPNAV_ACCEL), the two behind keep to references that fly on: a
    # member presumed flying on for too long
    stop = lambda t: (np.array([0.0, 0.0, 10.0]), np.zeros(3))  # noqa: E731
    refs = [stop, _line([0.0, -3.0, 10.0], [0.0, 3.0, 0.0]), _line([0.0, -6.0, 10.0], [0.0, 3.0, 0.0])]
    refs_v0 = [np.array([0.0, 3.0, 0.0])] * 3
    assert _fly(refs, guarded=False, seconds=4.0, vel0=refs_v0) < 2 * R_Q_M
    assert _fly(refs, guarded=True, seconds=4.0, vel0=refs_v0) >= 2 * R_Q_M


def test_a_formation_that_keeps_its_shape_is_never_touched():
    # the viaduct's closest plan spacing (2.1 m, members converging into the file) at equal velocities
    refs = [_line([0.0, 0.0, 10.0], [0.0, 3.0, 0.0]), _line([2.1, 0.0, 10.0], [0.0, 3.0, 0.0])]
    for i in range(2):
        p, v = refs[i](0.0)
        j = 1 - i
        g = guard.guard(p, v, p, v, [(j, refs[j](0.0)[0], refs[j](0.0)[1], 0.1)], R_Q_M)
        assert g.closest_uav is None
    # bridge-ch6's fall into single file, as flown: two members 2.9 m apart closing at 0.95 m/s each
    a, b = np.array([0.0, 0.0, 10.0]), np.array([2.9, 0.0, 10.0])
    va, vb = np.array([0.95, 3.0, 0.0]), np.array([-0.95, 3.0, 0.0])
    assert guard.guard(a, va, a, va, [(2, b, vb, 0.1)], R_Q_M).closest_uav is None
    assert guard.guard(b, vb, b, vb, [(1, a, va, 0.1)], R_Q_M).closest_uav is None


@settings(max_examples=200)
@given(vec, vec, vec, vec, vec)
def test_whether_it_acts_does_not_depend_on_the_frame_the_pair_flies_in(pos, other, v_own, v_other, drift):
    # a formation flying at 3 m/s acts as one at rest: only the pair's relative velocity counts
    a = guard.guard(pos, v_own, pos, v_own, [(2, other, v_other, 0.1)], R_Q_M)
    b = guard.guard(pos, v_own + drift, pos, v_own + drift, [(2, other, v_other + drift, 0.1)], R_Q_M)
    assert a.closest_uav == b.closest_uav
