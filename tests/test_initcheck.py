"""Tests of agent.initcheck: geometry, the three checks, the decision rule, and kinematic transfers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, example, given, settings, strategies as st

from agent.initcheck import (  # noqa: I001
    _EPS, InitCheckError, InitParams, Reason, _remaining_routes, carrot_on_route, decide, decide_all, layered_routes,
    point_along, polyline_dist_matrix,
    precedence, precedence_is_acyclic, priority_order, remaining_route, route_length_m,
    seg_seg_dist, simulate,
)

P = InitParams(r_q_m=0.5, margin_m=0.5)
D = P.clearance_m
R = np.array


def straight(a, b):
    return [R([a[i], b[i]], dtype=float) for i in range(len(a))]


def bound_s(routes, speed, dt):
    """Liveness bound of the module docstring: sum L_i/v_i + N·dt (plus one step of slack)."""
    speed = np.broadcast_to(speed, (len(routes),))
    return sum(route_length_m(r) / v for r, v in zip(routes, speed)) + (len(routes) + 1) * dt


# ---------------------------------------------------------------- geometry

coord = st.floats(-10, 10, allow_nan=False)
pt = st.tuples(coord, coord, coord).map(np.array)


@settings(max_examples=150, deadline=None)
@given(pt, pt, pt, pt, st.booleans(), st.booleans())
def test_seg_seg_dist_matches_dense_sampling(p1, q1, p2, q2, point1, point2):
    if point1:
        q1 = p1
    if point2:
        q2 = p2
    d = float(seg_seg_dist(p1, q1, p2, q2))
    u = np.linspace(0, 1, 201)
    a = p1 + (q1 - p1) * u[:, None]
    b = p2 + (q2 - p2) * u[:, None]
    brute = np.linalg.norm(a[:, None] - b[None], axis=2).min()
    # brute force over samples can only overestimate, by at most half a sample step per segment
    slack = (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / 200
    # segments shorter than sqrt(_EPS) count as points: distances agree within that
    tol = 1e-9 + 2 * _EPS ** 0.5
    assert d <= brute + tol
    assert d >= brute - slack - tol


coord = st.floats(-50.0, 50.0, allow_nan=False).map(lambda x: round(x, 1))  # round: vertices repeat
point3 = st.tuples(coord, coord, coord)


@settings(max_examples=300, deadline=None)
@given(route=st.lists(point3, min_size=1, max_size=5), pos=point3, lead=st.floats(0.0, 80.0))
def test_the_scalar_carrot_is_the_numpy_remaining_routes_point(route, pos, lead):
    """carrot_on_route (the control loop's per-tick carrot) against point_along(remaining_route(...)):
    the same segment among near-ties, the same point, on routes with repeated vertices and
    zero-length legs too."""
    r, p = R(route, float), R(pos, float)
    want = point_along(remaining_route(r, p), lead)
    got = carrot_on_route(r, p, lead)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(routes=st.lists(st.lists(point3, min_size=1, max_size=5), min_size=1, max_size=4), data=st.data())
def test_every_uavs_remaining_route_at_once_is_each_ones_remaining_route(routes, data):
    rs = [R(r, float) for r in routes]
    pos = R([data.draw(point3) for _ in rs], float)
    done = np.array([data.draw(st.booleans()) for _ in rs])
    for i, got in enumerate(_remaining_routes(rs, pos, done)):
        want = rs[i][-1:] if done[i] else remaining_route(rs[i], pos[i])
        np.testing.assert_array_equal(got, want)


def test_polyline_distance_and_remaining_route():
    a = R([[0, 0, 0], [10, 0, 0], [10, 10, 0.]])
    b = R([[5, 3, 0.]])
    assert polyline_dist_matrix([a], [b])[0, 0] == pytest.approx(3.0)
    rem = remaining_route(a, R([10, 4, 0.]))
    np.testing.assert_allclose(rem, [[10, 4, 0], [10, 10, 0]])
    rem = remaining_route(a, R([3, 0, 0.]))
    np.testing.assert_allclose(rem, [[3, 0, 0], [10, 0, 0], [10, 10, 0]])


# ---------------------------------------------------------------- targeted cases

def test_crossing_one_waits_other_goes_then_first_goes():
    routes = straight(R([[0, 0, 10], [20, 0, 10.]]), R([[20, 20, 10], [0, 20, 10.]]))
    rank = priority_order(routes, 4.0)
    assert rank.tolist() == [0, 1]  # equal ΔT: id tie-break
    c, ds = decide_all(R([r[0] for r in routes]), routes, 4.0, [False, False], rank, P)
    assert c.tolist() == [1, 0]
    assert ds[1].reason is Reason.CROSSING and ds[1].blocking_uav == 0
    res = simulate(routes, 4.0, P, dt_s=0.1)
    assert res.completed and res.min_sep_m >= D - 1e-9
    start1 = int(np.argmax(res.c[:, 1]))
    assert start1 > 0 and res.c[:start1, 0].all()  # 1 holds while 0 flies, then goes
    assert res.arrived_t_s[1] > res.arrived_t_s[0]
    assert res.makespan_s <= bound_s(routes, 4.0, 0.1)


def test_shorter_remaining_time_gets_priority():
    # UAV 1's crossing route is shorter, so it goes first (Fig. 4.3)
    routes = straight(R([[0, 0, 10], [16, 4, 10.]]), R([[20, 20, 10], [4, 16, 10.]]))
    rank = priority_order(routes, 4.0)
    assert rank.tolist() == [1, 0]
    d0 = decide(0, R([r[0] for r in routes]), routes, 4.0, [False, False], rank, P)
    d1 = decide(1, R([r[0] for r in routes]), routes, 4.0, [False, False], rank, P)
    assert (d0.c, d0.reason, d0.blocking_uav) == (0, Reason.CROSSING, 1)
    assert (d1.c, d1.reason) == (1, Reason.CLEAR)
    assert d1.remaining_time_s < d0.remaining_time_s


def test_head_on_swap_straight_is_cyclic_but_safe_layered_completes():
    a, b = R([0, 0, 10.]), R([20, 0, 10.])
    routes = straight(R([a, b]), R([b, a]))
    assert not precedence_is_acyclic(precedence(routes, P))
    res = simulate(routes, 4.0, P, dt_s=0.1, t_max_s=20.0)
    assert not res.completed            # no path exists on these straight lines ...
    assert res.min_sep_m >= D - 1e-9    # ... and nobody flies into the other
    takeoff = R([[0, 0, 0], [20, 0, 0.]])
    slots = R([[20, 0, 10], [0, 0, 10.]])
    routes, h = layered_routes(takeoff, slots, P)
    assert abs(h[0] - h[1]) >= D and h.min() >= slots[:, 2].max() + D
    assert precedence_is_acyclic(precedence(routes, P))
    res = simulate(routes, 4.0, P, dt_s=0.1)
    assert res.completed and res.min_sep_m >= D - 1e-9
    assert res.makespan_s <= bound_s(routes, 4.0, 0.1)
    np.testing.assert_allclose(res.pos_enu_m[-1], slots, atol=1e-9)


def test_route_through_another_slot_deadlock_check_orders_them():
    # UAV 1's slot (10,0,10) lies on UAV 0's route; 1 is quicker but must let 0 pass
    routes = straight(R([[0, 0, 10], [10, 5, 10.]]), R([[20, 0, 10], [10, 0, 10.]]))
    prec = precedence(routes, P)
    assert prec[0, 1] and not prec[1, 0]
    rank = priority_order(routes, 4.0)
    assert rank.tolist() == [1, 0]  # 1 ranks higher (shorter ΔT) ...
    # ... but the deadlock check holds it and lets 0 go first
    pos = R([r[0] for r in routes])
    c, ds = decide_all(pos, routes, 4.0, [False, False], rank, P)
    assert c.tolist() == [1, 0]
    assert ds[1].reason is Reason.DEADLOCK and ds[1].blocking_uav == 0
    res = simulate(routes, 4.0, P, dt_s=0.1)
    assert res.completed and res.min_sep_m >= D - 1e-9
    # 1 only enters its slot once 0 is more than D past it
    i1 = int(np.argmax(np.isclose(res.t_s, res.arrived_t_s[1])))
    assert res.pos_enu_m[i1, 0, 0] >= 10 + D - 1e-9


def test_arrived_uav_on_my_route_is_a_deadlock_and_holder_is_a_conflict():
    routes = straight(R([[0, 0, 10], [10, 5, 10.]]), R([[20, 0, 10], [10, 0, 10.]]))
    pos = R([[0, 0, 10], [10, 0, 10.]])  # 1 already at its slot (wrong order)
    d0 = decide(0, pos, routes, 4.0, [False, False], R([0, 1]), P)
    assert (d0.c, d0.reason, d0.blocking_uav) == (0, Reason.DEADLOCK, 1)
    # 1 stopped (say by a hold) on 0's route, its slot off the route: the holder gets out
    # of the way first, although 0 ranks higher
    routes = straight(R([[0, 0, 10], [10, 5, 10.]]), R([[20, 0, 10], [10, 6, 10.]]))
    pos = R([[0, 0, 10], [10, 0.5, 10.]])
    c, ds = decide_all(pos, routes, 4.0, [False, False], R([0, 1]), P)
    assert (ds[0].c, ds[0].reason, ds[0].blocking_uav) == (0, Reason.CONFLICT, 1)
    assert ds[1].c == 1 and ds[1].reason is Reason.CLEAR
    res = simulate(routes, 4.0, P, dt_s=0.1)
    assert res.completed and res.min_sep_m >= D - 1e-9


def test_short_horizon_conflict_catches_an_inconsistent_picture():
    # pictures the rule never produces itself (a stale state, a UAV that ignored its c_j)
    routes = straight(R([[0, 0, 10], [5, 3, 10.]]), R([[20, 0, 10], [5, 20, 10.]]))
    # 1 reported holding right next to committed flyer 0's route: 0 holds
    pos = R([[4, 0, 10], [5, 1.0, 10.]])
    c, ds = decide_all(pos, routes, 4.0, [True, False], R([0, 1]), P)
    assert (c[0], ds[0].reason, ds[0].blocking_uav) == (0, Reason.CONFLICT, 1)
    # 1 holds (its route crosses 0's) further away, but its reported velocity takes it
    # across 0's next metres
    routes = straight(R([[0, 0, 10], [5, 4, 10.]]), R([[20, 0, 10], [5, -20, 10.]]))
    pos = R([[3.5, 0, 10], [5, 4, 10.]])
    vel = R([[0, 0, 0], [0, -20, 0.]])
    c_still, _ = decide_all(pos, routes, 4.0, [True, False], R([0, 1]), P)
    c_fast, ds = decide_all(pos, routes, 4.0, [True, False], R([0, 1]), P, vel_enu_mps=vel)
    assert c_still[0] == 1
    assert c_fast[0] == 0 and ds[0].reason is Reason.CONFLICT and ds[0].blocking_uav == 1


def test_inactive_member_is_an_obstacle_not_a_route():
    # lost UAV 1 hovers off 0's route, but its own (unflyable) route crosses 0's slot
    routes = straight(R([[0, 0, 10], [10, 5, 10.]]), R([[20, 0, 10], [20, -5, 10.]]))
    pos = R([r[0] for r in routes])
    c, ds = decide_all(pos, routes, 4.0, [False, False], R([1, 0]), P, active=R([True, False]))
    assert c.tolist() == [1, 0] and ds[1].reason is Reason.INACTIVE
    pos = R([[0, 0, 10], [8, 0.3, 10.]])  # now it hangs on 0's route
    c, ds = decide_all(pos, routes, 4.0, [False, False], R([1, 0]), P, active=R([True, False]))
    assert ds[0].reason is Reason.CONFLICT and ds[0].blocking_uav == 1


def test_bad_inputs_raise():
    routes = straight(R([[0, 0, 10], [5, 0, 10.]]), R([[1, 1, 10], [6, 1, 10.]]))
    with pytest.raises(InitCheckError):
        decide_all(R([[0, 0, 10.]]), routes, 4.0, [0, 0], [0, 1], P)
    with pytest.raises(InitCheckError):
        decide_all(R([r[0] for r in routes]), routes, 4.0, [0, 0], [0, 0], P)
    with pytest.raises(InitCheckError):
        layered_routes(R([[0, 0, 0], [0.5, 0, 0.]]), R([[5, 0, 10], [9, 0, 10.]]), P)


# ---------------------------------------------------------------- random transfers

def lattice_points(n, cells, spacing, jitter):
    """n points on distinct lattice cells, jittered by < spacing/2 - D/2: pairwise >= D by construction."""
    idx = np.array(np.unravel_index(np.arange(int(np.prod(cells))), cells), float).T
    return st.permutations(range(len(idx))).flatmap(
        lambda perm: st.lists(st.tuples(*(st.floats(-jitter, jitter) for _ in cells)),
                              min_size=n, max_size=n).map(
            lambda jit: idx[list(perm[:n])] * spacing + np.array(jit)))


@st.composite
def transfers(draw):
    """Take-offs on the ground of a 40 m site; a compact or spread formation of slots 5-20 m up."""
    n = draw(st.integers(3, 6))
    spacing = 2.0 * D
    jitter = 0.49 * (spacing - D)
    t2 = draw(lattice_points(n, (13, 13), spacing, jitter))
    takeoff = np.column_stack([t2, np.zeros(n)])
    cells = draw(st.sampled_from([(3, 3, 2), (4, 3, 3), (6, 6, 2), (13, 13, 1), (2, 2, 3)]))
    slots = draw(lattice_points(n, cells, spacing, jitter))
    offset = np.array([draw(st.floats(0, 40 - spacing * (c - 1))) for c in cells[:2]] +
                      [draw(st.floats(5, 10))])
    slots = slots + offset
    speed = np.array(draw(st.lists(st.floats(3.0, 8.0), min_size=n, max_size=n)))
    return takeoff, slots, speed


def assert_flyers_never_stop(res):
    """Once a UAV starts it flies on until it arrives (the rule is non-preemptive)."""
    for i in range(res.c.shape[1]):
        ci = res.c[:, i]
        if ci.any():
            first = int(np.argmax(ci))
            last = len(ci) - 1 - int(np.argmax(ci[::-1]))
            assert ci[first:last + 1].all(), f"UAV {i} stopped mid-route"
            assert res.t_s[last + 1] == pytest.approx(res.arrived_t_s[i])


def assert_pairwise_apart(x):
    d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(len(x)) * 1e9
    assert d.min() >= D


def flown_by_commands(routes, speed, c, dt_s, sub_steps):
    """The test's own kinematics, apart from agent.initcheck: each UAV flies its route (a polyline)
    at its constant speed during every step whose command c[k, i] is 1 and stands still otherwise,
    stopping at the route's end. Positions (T·sub_steps + 1, N, 3) sampled ``sub_steps`` times a step."""
    n = len(routes)
    cum = [np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(r, axis=0), axis=1))]) for r in routes]
    frac = np.arange(1, sub_steps + 1) / sub_steps
    # arc length flown: grows by v·dt·frac within a "go" step, clamped at the route's length
    go = np.repeat(np.asarray(c, float), sub_steps, axis=0) * np.tile(frac, len(c))[:, None]
    base = np.vstack([np.zeros((1, n)), np.cumsum(np.asarray(c, float), axis=0)[:-1]]) if len(c) else np.zeros((0, n))
    arc = (np.repeat(base, sub_steps, axis=0) + go) * np.asarray(speed)[None, :] * dt_s
    arc = np.vstack([np.zeros((1, n)), arc])
    out = np.empty(arc.shape + (3,))
    for i, r in enumerate(routes):
        s = np.minimum(arc[:, i], cum[i][-1])
        out[:, i] = np.column_stack([np.interp(s, cum[i], r[:, k]) for k in range(3)]) if len(r) > 1 else r[0]
    return out


