"""Agent phase machine and failsafe rules (pure)."""

import pytest

from agent import failsafe, phases
from agent.config import AfterHold, FailsafeConfig
from skynet.messages import Phase

CFG = FailsafeConfig(stale_s=1.0, hold_timeout_s=10.0, after_hold=AfterHold.CONTINUE, low_battery_pct=20)
B = dict(bounds_min=(0, 0, 0), bounds_max=(100, 100, 40))


def ev(now, seen, alive=None, since=None, battery=80.0, pos=(50, 50, 10), cfg=CFG):
    return failsafe.evaluate(now_s=now, members=(1, 2, 3), self_id=1, last_seen_s=seen,
                             alive=alive or {2: True, 3: True}, lost_since_s=since or {}, battery_pct=battery,
                             pos_enu_m=pos, cfg=cfg, **B)


def test_all_fresh_is_nominal():
    assert ev(10.0, {2: 9.9, 3: 9.5}).action is failsafe.FailsafeAction.NONE


def test_stale_or_left_neighbour_holds_then_continues_or_lands():
    v = ev(10.0, {2: 9.9, 3: 8.0})
    assert v.action is failsafe.FailsafeAction.HOLD and v.lost == (3,)
    v = ev(10.0, {2: 9.9, 3: 9.9}, alive={2: True, 3: False})
    assert v.action is failsafe.FailsafeAction.HOLD and v.lost == (3,)
    v = ev(30.0, {2: 29.9}, since={3: 15.0})
    assert v.action is failsafe.FailsafeAction.NONE and v.dropped == (3,)
    land = FailsafeConfig(hold_timeout_s=10.0, after_hold=AfterHold.LAND)
    assert ev(30.0, {2: 29.9}, since={3: 15.0}, cfg=land).action is failsafe.FailsafeAction.LAND


def test_low_battery_lands_and_bounds_hold():
    assert ev(1.0, {2: 1.0, 3: 1.0}, battery=10.0).action is failsafe.FailsafeAction.LAND
    assert ev(1.0, {2: 1.0, 3: 1.0}, battery=-1.0).action is failsafe.FailsafeAction.NONE  # unknown
    assert ev(1.0, {2: 1.0, 3: 1.0}, pos=(50, 101, 10)).action is failsafe.FailsafeAction.HOLD


def test_phase_machine_hold_resume_and_refusals():
    m = phases.PhaseMachine()
    m.go(Phase.TAKEOFF, 0, "t")
    m.go(Phase.INITIALISE, 1, "i")
    m.go(Phase.FORMATION, 2, "f")
    m.go(Phase.HOLD, 3, "lost")
    assert m.resume(4, "back").new is Phase.FORMATION
    with pytest.raises(phases.PhaseError):
        m.go(Phase.TAKEOFF, 5, "nope")
    m.go(Phase.LAND, 6, "end")
    m.go(Phase.DONE, 7, "down")
    assert [t.new for t in m.history] == [Phase.TAKEOFF, Phase.INITIALISE, Phase.FORMATION, Phase.HOLD,
                                          Phase.FORMATION, Phase.LAND, Phase.DONE]
