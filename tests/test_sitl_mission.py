"""`skynet sitl`'s mission protocol, AUTO and geofence over real TCP with a pymavlink client.

Each test starts its own SITL process (helpers of tests/test_sitl_mavlink.py) and judges flight on the
SITL's ground-truth log, not on the vehicle's telemetry. Speedup 2: the protocol's timers run on
simulated time (1 s request resend, 8 s upload timeout), and at a higher speedup a loaded machine
answers too late for them.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from test_sitl_mavlink import M, command, request_streams, set_mode, sitl_factory, wait_ekf, wait_msg, wait_text

from skynet.mcaplog import read_messages

__all__ = ["sitl_factory"]

SPEED = ("--speedup", "2", "--no-rc-mode-switch")
HOME = (-35.363261, 149.165230, 584.0)
#: metres per degree of latitude (and of longitude at HOME's latitude)
M_PER_DEG_LAT = 111_320.0
M_PER_DEG_LON = M_PER_DEG_LAT * math.cos(math.radians(HOME[0]))
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def at(east_m: float, north_m: float) -> tuple[int, int]:
    """degE7 (lat, lon) of a point east_m / north_m from HOME."""
    return (int(round((HOME[0] + north_m / M_PER_DEG_LAT) * 1e7)),
            int(round((HOME[1] + east_m / M_PER_DEG_LON) * 1e7)))


def item(seq, command_id, x=0, y=0, z=0.0, frame=REL, p1=0.0, p2=0.0, p3=0.0, p4=0.0, kind=MISSION):
    """The fields of a MISSION_ITEM_INT after its targets, in wire order."""
    return dict(seq=seq, frame=frame, command=command_id, current=0, autocontinue=1, param1=p1, param2=p2,
                param3=p3, param4=p4, x=x, y=y, z=z, mission_type=kind)


FIELDS = list(item(0, 0).keys())


def fields(msg) -> dict:
    return {k: getattr(msg, k) for k in FIELDS}


def upload(conn, items: list[dict], kind: int = MISSION, timeout: float = 30.0) -> int:
    """Upload ``items``, answering every request; returns the final MISSION_ACK's result (an
    INVALID_SEQUENCE ack for a request answered twice is not final)."""
    conn.mav.mission_count_send(conn.target_system, 1, len(items), kind)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=0.5)
        if m is None or m.mission_type != kind:
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type != M.MAV_MISSION_INVALID_SEQUENCE:
                return m.type
            continue
        conn.mav.mission_item_int_send(conn.target_system, 1, *items[m.seq].values())
    raise AssertionError("upload: no final MISSION_ACK")


def download(conn, kind: int = MISSION) -> list:
    conn.mav.mission_request_list_send(conn.target_system, 1, kind)
    n = wait_msg(conn, "MISSION_COUNT", lambda m: m.mission_type == kind).count
    out = []
    for seq in range(n):
        conn.mav.mission_request_int_send(conn.target_system, 1, seq, kind)
        out.append(wait_msg(conn, "MISSION_ITEM_INT", lambda m: m.seq == seq and m.mission_type == kind))
    conn.mav.mission_ack_send(conn.target_system, 1, M.MAV_MISSION_ACCEPTED, kind)
    return out


def truth(path) -> list[dict]:
    return [json.loads(d) for topic, _s, _t, d in read_messages(path) if topic.endswith("/sitl/truth")]  # /uavN/sitl/truth


def test_mission_fence_and_rally_round_trip_field_for_field(sitl_factory):
    conn = sitl_factory(*SPEED).connect()
    mission = [item(0, M.MAV_CMD_NAV_WAYPOINT, *at(0, 0), 0.0, frame=M.MAV_FRAME_GLOBAL),
               item(1, M.MAV_CMD_NAV_TAKEOFF, z=10.0),
               item(2, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, p1=1.0, p2=3.5, p3=-1.0),
               item(3, M.MAV_CMD_NAV_WAYPOINT, *at(10.5, -3.25), 12.5, p1=2.0),
               item(4, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    fence = ([item(i, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *at(e, n), p1=4.0, kind=FENCE, frame=M.MAV_FRAME_GLOBAL)
              for i, (e, n) in enumerate([(-50, -50), (50, -50), (50, 50), (-50, 50)])]
             + [item(4, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, *at(20, 20), p1=5.0, kind=FENCE, frame=M.MAV_FRAME_GLOBAL)])
    rally = [item(0, M.MAV_CMD_NAV_RALLY_POINT, *at(30, 0), 15.0, kind=RALLY),
             item(1, M.MAV_CMD_NAV_RALLY_POINT, *at(0, 30), 20.0, kind=RALLY)]
    for kind, items in ((MISSION, mission), (FENCE, fence), (RALLY, rally)):
        assert upload(conn, items, kind) == M.MAV_MISSION_ACCEPTED
    got = download(conn, MISSION)
    # item 0 is home, as ArduPilot reports it: MAV_FRAME_GLOBAL, AMSL altitude
    assert (got[0].frame, got[0].x, got[0].y, got[0].z) == (M.MAV_FRAME_GLOBAL, *at(0, 0), HOME[2])
    assert [fields(m) for m in got[1:]] == mission[1:]
    assert [fields(m) for m in download(conn, FENCE)] == fence
    assert [fields(m) for m in download(conn, RALLY)] == rally
    # MISSION_REQUEST (float) is answered with MISSION_ITEM in degrees, as float32: half an ulp at
    # 149 deg is 7.6e-6 deg
    conn.mav.mission_request_send(conn.target_system, 1, 3, MISSION)
    m = wait_msg(conn, "MISSION_ITEM", lambda m: m.seq == 3)
    assert (m.x, m.y) == pytest.approx((mission[3]["x"] / 1e7, mission[3]["y"] / 1e7), abs=1e-5)


def test_clear_bad_sequence_unsupported_items_and_the_upload_timeout(sitl_factory):
    conn = sitl_factory(*SPEED).connect()
    items = [item(0, M.MAV_CMD_NAV_WAYPOINT), item(1, M.MAV_CMD_NAV_TAKEOFF, z=5.0)]
    assert upload(conn, items) == M.MAV_MISSION_ACCEPTED
    # an item out of order: INVALID_SEQUENCE, and the upload goes on to completion
    conn.mav.mission_count_send(conn.target_system, 1, 2, MISSION)
    wait_msg(conn, "MISSION_REQUEST_INT", lambda m: m.seq == 0)
    conn.mav.mission_item_int_send(conn.target_system, 1, *item(1, M.MAV_CMD_NAV_TAKEOFF, z=5.0).values())
    assert wait_msg(conn, "MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    # reading the plan during its upload is DENIED
    conn.mav.mission_request_list_send(conn.target_system, 1, MISSION)
    assert wait_msg(conn, "MISSION_ACK").type == M.MAV_MISSION_DENIED
    # then silence: requests are repeated (1 s) until the upload is cancelled (8 s of simulated time)
    t0 = time.monotonic()
    wait_msg(conn, "MISSION_REQUEST_INT", lambda m: m.seq == 0, timeout=10)
    assert wait_msg(conn, "MISSION_ACK", timeout=30).type == M.MAV_MISSION_OPERATION_CANCELLED
    # 8 s of simulated time is 4 s at speedup 2, of which less than 1 s passed before t0
    assert time.monotonic() - t0 > 3.0
    assert len(download(conn)) == 2              # the stored mission survived the failed uploads
    # a command the SITL cannot fly: UNSUPPORTED with its reason, and nothing stored
    bad = [item(0, M.MAV_CMD_NAV_WAYPOINT), item(1, M.MAV_CMD_NAV_LOITER_TURNS, z=5.0)]
    assert upload(conn, bad) == M.MAV_MISSION_UNSUPPORTED
    wait_text(conn, "Mission item 1: cmd 18 not supported")
    # a fence polygon with too few vertices is refused when the upload completes
    tri = [item(i, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *at(i, 0), p1=2.0, kind=FENCE) for i in range(2)]
    assert upload(conn, tri, FENCE) == M.MAV_MISSION_ERROR
    wait_text(conn, "bad polygon vertex count")
    # clear: ACCEPTED, and the mission is home alone
    conn.mav.mission_clear_all_send(conn.target_system, 1, MISSION)
    assert wait_msg(conn, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert len(download(conn)) == 1


def test_auto_flies_takeoff_waypoints_speed_and_land_on_the_truth(sitl_factory, tmp_path):
    path = tmp_path / "truth.mcap"
    s = sitl_factory(*SPEED, "--truth-log", str(path))
    conn = s.connect()
    wait_ekf(conn)
    # refusals with ArduPilot's reasons
    assert set_mode(conn, M.COPTER_MODE_AUTO) == M.MAV_RESULT_FAILED
    wait_text(conn, "Mode change to AUTO failed: initialisation failed")
    assert set_mode(conn, M.COPTER_MODE_CIRCLE) == M.MAV_RESULT_FAILED
    wait_text(conn, "Mode change to CIRCLE failed: not modelled")
    assert set_mode(conn, 99) == M.MAV_RESULT_FAILED
    wait_text(conn, "No such mode 99")
    wps = [(0.0, 20.0), (20.0, 20.0)]
    assert upload(conn, [item(0, M.MAV_CMD_NAV_WAYPOINT, *at(20, 0), 10.0)]
                  + [item(1, M.MAV_CMD_NAV_WAYPOINT, *at(*wps[0]), 8.0)]) == M.MAV_MISSION_ACCEPTED
    assert set_mode(conn, M.COPTER_MODE_GUIDED) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    # armed on the ground, a mission that does not start with a takeoff is refused
    assert set_mode(conn, M.COPTER_MODE_AUTO) == M.MAV_RESULT_FAILED
    wait_text(conn, "Auto: Missing Takeoff Cmd")
    mission = [item(0, M.MAV_CMD_NAV_WAYPOINT),
               item(1, M.MAV_CMD_NAV_TAKEOFF, z=8.0),
               item(2, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, p1=1.0, p2=3.0, p3=-1.0),
               item(3, M.MAV_CMD_NAV_WAYPOINT, *at(*wps[0]), 8.0),
               item(4, M.MAV_CMD_NAV_WAYPOINT, *at(*wps[1]), 12.0),
               item(5, M.MAV_CMD_NAV_LAND, *at(20, 0))]
    assert upload(conn, mission) == M.MAV_MISSION_ACCEPTED
    request_streams(conn)
    assert set_mode(conn, M.COPTER_MODE_AUTO) == M.MAV_RESULT_ACCEPTED
    reached = []
    while len(reached) < 4:
        reached.append(wait_msg(conn, "MISSION_ITEM_REACHED", timeout=120).seq)
    assert reached == [1, 3, 4, 5]               # NAV items only; DO_CHANGE_SPEED ran on the way
    wait_msg(conn, "HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=60)
    wait_text(conn, "Mission: 2 ChangeSpeed")
    assert s.close() == 0
    rows = truth(path)
    pos = np.array([r["pos_enu_m"] for r in rows])
    auto = np.array([r["mode"] == "AUTO" for r in rows])
    # each waypoint passed within WPNAV_RADIUS (2 m) plus the RTK position error (~2 cm) that AUTO steers on
    for (e, n), alt in zip(wps, (8.0, 12.0)):
        d = np.min(np.linalg.norm(pos[auto] - (e, n, alt), axis=1))
        assert d < 2.1, f"closest to waypoint {(e, n, alt)}: {d:.2f} m"
    # ...and landed on the NAV_LAND point (within the hover's position error), still in AUTO
    assert np.linalg.norm(pos[-1][:2] - (20.0, 0.0)) < 1.0 and pos[-1][2] < 0.3 and rows[-1]["mode"] == "AUTO"
    # DO_CHANGE_SPEED 3 m/s held the legs below WPNAV_SPEED's 5 m/s (with the controller's overshoot)
    speed = np.linalg.norm(np.array([r["vel_enu_mps"] for r in rows])[:, :2], axis=1)
    assert speed.max() < 3.5


def test_a_circle_fence_breach_says_so_and_returns_to_launch(sitl_factory, tmp_path):
    path = tmp_path / "truth.mcap"
    s = sitl_factory(*SPEED, "--truth-log", str(path), "--param", "FENCE_ENABLE=1", "--param", "FENCE_TYPE=2",
                     "--param", "FENCE_RADIUS=30",
                     # 5 m/s (ArduCopter's default is 10): the stopping distance below is at this speed
                     "--param", "WPNAV_SPEED=500")
    conn = s.connect()
    wait_ekf(conn)
    assert set_mode(conn, M.COPTER_MODE_GUIDED) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == M.MAV_RESULT_ACCEPTED
    request_streams(conn)
    wait_msg(conn, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9_500, timeout=60)
    # a target 60 m north, beyond the 30 m circle
    conn.mav.set_position_target_local_ned_send(0, conn.target_system, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8,
                                                60.0, 0.0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0)
    wait_text(conn, "Circle fence breached", timeout=60)
    wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == M.COPTER_MODE_RTL, timeout=10)
    # home, as the telemetry says (its GPS noise and 10 Hz lag are why the truth is judged 1 m wider)
    wait_msg(conn, "GLOBAL_POSITION_INT", lambda m: math.hypot((m.lat / 1e7 - HOME[0]) * M_PER_DEG_LAT,
                                                               (m.lon / 1e7 - HOME[1]) * M_PER_DEG_LON) < 2.0,
             timeout=90)
    assert s.close() == 0
    rows = truth(path)
    dist = np.array([math.hypot(*r["pos_enu_m"][:2]) for r in rows])
    first_rtl = next(i for i, r in enumerate(rows) if r["mode"] == "RTL")
    # RTL began at the breach (the 30 m circle, crossed at up to 5 m/s with a 40 ms check period), and the
    # vehicle stopped within its stopping distance (v^2/2a = 5 m at 5 m/s and 2.5 m/s^2, plus the jerk ramp)
    assert 30.0 <= dist[first_rtl] < 31.0
    assert dist.max() < 30.0 + 8.0
    assert dist[-1] < 3.0                        # and came home