def min_pairwise_m(x):
    """Smallest distance between two UAVs over samples x (T, N, 3)."""
    iu, ju = np.triu_indices(x.shape[1], 1)
    return float(np.linalg.norm(x[:, iu] - x[:, ju], axis=2).min())


STACKED_SLOTS_CASE = (  # found by hypothesis: slots stacked in z; an arrived UAV sat within
    # arrive_tol above its slot, on the lowest layer's route, when layers were only D apart
    R([[0, 33, 0], [12, 15, 0], [24, 24, 0], [3, 24, 0], [21, 9, 0], [24.66, 3, 0.]]),
    R([[0, 0, 5], [0, 6, 5], [0, 6, 8], [0, 3, 5], [0, 0, 8], [0, 3, 8.]]),
    np.full(6, 3.0))


@settings(max_examples=100, deadline=None)
@given(transfers())
@example(STACKED_SLOTS_CASE)
def test_random_layered_transfers_are_safe_and_live(case):
    takeoff, slots, speed = case
    assert_pairwise_apart(slots)
    routes, _ = layered_routes(takeoff, slots, P)
    prec = precedence(routes, P)
    assert precedence_is_acyclic(prec)
    dt = 0.25
    res = simulate(routes, speed, P, dt_s=dt)
    event(f"precedence edges: {'yes' if prec.any() else 'no'}")
    event(f"UAVs that had to wait: {int((res.c[0] == 0).sum())}")
    # (6.1) judged outside the module: fly the go/hold commands the checks gave on the routes
    # they planned with the test's own kinematics, and measure the separation of that flight
    sub = 100
    flown = flown_by_commands(routes, speed, res.c, dt, sub)
    # between samples two UAVs close in by at most (v_i + v_j)·dt/sub: the true minimum of the
    # continuous flight is at most half that below the sampled one
    slack_m = float(2 * np.max(speed)) * dt / sub / 2
    assert min_pairwise_m(flown) - slack_m >= 2 * P.r_q_m   # (6.1): 2 r_Q
    np.testing.assert_allclose(flown[-1], slots, atol=P.arrive_tol_m)  # the commands do deliver every UAV
    assert res.min_sep_m >= 2 * P.r_q_m              # the module's own figure agrees
    assert res.min_sep_m >= D - 1e-9                 # the rule keeps the margin too
    assert res.completed                             # every UAV reached its slot ...
    assert res.makespan_s <= bound_s(routes, speed, dt)  # ... within the bound
    unfinished = np.isinf(res.arrived_t_s[None, :]) | (res.t_s[:-1, None] < res.arrived_t_s[None, :])
    assert (res.c.sum(axis=1) >= 1).all()            # no step where everyone waits
    assert not (res.c.astype(bool) & ~unfinished).any()
    assert_flyers_never_stop(res)
    np.testing.assert_allclose(res.pos_enu_m[-1], slots, atol=P.arrive_tol_m)


