"""The agent's flight policy (agent/policy), pure: phase ticks, failsafes and
command transitions on plain values, no processes."""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent import failsafe
from agent.config import AfterHold, AgentConfig, FailsafeConfig, FlightConfig
from agent.keeper import progress_at
from agent.phases import PhaseError
from agent.policy import INITCHECK_HZ, S_HISTORY_TICKS, FlightPolicy
from agent.steps import HoldCause, MemberView, OwnState, Picture
from skynet.messages import Phase
from skynet.plan import Plan, Trigger, UavPlan

IDS = (1, 2, 3)
DURATION_S = 20.0
SPEED_MPS = 1.0


def make_plan() -> Plan:
    """Three UAVs 4 m apart in y flying east at 1 m/s for 20 s, 10 m up; two photos for uav1."""
    t = np.linspace(0.0, DURATION_S, 41)
    uavs = []
    for k, uid in enumerate(IDS):
        y = 4.0 * k
        samples = np.column_stack([t, SPEED_MPS * t, np.full_like(t, y), np.full_like(t, 10.0),
                                   np.full_like(t, SPEED_MPS), np.zeros_like(t), np.zeros_like(t)])
        triggers = (Trigger(5.0, (5.0, y, 10.0), 0.3, 0.0, "deck", 5.0),
                    Trigger(12.0, (12.0, y, 10.0), 0.6, 0.0, "deck", 5.0)) if uid == 1 else ()
        uavs.append(UavPlan(uid, k, (0.0, y - 4.0, 0.0), samples, (-5.0, y, 0.0), np.zeros((0, 4)), triggers))
    centroid = np.column_stack([t, SPEED_MPS * t, np.full_like(t, 4.0), np.full_like(t, 10.0),
                                np.full_like(t, SPEED_MPS), np.zeros_like(t), np.zeros_like(t),
                                np.zeros_like(t), np.zeros_like(t)])
    return Plan("m", "site", (0.0, 0.0, 0.0), SPEED_MPS, "test", None, np.zeros((2, 3)), centroid, tuple(uavs),
                (), {}, np.zeros(0), 0, 0.0, 0, {"feasible": True}, {}, {},
                bounds_min=(-50.0, -50.0, -1.0), bounds_max=(100.0, 50.0, 60.0))


FS = FailsafeConfig(stale_s=1.0, hold_timeout_s=10.0, after_hold=AfterHold.CONTINUE, low_battery_pct=20.0)


def make_policy(uid: int = 1, **flight) -> FlightPolicy:
    cfg = AgentConfig(uav_id=uid, site="site", mission="m", members=IDS, failsafe=FS,
                      flight=dataclasses.replace(FlightConfig(), **flight))
    return FlightPolicy(cfg, make_plan())


def own(pos, *, t=0.0, alt=10.0, armed=True, mode="GUIDED", battery=80.0) -> OwnState:
    return OwnState(np.asarray(pos, float), t, alt, armed, mode, battery)


def member(pos, *, s=0.0, age=0.0, phase=Phase.FORMATION, c_i=0, at_slot=False) -> MemberView:
    return MemberView(np.asarray(pos, float), s, age, phase, c_i, at_slot)


def picture(now, views: dict[int, MemberView]) -> Picture:
    return Picture(fresh=views, last_seen_s={m: now - v.age_s for m, v in views.items()},
                   alive={m: True for m in views})


def others_flying(plan: Plan, now: float, s: float, **kw) -> Picture:
    return picture(now, {m: member(plan.reference(m, s)[0], s=s, **kw) for m in (2, 3)})


def transferring() -> FlightPolicy:
    """uav1's policy past its take-off, in the initialisation (its transfer planned)."""
    pol = make_policy()
    pol.begin_takeoff(0.0, 10.0)
    pol.tick(0.0, 0.05, own((-5, 0, 10)), picture(0.0, {}))
    assert pol.phase is Phase.INITIALISE
    return pol


def to_formation(pol: FlightPolicy, now: float = 0.0) -> None:
    pol.begin_takeoff(now, 10.0)
    pol.tick(now, 0.05, own((-5, 0, 10)), others_flying(pol.plan, now, 0.0, phase=Phase.TAKEOFF))
    assert pol.phase is Phase.INITIALISE
    pol.start_formation(now, "test")
    assert pol.phase is Phase.FORMATION


def test_takeoff_reaches_altitude_then_initialises():
    pol = make_policy()
    assert pol.progress_out() == -1.0            # before take-off: unknown, never adopted by the others
    step = pol.begin_takeoff(0.0, 12.0)
    assert [t.new for t in step.transitions] == [Phase.TAKEOFF]
    assert pol.tick(0.1, 0.05, own((-5, 0, 5), alt=5.0), picture(0.1, {})).transitions == []
    step = pol.tick(0.2, 0.05, own((-5, 0, 11.6), alt=11.6), picture(0.2, {}))
    assert [t.new for t in step.transitions] == [Phase.INITIALISE]


