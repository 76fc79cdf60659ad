"""Formation keeping: shared progress (decentralised consensus) and bounded correction."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agent import keeper

P = keeper.KeeperParams()


def test_rate_is_one_when_on_track():
    assert keeper.progress_rate(0.1, P) == 1.0


def test_lagging_member_slows_itself_and_leaders_wait():
    # a member with a large tracking error slows its own reference
    assert keeper.progress_rate(P.err_stop_m, P) == 0.0
    assert 0 < keeper.progress_rate((P.err_free_m + P.err_stop_m) / 2, P) < 1
    # a member far ahead of the slowest is pulled back to within lead_max_s
    s, _ = keeper.advance(9.0, [5.0, 6.0], 0.0, 0.1, 100.0, P)
    assert s == pytest.approx(5.0 + P.lead_max_s + 0.1)


def test_three_members_one_lags_the_shape_does_not_stretch():
    """Simulate 3 members; member 2 is physically slow (its vehicle lags) for a
    while. The spread of progress stays within lead_max_s and nobody stops for good."""
    s = np.zeros(3)
    dt = 0.1
    lag = np.zeros(3)
    spread = []
    for k in range(600):
        t = k * dt
        lag[1] = 2.0 if 10 <= t < 25 else max(lag[1] - 0.2, 0.0)
        new = s.copy()
        for i in range(3):
            others = [s[j] for j in range(3) if j != i]
            new[i], _ = keeper.advance(s[i], others, lag[i], dt, 1e9, P, rate_prev=None)
        s = new
        spread.append(s.max() - s.min())
    assert max(spread) <= P.lead_max_s + dt + 1e-9
    assert s.min() > 40.0  # 60 s of flight, ~15 s slowed: progress went on


def test_lost_member_does_not_stop_the_others():
    # the others only see fresh members: a lost one is simply absent
    s, _ = keeper.advance(3.0, [], 0.0, 0.1, 100.0, P)
    assert s == pytest.approx(3.1)


@settings(max_examples=200)
@given(st.floats(0, 100), st.lists(st.floats(0, 100), max_size=5), st.floats(0, 10), st.floats(0, 1))
def test_progress_bounded(s, others, err, prev):
    s2, r = keeper.advance(s, others, err, 0.1, 1e9, P, rate_prev=prev)
    assert 0.0 <= r <= 1.0 and abs(r - prev) <= P.rate_slew_per_s * 0.1 + 1e-12
    assert s2 <= min([s, *[o + P.lead_max_s for o in others]]) + 0.1 + 1e-9


@settings(max_examples=200)
@given(st.lists(st.floats(-50, 50), min_size=3, max_size=3), st.lists(st.floats(-50, 50), min_size=3, max_size=3),
       st.floats(0, 1))
def test_correction_bounded(ref, pos, rate):
    cmd = keeper.correct(ref, [1.0, 0.0, 0.0], pos, rate, P)
    corr = cmd.pos_enu_m - np.asarray(ref)
    assert np.linalg.norm(corr) <= P.max_pos_corr_m + 1e-9
    assert np.linalg.norm(cmd.vel_enu_mps - rate * np.array([1.0, 0, 0])) <= P.max_vel_corr_mps + 1e-9
    np.testing.assert_allclose(cmd.err_enu_m, np.asarray(ref) - np.asarray(pos))  # (5.16)


def test_correction_points_at_the_reference():
    cmd = keeper.correct([10.0, 0, 5], [0, 0, 0], [9.0, 0, 5], 1.0, P)
    assert cmd.pos_enu_m[0] > 10.0 and cmd.vel_enu_mps[0] >= 0


def test_formation_frame_error_rotates_with_the_fitted_shape():
    offsets = np.array([[0.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [2.0, -1.0, 0.0]])
    # formation heading east (yaw 0): forward y_F is east, so an error to the east is "forward"
    from skynet import formation

    members = formation.positions([5.0, 5.0, 10.0], formation.yaw_rotation(0.0), offsets)
    ef = keeper.formation_frame_error(np.array([1.0, 0.0, 0.0]), members, offsets, yaw_hint_rad=0.0)
    np.testing.assert_allclose(ef, [0.0, 1.0, 0.0], atol=1e-9)
    members[2] = np.nan  # one member missing: still fitted
    ef = keeper.formation_frame_error(np.array([1.0, 0.0, 0.0]), members, offsets, yaw_hint_rad=0.0)
    np.testing.assert_allclose(ef, [0.0, 1.0, 0.0], atol=1e-9)


def test_rejoin_adopts_slowest():
    assert keeper.rejoin_progress([12.0, 10.5]) == 10.5
    assert keeper.rejoin_progress([], 3.0) == 3.0


def test_rate_slews_smoothly():
    # a sudden reason to stop only lowers the rate by rate_slew_per_s per second
    _s, r = keeper.advance(5.0, [5.0], P.err_stop_m, 0.1, 100.0, P, rate_prev=1.0)
    assert r == pytest.approx(1.0 - P.rate_slew_per_s * 0.1)
    _s, r = keeper.advance(5.0, [5.0], 0.0, 0.1, 100.0, P, rate_prev=0.0)
    assert r == pytest.approx(P.rate_slew_per_s * 0.1)


def test_a_member_silent_for_a_moment_does_not_stop_the_reference():
    # uav2 last heard 0.5 s ago at s = 9.8 (its agent stalled; its vehicle flies on): at the
    # shared rate 1 it is at 10.3 now, so a member at 10.06 is not ahead of it
    heard, age, own = 9.8, 0.5, 10.06
    now = keeper.progress_now(heard, age, 1.0)
    assert now == pytest.approx(10.3)
    s, _ = keeper.advance(own, [now], 0.0, 0.05, 100.0, P, rate_prev=1.0)
    assert s == pytest.approx(own + 0.05)
    # without the age the reference would have been held at 9.8 + lead_max_s
    s_frozen, _ = keeper.advance(own, [heard], 0.0, 0.05, 100.0, P, rate_prev=1.0)
    assert s_frozen < own
    # a member that really lags publishes fresh, slowly growing s: the cap holds
    s_lag, _ = keeper.advance(own, [keeper.progress_now(8.0, 0.05, 1.0)], 0.0, 0.05, 100.0, P, rate_prev=1.0)
    assert s_lag <= 8.05 + P.lead_max_s + 0.05 + 1e-9
    assert keeper.progress_now(5.0, -1.0, 1.0) == 5.0 and keeper.progress_now(5.0, 1.0, 0.0) == 5.0
