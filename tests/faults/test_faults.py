"""Issue 7's fault-injection suite: each fault in a running loopback mission.

Every test flies bridge-ch6 at speed-up 2 with real processes (gateway, RCU,
3 `skynet sitl`, 3 agents) and injects one fault; the fixture ``fault``
asserts no collision, separation >= 2 r_Q and every captured photo stored
exactly once; each test then asserts that its fault happened and its
fault's own expectation. Latencies and recovery times are the machine's:
bench/faults.py reports them, no test bounds them.
"""

from __future__ import annotations

import pytest

from agent.config import AutopilotConfig
from agent.keeper import KeeperParams
from sitl.control.position import PositionGains
from sitl.copter_params import DEFAULT_PARAMS, PSC_JERK_XY_MPS3, wpnav_mps
from skynet.mission import load_mission

from agent.config import FailsafeConfig

from .scenarios import CLOCK_STEP_S, ENOSPC_TEXT, MISSION
from .unit import read_policy

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

#: GUID_TIMEOUT the agent sets at start (s of sim time): its last velocity feed-forward lives this long
GUID_TIMEOUT_S = AutopilotConfig().guided_timeout_s
#: The stop after GUID_TIMEOUT: GUIDED's position shaper at WPNAV_ACCEL (2.5 m/s^2) and PSC_JERK_XY
#: (5 m/s^3). ArduCopter's BRAKE (the companion-link failsafe) stops harder (0.9 g tan ANGLE_MAX =
#: 5.1 m/s^2), so the GUIDED stop bounds whichever of the two stops the vehicle.
STOP_ACCEL_MPS2 = wpnav_mps(DEFAULT_PARAMS, "WPNAV_ACCEL")
STOP_JERK_MPS3 = PSC_JERK_XY_MPS3


def stop_distance_m(v_mps: float) -> float:
    """A jerk-limited stop from ``v_mps``: at most v for the a/j the deceleration needs to build
    up, then v^2 / 2a at the full deceleration."""
    return v_mps * STOP_ACCEL_MPS2 / STOP_JERK_MPS3 + v_mps ** 2 / (2 * STOP_ACCEL_MPS2)


def stop_time_s(v_mps: float) -> float:
    """The stop's duration (sim s): the build-up a/j, then v/a at full deceleration."""
    return STOP_ACCEL_MPS2 / STOP_JERK_MPS3 + v_mps / STOP_ACCEL_MPS2


async def test_gateway_killed_and_restarted(fault, tmp_path):
    res = await fault("gateway", tmp_path)
    assert res.facts["held_during_outage"] == [], "the peers fly on without the router"
    assert res.facts["queue_peak"] > 0, "photos queue while the RCU is unreachable"  # the fault happened
    assert res.recovered_after_s is not None
    for uid, ph in res.phases.items():
        assert "hold" not in ph, (uid, ph)


async def test_rcu_killed_mid_intake_and_restarted(fault, tmp_path):
    res = await fault("rcu", tmp_path)
    f = res.facts
    # mid-intake: the RCU had stored a photo, and an agent's queue on disk held at least one
    # photo not yet acknowledged when the SIGKILL went out
    assert f["stored_at_kill"] >= 1, f
    assert sum(f["queue_at_kill"].values()) > 0, f
    assert f["queued_at_kill_ids"] or f["acked_in_flight_at_kill"], f
    # after the restart every photo is delivered, those in flight at the kill too
    assert f["queued_at_kill_missing"] == [], f
    assert res.lost == 0 and res.stored == res.captured, (res.stored, res.captured)
    for uid, n in f["status_photos"].items():
        assert n["acked"] == n["captured"], (uid, n)  # photos_received == photos_captured per agent
    v = f["verify"]
    assert not v["missing"] and not v["corrupt"] and not v["orphans"], v
    assert v["photos"] == v["files"] == res.captured


async def test_partition_of_one_uav(fault, tmp_path):
    res = await fault("partition", tmp_path)
    assert res.detected_after_s is not None  # uav1 and uav2 held (neighbour-lost policy)
    assert res.facts["frozen_progress"], "HOLD freezes the formation's progress"
    assert "hold" in res.phases[3], f"the partitioned uav3 holds: {res.phases[3]}"
    for uid in (1, 2, 3):
        assert res.phases[uid][-1] == "done" and "formation" in res.phases[uid][res.phases[uid].index("hold"):], \
            (uid, res.phases[uid])


