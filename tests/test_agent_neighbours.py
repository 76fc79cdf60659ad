"""agent/neighbours: how long a silent member's progress is presumed, and the picture it gives.

The stopping kinematics are integrated numerically (not by the formula under test): the silent
member's vehicle coasts at the plan speed for GUID_TIMEOUT and stops; the member behind it runs on
its presumption for the horizon, then brakes its reference at the keeper's brake slew.
"""

from __future__ import annotations

import numpy as np
import pytest

from agent.keeper import KeeperParams
from agent.neighbours import HORIZON_MARGIN_M, UNKNOWN_PROGRESS_S, Neighbours, progress_horizon_s
from skynet import messages

R_Q_M = 0.5
SPACING_M = 3.0         # the single file's spacing (alignment_spacing_m of bridge-ch6)
SPEED_MPS = 3.0         # bridge-ch6's ground speed
COAST_S = 1.0           # GUID_TIMEOUT the agent sets (autopilot guided_timeout_s)
SLEW = KeeperParams().brake_slew_per_s


def closest_gap_m(horizon_s: float, spacing_m: float = SPACING_M, speed: float = SPEED_MPS,
                  coast_s: float = COAST_S, dt: float = 1e-3) -> float:
    """The smallest gap (m) between a member that went silent at t = 0 (its vehicle coasts, then
    stops) and the one behind it (runs ``horizon_s``, then brakes its rate 1 -> 0 at SLEW)."""
    lead, follow, rate, gap = spacing_m, 0.0, 1.0, spacing_m
    for t in np.arange(0.0, 20.0, dt):
        if t < coast_s:
            lead += speed * dt
        if t >= horizon_s:
            rate = max(0.0, rate - SLEW * dt)
        follow += speed * rate * dt
        gap = min(gap, lead - follow)
    return gap


def test_the_horizon_leaves_two_radii_and_the_margin():
    h = progress_horizon_s(SPACING_M, R_Q_M, SPEED_MPS, COAST_S, SLEW)
    assert 0.0 < h < COAST_S
    # the gap left is 2 r_Q + the margin, to the integration step (3 m/s x 1 ms = 3 mm)
    assert closest_gap_m(h) == pytest.approx(2 * R_Q_M + HORIZON_MARGIN_M, abs=0.01)


@pytest.mark.parametrize("time_scale", [1.0, 2.0])
def test_the_old_presumption_closes_below_two_radii(time_scale):
    """stale_s = 1 s of wall clock is time_scale s of plan time: the follower closes to below
    2 r_Q (0.5 m at 1x once both have stopped: 3 m + 3 m of coast - 3 m - 2.5 m of brake; 2x: it hits)."""
    assert closest_gap_m(1.0 * time_scale) < 2 * R_Q_M


def test_a_coast_too_short_for_any_presumption_gives_zero():
    """A vehicle that stops 0.2 s after its agent (0.6 m) leaves no room for the 2.5 m brake."""
    assert progress_horizon_s(SPACING_M, R_Q_M, SPEED_MPS, 0.2, SLEW) == 0.0


def state(uid: int, seq: int, progress_s: float) -> messages.UavState:
    return messages.UavState(sender=f"uav{uid}", seq=seq, t_ns=1_000_000_000 * seq, uav_id=uid,
                             pos_enu_m=(1.0, 2.0, 3.0), lat_deg=0.0, lon_deg=0.0, alt_amsl_m=10.0,
                             vel_enu_mps=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True,
                             battery_pct=90.0, battery_v=16.0, progress_s=progress_s)


def test_past_the_horizon_a_member_is_fresh_with_its_progress_unknown():
    nb = Neighbours("bridge", 1, clock=lambda: 0.0, wall_ns=lambda: 10**12)
    assert nb.on_state(state(2, 1, 12.5), now_s=100.0)
    within = nb.picture(100.2, stale_s=1.0, progress_horizon_s=0.3)
    assert within.fresh[2].progress_s == 12.5
    past = nb.picture(100.4, stale_s=1.0, progress_horizon_s=0.3)
    assert past.fresh[2].progress_s == UNKNOWN_PROGRESS_S      # the policy brakes and waits for it
    assert past.fresh[2].pos_enu_m == (1.0, 2.0, 3.0)          # still placed for the failsafe and checks
    assert 2 not in nb.picture(101.1, stale_s=1.0, progress_horizon_s=0.3).fresh   # stale: lost
    # heard again: counted again
    assert nb.on_state(state(2, 2, 13.0), now_s=100.5)
    assert nb.picture(100.6, stale_s=1.0, progress_horizon_s=0.3).fresh[2].progress_s == 13.0
