"""The MAVSDK backend's intention toward PX4 (agent/autopilot/mavsdk_backend/px4_offboard.py): when a
target (re-)enters OFFBOARD, and which modes PX4 shows are ours."""

from __future__ import annotations

from agent.autopilot.mavsdk_backend.px4_offboard import OFFBOARD_RETRY_S, Intent, OffboardIntent

HERE = (47.0, 8.0, 10.0)
#: 0.00002 deg of latitude is 2.2 m: farther than HOLD_RELEASE_M (1 m)
ELSEWHERE = (47.00002, 8.0, 10.0)


def test_takeoff_then_a_target_enters_offboard_once_per_retry_period():
    it = OffboardIntent()
    assert not it.should_enter(0.0, "AUTO.LOITER", True, HERE)          # nothing asked yet
    it.commanded(Intent.FLY)
    assert not it.on_mode("AUTO.TAKEOFF") and not it.on_mode("AUTO.LOITER")
    assert not it.should_enter(0.0, "AUTO.LOITER", False, HERE)         # disarmed: never
    assert it.should_enter(0.0, "AUTO.LOITER", True, HERE)
    assert not it.should_enter(0.5 * OFFBOARD_RETRY_S, "AUTO.LOITER", True, HERE)
    assert it.should_enter(OFFBOARD_RETRY_S, "AUTO.LOITER", True, HERE)
    assert not it.should_enter(5.0, "OFFBOARD", True, HERE)             # already there


def test_hold_stays_until_a_target_leaves_the_held_point():
    it = OffboardIntent()
    it.commanded(Intent.HOLD, HERE)
    assert not it.on_mode("AUTO.LOITER")
    assert not it.should_enter(0.0, "AUTO.LOITER", True, HERE)
    assert it.should_enter(0.0, "AUTO.LOITER", True, ELSEWHERE)


def test_a_mode_we_did_not_command_is_external_and_not_fought():
    it = OffboardIntent()
    it.commanded(Intent.FLY)
    assert it.on_mode("AUTO.RTL")                                        # a pilot's or a failsafe's
    assert it.intent is Intent.EXTERNAL
    assert not it.should_enter(0.0, "AUTO.RTL", True, ELSEWHERE)
    it.commanded(Intent.FLY)                                             # told to fly again
    assert it.should_enter(0.0, "AUTO.RTL", True, ELSEWHERE)


def test_our_land_and_rtl_are_ours_through_the_disarm():
    it = OffboardIntent()
    it.commanded(Intent.RTL)
    assert not any(it.on_mode(m) for m in ("AUTO.RTL", "AUTO.LAND", "AUTO.LOITER"))
    assert not it.should_enter(0.0, "AUTO.RTL", True, ELSEWHERE)