def test_refused_takeoff_falls_back_to_preflight_in_the_machine():
    pol = make_policy()
    pol.begin_takeoff(0.0, 10.0)
    step = pol.takeoff_refused(0.1)
    assert pol.phase is Phase.PREFLIGHT and step.transitions[0].old is Phase.TAKEOFF
    assert [t.new for t in pol.phases.history] == [Phase.TAKEOFF, Phase.PREFLIGHT]


def test_transfer_flies_its_route_then_starts_the_formation_when_all_are_at_their_slots():
    pol = transferring()
    route = pol.transfer.route(1)
    start = route[0]
    slot = route[-1]
    away = picture(0.1, {m: member(pol.transfer.route(m)[0], phase=Phase.INITIALISE, s=-1.0) for m in (2, 3)})
    step = pol.tick(0.1, 0.05, own(start, alt=start[2]), away)
    assert pol.c_i in (0, 1) and step.target is not None
    if pol.c_i == 1:
        assert np.linalg.norm(step.target.vel_enu_mps) <= pol.cfg.flight.transfer_speed_mps + 1e-9
    # at the slot, the others not yet: wait there
    step = pol.tick(0.2, 0.05, own(slot), away)
    assert pol.at_slot and pol.phase is Phase.INITIALISE
    np.testing.assert_allclose(step.target.pos_enu_m, slot)
    there = picture(0.3, {m: member(pol.transfer.route(m)[-1], phase=Phase.INITIALISE, at_slot=True, s=-1.0)
                          for m in (2, 3)})
    step = pol.tick(0.3, 0.05, own(slot), there)
    assert [t.new for t in step.transitions] == [Phase.FORMATION] and pol.s == 0.0


def test_formation_advances_fires_triggers_and_lands_at_the_end():
    pol = make_policy()
    to_formation(pol)
    now, fired = 0.0, []
    while pol.phase is Phase.FORMATION and now < 60.0:
        now += 0.05
        ref = pol.plan.reference(1, pol.s)[0]
        step = pol.tick(now, 0.05, own(ref, t=now), others_flying(pol.plan, now, pol.s))
        fired += step.triggers
        assert step.target is not None
    assert pol.phase is Phase.LAND and pol.s == pytest.approx(DURATION_S)
    assert fired == [1, 2]
    assert pol.tick(now, 0.05, own((20, 0, 10)), picture(now, {})).land
    pol.landing_sent = True
    step = pol.tick(now + 1, 0.05, own((20, 0, 0), armed=False), picture(now + 1, {}))
    assert not step.land and [t.new for t in step.transitions] == [Phase.DONE]


def test_a_stale_member_holds_then_the_formation_resumes_at_the_slowest_progress():
    pol = make_policy()
    to_formation(pol)
    pol.s = 8.0
    now = 10.0
    stale = picture(now, {2: member(pol.plan.reference(2, 8.0)[0], s=8.0),
                          3: member(pol.plan.reference(3, 7.0)[0], s=7.0, age=1.5)})
    stale.fresh.pop(3)                       # stale: not fresh, but its last-seen time is known
    step = pol.tick(now, 0.05, own(pol.plan.reference(1, 8.0)[0]), stale)
    assert pol.phase is Phase.HOLD and pol.hold_cause is HoldCause.FAILSAFE
    assert any("uav3 lost" in r for r in pol.failsafe_reasons)
    assert ("failsafe", {"action": "hold", "reasons": list(pol.failsafe_reasons)}) in step.events
    assert pol.lost_since_s == {3: now}
    back = others_flying(pol.plan, now + 1, 6.5)
    step = pol.tick(now + 1, 0.05, own(pol.plan.reference(1, 8.0)[0]), back)
    assert [t.new for t in step.transitions] == [Phase.FORMATION]
    assert pol.s <= 6.5 + 0.05 and pol.hold_cause is None and pol.lost_since_s == {}


def test_a_member_lost_for_good_is_dropped_and_the_others_fly_on():
    pol = make_policy()
    to_formation(pol)
    pol.lost_since_s = {3: 0.0}
    now = FS.hold_timeout_s + 1.0
    pic = picture(now, {2: member(pol.plan.reference(2, 0.0)[0])})
    step = pol.tick(now, 0.05, own(pol.plan.reference(1, 0.0)[0]), pic)
    assert pol.members == (1, 2) and pol.phase is Phase.FORMATION
    assert any(e[1].get("rule") == "neighbour_lost" for e in step.events)


def test_low_battery_lands_and_the_reason_stays_in_health():
    pol = make_policy()
    to_formation(pol)
    step = pol.tick(1.0, 0.05, own(pol.plan.reference(1, 0.0)[0], battery=10.0), others_flying(pol.plan, 1.0, 0.0))
    assert pol.phase is Phase.LAND and "battery" in pol.failsafe_reasons[0]
    assert [t.new for t in step.transitions] == [Phase.LAND]