async def test_agent_killed_and_restarted_by_unit_policy(fault, tmp_path):
    res = await fault("agent", tmp_path)
    f = res.facts
    unit = read_policy()
    # the fault: SIGKILL, an unclean signal, which the shipped unit's Restart=on-failure restarts
    assert f["exit_status"] == -9 and f["exit_class"] == "signal", f
    assert unit.restart == "on-failure" and unit.restarts(f["exit_status"]) and f["restarted_by_policy"], f
    # the delay applied is the unit's RestartSec (2 s): never less; what the loaded machine adds
    # on top is reported (restart_delay_s), not bounded
    assert f["unit"]["restart_sec_s"] == unit.restart_sec_s
    assert f["restart_delay_s"] >= unit.restart_sec_s, f
    assert f["agent_mcaps"] >= 2  # the restarted agent opened its own log
    # the vehicle while its agent was dead (the SITL's truth, sim time): it was flying at the
    # kill; it coasts on its last velocity feed-forward for GUID_TIMEOUT (1 s), then stops
    v = f["speed_at_kill_mps"]
    assert v > 1.0, f  # flying: the formation's transfer speed is 2 m/s and its path speed more
    # its target was ahead of it by the agent's formation error plus the keeper's correction
    # (k_pos * err, at most max_pos_corr_m): the moving goal that the feed-forward advances
    kp = KeeperParams()
    lead_m = f["err_m_at_kill"] + min(kp.k_pos * f["err_m_at_kill"], kp.max_pos_corr_m)
    # while coasting the vehicle speeds up to the feed-forward (the plan's speed, if it was still
    # accelerating at the kill) and closes that lead, its position loop (PSC_POSXY_P) adding up to
    # P * lead: the stop starts from that speed, not from the speed at the kill
    v_coast = max(v, load_mission(MISSION).leg.ground_speed_mps) + PositionGains().pos_p_xy * lead_m
    bound_m = lead_m + v_coast * GUID_TIMEOUT_S + stop_distance_m(v_coast)
    assert f["drift_while_dead_m"] <= bound_m, (f["drift_while_dead_m"], bound_m, f)
    # dead long enough (sim time) for the feed-forward to time out and the stop to end: RestartSec
    # (2 s wall) is 4 s of sim time at speed-up 2, more than GUID_TIMEOUT + the stop (2.7 s at 3 m/s)
    t_stop_s = GUID_TIMEOUT_S + stop_time_s(v)
    assert f["dead_sim_s"] >= t_stop_s, (f["dead_sim_s"], t_stop_s)
    # ... so it was braking, not coasting at v, when its agent came back. Not "at rest": the
    # companion-link failsafe's BRAKE (FS_GCS_TIMEOUT) may start a new stop from wherever the
    # GUIDED stop had got to, so the speed left at the restart is reported, not bounded
    assert f["speed_at_restart_mps"] < v, f
    assert "formation" in res.phases[2] and res.phases[2][-1] == "done", res.phases[2]
    for uid in (1, 3):
        assert "hold" in res.phases[uid], (uid, res.phases[uid])


def _check_full_then_delivered(res) -> None:
    f = res.facts
    assert f["phase_when_full"] in ("formation", "initialise"), "uav2 kept flying"
    assert "hold" not in res.phases[2] and res.phases[2][-1] == "done", res.phases[2]
    # every capture the camera made is either queued (and, checked by the fixture, stored once
    # the RCU is back: lost == 0) or one refused while full, reported as such
    assert f["capture_errors_other"] == 0, f
    assert f["camera_jpegs_uav2"] == f["queued_uav2"] + f["refused_while_full"], f
    assert res.lost == 0, f


async def test_disk_full_tmpfs(fault, tmp_path):
    res = await fault("disk", tmp_path)
    f = res.facts
    # the mechanism: uav2's queue directory was a 120 kB tmpfs while the agent wrote to it
    assert f["mechanism"] == "tmpfs" and f["mount"] and f["mount"].split()[2] == "tmpfs", f
    # the disk really was full: the kernel refused a write with ENOSPC, which the agent's
    # status and its log show, and at least one capture was refused for it
    assert ENOSPC_TEXT in f["health"], f
    assert f["enospc_log_lines"] > 0, f
    assert f["refused_while_full"] >= 1, f
    _check_full_then_delivered(res)


async def test_disk_full_byte_budget(fault, tmp_path):
    res = await fault("disk_budget", tmp_path)
    f = res.facts
    assert f["mechanism"] == "byte budget" and f["mount"] is None, f
    # the budget, not the disk, stopped capture: the status names it
    assert "full" in f["health"] and ENOSPC_TEXT not in f["health"], f
    assert f["refused_while_full"] + f["triggers_skipped"] >= 1, f
    _check_full_then_delivered(res)


async def test_garbage_and_flood(fault, tmp_path):
    res = await fault("flood", tmp_path)
    assert all(d > 0 for d in res.facts["drops"].values()), res.facts["drops"]  # the flood arrived
    # the state still flowed: every agent logged valid states of both others during the flood,
    # and none held (a neighbour silent for stale_s = 1 s would have made the others HOLD);
    # the separation (>= 2 r_Q, eq. 6.1) is the fixture's. The latency under the flood is the
    # machine's figure: bench/faults.py reports its p99.
    for obs, got in res.facts["states_during_flood"].items():
        assert sorted(got) == sorted({1, 2, 3} - {obs}) and all(n > 0 for n in got.values()), (obs, got)
    assert res.facts["holds"] == []
    for uid, ph in res.phases.items():
        assert "hold" not in ph, (uid, ph)


async def test_wall_clock_jumps(fault, tmp_path):
    res = await fault("clock", tmp_path)
    f = res.facts
    # the jump happened in the faked process: the shim logged both steps in uav2's agent, and its
    # states reached uav1 stamped the step ahead of their arrival, then stepped back by it. Less
    # at most stale_s (1 s): a state later than that, or two states further apart, would have
    # made uav1 HOLD, which it did not (asserted below)
    stale_s = FailsafeConfig().stale_s
    assert any("-> 5.000" in ln for ln in f["shim_lines"]) and any("-> 0.000" in ln for ln in f["shim_lines"]), f
    assert f["uav2_clock_ahead_max_s"] > CLOCK_STEP_S - stale_s, f
    assert f["uav2_clock_step_back_s"] < -(CLOCK_STEP_S - stale_s), f
    # formation_rms_m is reported, not bounded (the machine's figure); what a clock bug did
    # (0.9965 m true separation) the fixture's separation check (>= 2 r_Q) catches
    assert f["holding_after_+5s"] == [] and f["holding_after_-5s"] == [], f
    for uid, ph in res.phases.items():
        assert "hold" not in ph, (uid, ph)