@settings(max_examples=60, deadline=None)
@given(transfers(), st.data())
def test_random_straight_transfers_are_safe_and_live_when_acyclic(case, data):
    # arbitrary starts in the air, straight routes, any fixed rank: always safe and
    # non-preemptive; live whenever the precedence is acyclic
    _, slots, speed = case
    n = len(slots)
    starts = data.draw(lattice_points(n, (8, 8, 2), 2.0 * D, 0.49 * D)) + R([0, 0, 5.0])
    rank = np.array(data.draw(st.permutations(range(n))))
    routes = straight(starts, slots)
    dt = 0.25
    acyclic = precedence_is_acyclic(precedence(routes, P))
    event(f"precedence acyclic: {acyclic}")
    res = simulate(routes, speed, P, dt_s=dt, rank=rank)
    event(f"completed: {res.completed}")
    assert res.min_sep_m >= D - 1e-9
    assert_flyers_never_stop(res)
    if acyclic:
        assert res.completed and res.makespan_s <= bound_s(routes, speed, dt)


@settings(max_examples=60, deadline=None)
@given(transfers(), st.permutations(range(6)), st.integers(0, 40))
def test_decision_is_deterministic_and_symmetric_under_relabelling(case, perm6, steps):
    takeoff, slots, speed = case
    n = len(slots)
    perm = [p for p in perm6 if p < n]
    routes, _ = layered_routes(takeoff, slots, P)
    # a mid-transfer picture: run a few steps, then relabel everything
    res = simulate(routes, speed, P, dt_s=0.2, t_max_s=0.2 * steps)
    pos = res.pos_enu_m[-1]
    moving = res.c[-1].astype(bool) if len(res.c) else np.zeros(n, bool)
    rank = priority_order(routes, speed)
    c, ds = decide_all(pos, routes, speed, moving, rank, P)
    c2, ds2 = decide_all(pos, routes, speed, moving, rank, P)
    assert c.tolist() == c2.tolist() and ds == ds2
    rank_p = priority_order([routes[i] for i in perm], speed[perm])
    tied = len(set(np.round(route_length_m(r) / v, 9) for r, v in zip(routes, speed))) < n
    if not tied:  # ids only matter through the documented tie-break
        assert rank_p.tolist() == rank[perm].tolist()
    cp, dsp = decide_all(pos[perm], [routes[i] for i in perm], speed[perm], moving[perm],
                         rank[perm], P)
    assert cp.tolist() == c[perm].tolist()
    assert [d.reason for d in dsp] == [ds[i].reason for i in perm]