def test_command_hold_resume_and_a_refused_transition_is_reported():
    pol = make_policy()
    to_formation(pol)
    step = pol.hold(1.0, np.array([1.0, 2.0, 3.0]), HoldCause.COMMAND, "hold command")
    assert pol.phase is Phase.HOLD and pol.hold_cause is HoldCause.COMMAND
    np.testing.assert_allclose(pol.hold_point, [1, 2, 3])
    step = pol.resume(2.0, "resume command")
    assert [t.new for t in step.transitions] == [Phase.FORMATION]
    pol.land(3.0, Phase.ABORT, "abort command", sent=True)
    step = pol.land(4.0, Phase.LAND, "land command", sent=True)
    assert pol.phase is Phase.ABORT and not step.transitions
    assert len(step.refused) == 1 and "abort to land" in str(step.refused[0])
    with pytest.raises(PhaseError, match="hold refused in phase abort"):
        pol.require(pol.phase is Phase.FORMATION, "hold")


def test_rejoin_holds_unknown_then_resumes_from_the_mesh():
    pol = make_policy()
    step = pol.rejoin(0.0, np.array([6.0, 0.0, 10.0]), 10.0)
    assert pol.phase is Phase.HOLD and pol.hold_cause is HoldCause.REJOIN and pol.progress_out() == -1.0
    assert step.transitions[0].old is Phase.PREFLIGHT
    # the companion-link failsafe braked the vehicle while the agent was dead
    assert pol.tick(0.5, 0.05, own((6, 0, 10), mode="BRAKE"), picture(0.5, {})).guided
    # nobody heard yet: keep holding at the hold point
    step = pol.tick(2.0, 0.05, own((6, 0, 10)), picture(2.0, {}))
    assert pol.phase is Phase.HOLD
    np.testing.assert_allclose(step.target.pos_enu_m, [6, 0, 10])
    step = pol.tick(3.0, 0.05, own((6, 0, 10)), others_flying(pol.plan, 3.0, 6.0, phase=Phase.HOLD))
    assert [t.new for t in step.transitions] == [Phase.FORMATION]
    assert pol.s == pytest.approx(6.0) and pol.next_trigger == 1 and pol.hold_cause is None


def test_staleness_has_one_rule():
    assert failsafe.is_stale(None, 5.0, 1.0) and failsafe.is_stale(3.9, 5.0, 1.0)
    assert not failsafe.is_stale(4.0, 5.0, 1.0)
    since = failsafe.update_lost_since({3: 1.0}, now_s=5.0, members=IDS, self_id=1, last_seen_s={2: 4.5, 3: 2.0},
                                       alive={2: True, 3: True}, stale_s=1.0)
    assert since == {3: 1.0}
    since = failsafe.update_lost_since({}, now_s=5.0, members=IDS, self_id=1, last_seen_s={2: 4.5, 3: 4.5},
                                       alive={2: False, 3: True}, stale_s=1.0)
    assert since == {2: 5.0}


def test_initialisation_checks_run_at_their_rate_and_the_target_at_every_tick():
    pol = transferring()
    route = pol.transfer.route(1)
    start = route[0]
    ahead = start + (route[1] - start) / np.linalg.norm(route[1] - start)   # 1 m along the route
    away = {m: member(pol.transfer.route(m)[0], phase=Phase.INITIALISE, s=-1.0) for m in (2, 3)}
    # uav2 holding 1 m ahead on uav1's route: uav1 holds (c_i = 0)
    blocked = {**away, 2: member(ahead, phase=Phase.INITIALISE, s=-1.0)}
    pol.tick(1.0, 0.05, own(start), picture(1.0, blocked))
    assert pol.c_i == 0
    # uav2 gone back: one control tick later (50 ms, within the 100 ms of INITCHECK_HZ) the decision
    # holds, while the target is still taken from this tick's position
    period = 1.0 / INITCHECK_HZ
    step = pol.tick(1.0 + period / 2, 0.05, own(start + [0.0, 0.0, 0.3]), picture(1.0 + period / 2, away))
    assert pol.c_i == 0
    np.testing.assert_allclose(step.target.pos_enu_m, pol.hold_point)
    # a period after the last decision: decided again, on the new picture
    pol.tick(1.0 + period, 0.05, own(start), picture(1.0 + period, away))
    fresh = transferring()
    fresh.tick(1.0, 0.05, own(start), picture(1.0, away))
    assert fresh.c_i == 1 and pol.c_i == 1


@settings(max_examples=300, deadline=None)
@given(steps=st.lists(st.tuples(st.floats(0.001, 0.2), st.floats(0.0, 0.5)), min_size=1, max_size=40),
       at=st.floats(-1.0, 10.0))
def test_progress_at_a_measurement_time_is_the_linear_interpolation_of_the_history(steps, at):
    ts = np.cumsum([d for d, _ in steps])
    ss = np.cumsum([v for _, v in steps])
    hist = collections.deque(zip(ts.tolist(), ss.tolist()), maxlen=S_HISTORY_TICKS)
    assert progress_at(hist, at) == pytest.approx(float(np.interp(at, ts, ss)), abs=1e-9)
