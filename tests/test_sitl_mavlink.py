"""`skynet sitl` over real TCP with a pymavlink client: flight, refusals, quirks, failsafe, garbage.

Each test starts its own SITL process on a free port (``--port 0``; the ready line names the port)
at a speedup, and synchronises on MAVLink messages with generous timeouts, never on sleeps.
"""

from __future__ import annotations

import math
import os
import random
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil

M = mavutil.mavlink
SPEEDUP = 10.0


class Sitl:
    def __init__(self, *extra: str, instance: int = 3):
        cmd = [sys.executable, "-m", "skynet.cli", "sitl", "-I", str(instance), "--port", "0",
               "--speedup", str(SPEEDUP), "--ekf-delay", "3", *extra]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        line = self._readline(30.0)
        assert line.startswith(f"sitl {instance} ready tcp:127.0.0.1:"), line
        self.port = int(line.rsplit(":", 1)[1])
        self.sysid = instance + 1

    def _readline(self, timeout: float) -> str:
        out: list[str] = []
        th = threading.Thread(target=lambda: out.append(self.proc.stdout.readline()), daemon=True)
        th.start()
        th.join(timeout)
        if not out:
            self.proc.kill()
            raise AssertionError(f"no ready line; stderr: {self.proc.stderr.read()}")
        return out[0].strip()

    def connect(self):
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port}", source_system=255, autoreconnect=False)
        conn.texts = []
        conn.message_hooks.append(lambda c, m: c.texts.append(m.text) if m.get_type() == "STATUSTEXT" else None)
        hb = conn.wait_heartbeat(timeout=20)
        assert hb is not None and conn.target_system == self.sysid
        assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        return conn

    def close(self) -> int:
        self.proc.terminate()
        try:
            return self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise


@pytest.fixture
def sitl_factory():
    made: list[Sitl] = []

    def make(*extra: str, instance: int = 3) -> Sitl:
        s = Sitl(*extra, instance=instance)
        made.append(s)
        return s

    yield make
    for s in made:
        assert s.close() == 0, s.proc.stderr.read()


def wait_msg(conn, mtype, pred=lambda m: True, timeout=30.0):
    """The first message of ``mtype`` satisfying ``pred`` within ``timeout`` wall seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=mtype, blocking=True, timeout=0.5)
        if m is not None and pred(m):
            return m
    raise AssertionError(f"no {mtype} matching within {timeout} s")


def wait_text(conn, needle, timeout=30.0):
    """Wait for a STATUSTEXT containing ``needle``, including ones already seen (``conn.texts`` is
    filled by a message hook)."""
    end = time.monotonic() + timeout
    while not any(needle in t for t in conn.texts):
        if time.monotonic() > end:
            raise AssertionError(f"no STATUSTEXT with {needle!r} within {timeout} s; saw {conn.texts}")
        conn.recv_match(blocking=True, timeout=0.5)


def command(conn, cmd, *params, timeout=20.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system, 1, cmd, 0, *p)
    return wait_msg(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout).result


def set_mode(conn, mode):
    conn.mav.set_mode_send(conn.target_system, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
    return wait_msg(conn, "COMMAND_ACK", lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE).result


def wait_ekf(conn):
    wait_text(conn, "using GPS", timeout=60)


def request_streams(conn, hz=10):
    conn.mav.request_data_stream_send(conn.target_system, 1, M.MAV_DATA_STREAM_ALL, hz, 1)


def airborne(conn, alt_m=10.0):
    """GUIDED, arm, take off to ``alt_m``; returns the simulated takeoff duration (s)."""
    wait_ekf(conn)
    assert set_mode(conn, 4) == M.MAV_RESULT_ACCEPTED
    wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == 4 and m.get_srcSystem() == conn.target_system)
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == M.MAV_RESULT_ACCEPTED
    t0 = wait_msg(conn, "GLOBAL_POSITION_INT").time_boot_ms
    t1 = wait_msg(conn, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > (alt_m - 0.3) * 1000, 60).time_boot_ms
    return (t1 - t0) / 1000.0


def test_refusals_and_default_streams(sitl_factory):
    s = sitl_factory("--no-rc-mode-switch")
    conn = s.connect()
    # before the EKF: arming refused with FAILED and an "Arm:" text (AP_Arming words the checks of an
    # arming request "Arm:", its periodic report "PreArm:")
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    wait_text(conn, "Arm: ")
    # takeoff while disarmed: FAILED (4)
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_FAILED
    # unknown command and camera without a camera: UNSUPPORTED
    assert command(conn, 31010) == M.MAV_RESULT_UNSUPPORTED
    assert command(conn, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1) == M.MAV_RESULT_UNSUPPORTED
    # only HEARTBEAT and SYS_STATUS until asked
    seen, beats = set(), 0
    end = time.monotonic() + 30
    while beats < 4 and time.monotonic() < end:  # 4 heartbeats: 3-4 simulated seconds, whatever the load
        m = conn.recv_match(blocking=True, timeout=0.5)
        if m is not None:
            seen.add(m.get_type())
            beats += m.get_type() == "HEARTBEAT"
    assert beats == 4 and "SYS_STATUS" in seen
    # events, not streams: STATUSTEXT, acks, and HOME_POSITION / GPS_GLOBAL_ORIGIN when the EKF origin is set
    assert seen <= {"HEARTBEAT", "SYS_STATUS", "STATUSTEXT", "COMMAND_ACK", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"}, seen
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100_000) == M.MAV_RESULT_ACCEPTED
    wait_msg(conn, "ATTITUDE", timeout=10)
    # GUIDED is accepted while disarmed; NAV_TAKEOFF outside GUIDED fails even armed
    wait_ekf(conn)
    assert set_mode(conn, 0) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_FAILED
    # DISARM_DELAY: armed on the ground without a takeoff disarms itself after 10 s
    wait_msg(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == s.sysid
             and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=30)
    # parameters: read and set
    conn.mav.param_request_read_send(conn.target_system, 1, b"WPNAV_SPEED", -1)
    assert wait_msg(conn, "PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED").param_value == 1000.0  # AP 4.6
    conn.mav.param_set_send(conn.target_system, 1, b"FS_GCS_TIMEOUT", 3.0, M.MAV_PARAM_TYPE_REAL32)
    assert wait_msg(conn, "PARAM_VALUE", lambda m: m.param_id == "FS_GCS_TIMEOUT").param_value == 3.0


def test_rc_mode_switch_undoes_an_early_guided(sitl_factory):
    s = sitl_factory()
    conn = s.connect()
    assert set_mode(conn, 4) == M.MAV_RESULT_ACCEPTED  # accepted before the EKF is ready
    wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == 4)
    # ~2 s (simulated) after boot the RC mode channel puts it back in STABILIZE, once
    wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == 0, timeout=30)
    wait_ekf(conn)
    assert set_mode(conn, 4) == M.MAV_RESULT_ACCEPTED
    wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == 4)


def test_full_flight_takeoff_move_land(sitl_factory):
    s = sitl_factory("--home", "51.5,-0.1,30,90")
    conn = s.connect()
    second = s.connect()  # several clients at once
    request_streams(conn)
    climb_s = airborne(conn, 10.0)
    assert 5.0 < climb_s < 15.0  # ArduCopter measured 9.5 s
    assert command(conn, M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    home = wait_msg(conn, "HOME_POSITION")
    assert home.latitude == 515000000 and home.altitude == 30000
    # 20 m north-east-ish with SET_POSITION_TARGET_GLOBAL_INT in the relative-altitude frame
    d_north, d_east = 12.0, 16.0
    lat = 51.5 + d_north / 111_250.0
    lon = -0.1 + d_east / (111_250.0 * math.cos(math.radians(51.5)))
    conn.mav.set_position_target_global_int_send(0, conn.target_system, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                 0x0DF8, int(lat * 1e7), int(lon * 1e7), 10.0, 0, 0, 0, 0, 0, 0, 0, 0)
    t0 = wait_msg(conn, "LOCAL_POSITION_NED").time_boot_ms
    vmax = 0.0

    def arrived(m):
        nonlocal vmax
        vmax = max(vmax, math.hypot(m.vx, m.vy))
        return math.dist((m.x, m.y, m.z), (d_north, d_east, -10.0)) < 0.5 and math.hypot(m.vx, m.vy) < 0.3

    t1 = wait_msg(conn, "LOCAL_POSITION_NED", arrived, timeout=60).time_boot_ms
    assert 3.0 < (t1 - t0) / 1000 < 15.0 and vmax < 10.5  # WPNAV_SPEED 10 m/s; ArduCopter took 5.6 s
    # the position target persists: still there 5 simulated seconds later
    t_later = t1 + 5000
    m = wait_msg(conn, "LOCAL_POSITION_NED", lambda m: m.time_boot_ms > t_later, timeout=30)
    assert math.dist((m.x, m.y, m.z), (d_north, d_east, -10.0)) < 0.5
    wait_msg(second, "HEARTBEAT", lambda m: m.custom_mode == 4)
    assert command(conn, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == 9)
    hb = wait_msg(conn, "HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=90)
    assert hb.custom_mode == 9
    g = wait_msg(conn, "GLOBAL_POSITION_INT")
    assert abs(g.relative_alt) < 100 and abs(g.vz) < 20
    loc = wait_msg(conn, "LOCAL_POSITION_NED")
    assert math.hypot(loc.x - d_north, loc.y - d_east) < 1.0  # landed where it was


def test_gcs_failsafe_lands_when_the_client_goes_silent(sitl_factory):
    s = sitl_factory("--param", "FS_GCS_ENABLE=5", "--param", "FS_GCS_TIMEOUT=3")
    conn = s.connect()
    request_streams(conn)
    stop = threading.Event()

    def beat():
        while not stop.is_set():
            conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            stop.wait(0.05)  # 0.5 simulated s

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    try:
        airborne(conn, 6.0)
        # silent for a moment within the timeout: nothing happens
        assert wait_msg(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == s.sysid).custom_mode == 4
    finally:
        stop.set()
        th.join()
    wait_text(conn, "GCS Failsafe", timeout=30)
    wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == 9, timeout=10)
    wait_msg(conn, "HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=60)


def test_garbage_bytes_leave_the_vehicle_flying(sitl_factory):
    s = sitl_factory("--seed", "7")
    conn = s.connect()
    request_streams(conn)
    airborne(conn, 8.0)
    rng = random.Random(1)
    for _ in range(50):
        blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        if rng.random() < 0.3:
            blob = b"\xfd" + blob  # fake MAVLink 2 start bytes
        conn.write(blob)
    # a valid command after the garbage still works (retried, as a real client does: a fake frame
    # header can swallow the bytes that follow it until its CRC fails), and the vehicle holds its height
    for _ in range(12):
        try:
            assert command(conn, M.MAV_CMD_CONDITION_YAW, 90, 30, 1, 0, timeout=1.0) == M.MAV_RESULT_ACCEPTED
            break
        except AssertionError as exc:
            if "no COMMAND_ACK" not in str(exc):
                raise
    else:
        raise AssertionError("no ACK after the garbage")
    t_now = wait_msg(conn, "GLOBAL_POSITION_INT").time_boot_ms
    g = wait_msg(conn, "GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > t_now + 5000, timeout=30)
    assert abs(g.relative_alt - 8000) < 300
    hb = wait_msg(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == s.sysid)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 4
    att = wait_msg(conn, "ATTITUDE", lambda m: m.time_boot_ms > t_now + 5000)
    assert abs(math.degrees(att.yaw) - 90) < 3  # CONDITION_YAW to heading 90 (east)


def test_velocity_target_times_out(sitl_factory):
    s = sitl_factory()
    conn = s.connect()
    request_streams(conn)
    airborne(conn, 5.0)
    conn.mav.set_position_target_local_ned_send(0, conn.target_system, 1, M.MAV_FRAME_LOCAL_NED, 0x0DC7,
                                                0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0)
    wait_msg(conn, "LOCAL_POSITION_NED", lambda m: m.vx > 1.5, timeout=20)
    # no update: after GUID_TIMEOUT (3 s) the copter stops by itself
    t0 = wait_msg(conn, "LOCAL_POSITION_NED").time_boot_ms
    m = wait_msg(conn, "LOCAL_POSITION_NED", lambda m: abs(m.vx) < 0.1 and m.time_boot_ms > t0 + 3000, timeout=30)
    assert m.x < 20.0


def test_altitude_datums_amsl_on_the_wire_ellipsoid_in_gps_raw(sitl_factory):
    """GLOBAL_POSITION_INT, HOME_POSITION and GPS_GLOBAL_ORIGIN altitudes are AMSL (home AMSL + height);
    GPS_RAW_INT.alt is AMSL and alt_ellipsoid = AMSL + N, per the MAVLink spec."""
    home_amsl_mm, n_mm = 25_000, 22_500
    s = sitl_factory("--home=-33.8756,151.1916,25,0", "--geoid-separation-m", "22.5")
    conn = s.connect()
    request_streams(conn)
    airborne(conn, 6.0)
    assert command(conn, M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    assert wait_msg(conn, "HOME_POSITION").altitude == home_amsl_mm
    assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == M.MAV_RESULT_ACCEPTED
    assert wait_msg(conn, "GPS_GLOBAL_ORIGIN").altitude == home_amsl_mm
    g = wait_msg(conn, "GLOBAL_POSITION_INT")
    assert abs(g.alt - (home_amsl_mm + g.relative_alt)) <= 1          # AMSL = home AMSL + up, same sample
    assert abs(g.alt - (home_amsl_mm + 6000)) < 300                   # 6 m up, within the position noise
    raw = wait_msg(conn, "GPS_RAW_INT")
    assert raw.alt_ellipsoid - raw.alt == n_mm
    assert abs(raw.alt - (home_amsl_mm + 6000)) < 300                 # alt is AMSL, not ellipsoidal
    assert abs(raw.alt - g.alt) < 300


def test_default_geoid_separation_is_22_m(sitl_factory):
    s = sitl_factory("--home=-33.8756,151.1916,25,0")
    conn = s.connect()
    request_streams(conn)
    raw = wait_msg(conn, "GPS_RAW_INT")
    assert raw.alt_ellipsoid - raw.alt == 22_000
    assert abs(raw.alt - 25_000) < 300


# -- in-process endpoint: camera hook, UDP output, vehicle logic -------------------------------------------

import argparse  # noqa: E402
import asyncio  # noqa: E402
import socket  # noqa: E402

import numpy as np  # noqa: E402

from skynet.ardupilot import CopterMode, MavResult  # noqa: E402
from sitl.cli import register  # noqa: E402
from sitl.mavlink import CaptureResult, Endpoint, Link, TriggeredCamera  # noqa: E402
from sitl.sitl_command import build_vehicle  # noqa: E402


def parse_sitl_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return parser.parse_args(["sitl", *argv])


class DiskCamera:
    """A stand-in renderer: writes a small file per capture and records what it was given."""

    def __init__(self, root):
        self.root = root
        self.calls = []

    def capture(self, index, t_ns, pos_enu_m, att_rpy_rad, lat_deg, lon_deg, alt_m):
        self.calls.append((index, t_ns, np.array(pos_enu_m), np.array(att_rpy_rad), lat_deg, lon_deg, alt_m))
        path = self.root / f"img_{index:04d}.jpg"
        path.write_bytes(b"\xff\xd8fake\xff\xd9")
        return CaptureResult(str(path), (0.0, 0.0, 0.0, 1.0))


class InProcess:
    """An Endpoint on its own event loop in a thread (the same code `skynet sitl` runs)."""

    def __init__(self, vehicle, outs=()):
        self.ready = threading.Event()
        self.ep = Endpoint(vehicle, 0, speedup=SPEEDUP, outs=list(outs))
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.ready.wait(20)

    def _run(self):
        asyncio.set_event_loop(self.loop)
        self.loop.run_until_complete(self.ep.run(lambda e: self.ready.set()))

    def close(self):
        self.loop.call_soon_threadsafe(self.ep.stop)
        self.thread.join(10)


def test_camera_hook_and_udp_output(tmp_path):
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp.settimeout(10)
    cam = DiskCamera(tmp_path)
    args = parse_sitl_args("-I", "5", "--ekf-delay", "1", "--home", "48.0,11.0,500,0")
    vehicle = build_vehicle(args, camera_factory=lambda a, home, inst: cam)
    assert isinstance(vehicle.camera, TriggeredCamera)
    srv = InProcess(vehicle, outs=[f"udp:127.0.0.1:{udp.getsockname()[1]}"])
    try:
        from pymavlink.dialects.v20 import ardupilotmega as mav2
        parser = mav2.MAVLink(None)
        data, _ = udp.recvfrom(4096)
        assert any(m.get_type() == "HEARTBEAT" for m in parser.parse_buffer(data) or [])
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{srv.ep.port}", source_system=255)
        conn.wait_heartbeat(timeout=20)
        assert conn.target_system == 6
        assert command(conn, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1) == M.MAV_RESULT_ACCEPTED
        first = wait_msg(conn, "CAMERA_IMAGE_CAPTURED")
        assert command(conn, M.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0, 0, 1) == M.MAV_RESULT_ACCEPTED
        second = wait_msg(conn, "CAMERA_IMAGE_CAPTURED", lambda m: m.image_index == 1)
        assert first.image_index == 0 and first.capture_result == 1
        assert first.file_url == str(tmp_path / "img_0000.jpg")
        assert abs(first.lat / 1e7 - 48.0) < 1e-5 and abs(first.alt - 500_000) < 500
        assert list(second.q) == [1.0, 0.0, 0.0, 0.0]  # (x, y, z, w) = (0, 0, 0, 1) sent as w first
        idx, t_ns, pos, att, lat, lon, alt = cam.calls[0]
        assert abs(t_ns / 1e9 - time.time()) < 3600 and pos.shape == (3,) and att.shape == (3,)
        assert abs(lat - 48.0) < 1e-5 and abs(alt - 500.0) < 0.5
        conn.close()
    finally:
        srv.close()
        udp.close()


def run_for(vehicle, seconds):
    vehicle.advance(seconds)
    return vehicle.sim.pos_enu_m




def test_rtl_brake_loiter_in_simulated_time():
    v = build_vehicle(parse_sitl_args("--ekf-delay", "1", "--gps", "none", "--no-rc-mode-switch"))
    v.advance(1.2)
    assert v.set_mode(CopterMode.GUIDED) == MavResult.ACCEPTED
    assert v.arm() == MavResult.ACCEPTED
    assert v.takeoff(5.0) == MavResult.ACCEPTED
    run_for(v, 10)
    # already flying: ArduCopter refuses a second NAV_TAKEOFF (MAV_RESULT_FAILED) and keeps its target
    assert not v.sim.on_ground and v.sim.pos_enu_m[2] == pytest.approx(5.0, abs=0.1)
    assert v.takeoff(12.0) == MavResult.FAILED
    run_for(v, 2)
    assert v.sim.shaper.goal_pos[2] == pytest.approx(5.0) and v.sim.pos_enu_m[2] == pytest.approx(5.0, abs=0.1)
    assert v.set_target((30.0, 0.0, 5.0))
    run_for(v, 3)
    moving = v.sim.vel_enu_mps[0]
    assert moving > 2.0
    assert v.set_mode(CopterMode.BRAKE) == MavResult.ACCEPTED
    run_for(v, 3)
    assert abs(v.sim.vel_enu_mps[0]) < 0.2  # stopped well short of 30 m
    x_stop = v.sim.pos_enu_m[0]
    assert x_stop < 25.0
    assert v.set_mode(CopterMode.LOITER) == MavResult.ACCEPTED
    assert abs(run_for(v, 3)[0] - x_stop) < 0.3
    assert v.set_mode(CopterMode.RTL) == MavResult.ACCEPTED
    run_for(v, 8)
    assert v.sim.pos_enu_m[2] > 10.0  # climbed to RTL_ALT 15 m first
    for _ in range(120):
        run_for(v, 1)
        if not v.armed:
            break
    assert not v.armed and v.mode == CopterMode.RTL
    assert np.hypot(*v.sim.pos_enu_m[:2]) < 1.0 and v.sim.pos_enu_m[2] == 0.0


def test_land_timing_and_disarm_after_touchdown():
    v = build_vehicle(parse_sitl_args("--ekf-delay", "1", "--gps", "none", "--no-rc-mode-switch"))
    v.advance(1.2)
    v.set_mode(CopterMode.GUIDED)
    v.arm()
    v.takeoff(10.0)
    run_for(v, 15)
    assert abs(v.sim.pos_enu_m[2] - 10.0) < 0.1
    assert v.land() == MavResult.ACCEPTED
    t0, touchdown = v.t_s, None
    while v.armed and v.t_s - t0 < 60:
        run_for(v, 0.1)
        if touchdown is None and v.sim.on_ground:
            touchdown = v.t_s
    assert not v.armed and touchdown is not None
    assert 18.0 < touchdown - t0 < 26.0      # LAND_SPEED 0.5 m/s below 10 m; ArduCopter took 21.5 + 2 s
    assert 1.5 < v.t_s - touchdown < 3.0      # disarm ~2 s after touchdown


def guided_hover(*argv, alt=5.0):
    v = build_vehicle(parse_sitl_args("--ekf-delay", "1", "--gps", "none", "--no-rc-mode-switch", *argv))
    v.advance(1.2)
    v.set_mode(CopterMode.GUIDED)
    v.arm()
    v.takeoff(alt)
    run_for(v, 10)
    return v


def test_do_change_speed_limits_the_move():
    v = guided_hover()
    assert v.change_speed(1, 2.0) == MavResult.ACCEPTED
    assert v.params["WPNAV_SPEED"] == 200.0
    v.set_target((20.0, 0.0, 5.0))
    vmax = 0.0
    for _ in range(15 * 50):
        run_for(v, 0.02)
        vmax = max(vmax, float(np.hypot(*v.sim.vel_enu_mps[:2])))
    assert 1.8 < vmax < 2.3
    assert abs(v.sim.pos_enu_m[0] - 20.0) < 0.3


def test_global_int_amsl_and_body_frames_through_the_endpoint():
    from pymavlink.dialects.v20 import ardupilotmega as mav2
    v = guided_hover("--home", "10.0,20.0,100,0")
    ep = Endpoint(v, 0)
    sent = []
    link = Link("test", sent.append, v.cfg.sysid, v.t_s)
    enc = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    lat, lon = 10.0 + 10.0 / 110_600, 20.0  # ~10 m north
    msg = enc.set_position_target_global_int_encode(0, v.cfg.sysid, 1, M.MAV_FRAME_GLOBAL_INT, 0x0DF8,
                                                    int(lat * 1e7), int(lon * 1e7), 107.0, 0, 0, 0, 0, 0, 0, 0, 0)
    ep.handle(link, mav2.MAVLink(None).parse_buffer(msg.pack(enc))[0])
    run_for(v, 12)
    x, y, z = v.sim.pos_enu_m
    assert abs(y - 10.0) < 0.3 and abs(x) < 0.3 and abs(z - 7.0) < 0.2  # AMSL 107 m = 7 m above home
    # BODY_OFFSET_NED: 5 m forward of the current heading (the vehicle now faces north after the move)
    msg = enc.set_position_target_local_ned_encode(0, v.cfg.sysid, 1, M.MAV_FRAME_BODY_OFFSET_NED, 0x0DF8,
                                                   5.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    heading = math.degrees(math.pi / 2 - v.sim.att_rpy_rad[2]) % 360
    ep.handle(link, mav2.MAVLink(None).parse_buffer(msg.pack(enc))[0])
    run_for(v, 10)
    h = math.radians(heading)
    assert math.dist(v.sim.pos_enu_m[:2], (x + 5 * math.sin(h), y + 5 * math.cos(h))) < 0.4
    # an unsupported frame is ignored, not fatal: no target change, no move, and no reply (ArduPilot
    # acknowledges no SET_POSITION_TARGET_*); a target of (0, 0, 0) in it would have been a descent to home
    run_for(v, 2)
    goal, here, n_sent = list(v.sim.shaper.goal_pos), tuple(v.sim.pos_enu_m), len(sent)
    msg = enc.set_position_target_global_int_encode(0, v.cfg.sysid, 1, M.MAV_FRAME_BODY_FRD, 0x0DF8, 0, 0, 0,
                                                    0, 0, 0, 0, 0, 0, 0, 0)
    ep.handle(link, mav2.MAVLink(None).parse_buffer(msg.pack(enc))[0])
    assert v.sim.shaper.goal_pos == goal and len(sent) == n_sent
    run_for(v, 5)
    assert v.mode == CopterMode.GUIDED and v.armed
    assert math.dist(v.sim.pos_enu_m, here) < 0.1   # hovering where it was (position hold within 10 cm)


def test_arming_check_0_still_needs_a_position_and_parametric_vehicle_flies():
    v = build_vehicle(parse_sitl_args("--ekf-delay", "3", "--param", "ARMING_CHECK=0", "--payload", "0.8",
                                      "--inertia-uncertainty", "--no-rc-mode-switch"))
    v.advance(0.1)
    assert v.arm() == MavResult.FAILED
    assert v.outbox[-1].text == "Arm: Need Position Estimate"
    v.advance(3.0)
    assert v.set_mode(CopterMode.GUIDED) == MavResult.ACCEPTED and v.arm() == MavResult.ACCEPTED
    assert v.takeoff(5.0) == MavResult.ACCEPTED
    run_for(v, 12)
    assert abs(v.sim.pos_enu_m[2] - 5.0) < 0.2  # 2.3 kg with Table 3.2's inertia still holds height


def test_do_reposition_command_int_moves_in_guided():
    from pymavlink.dialects.v20 import ardupilotmega as mav2
    v = guided_hover("--home", "10.0,20.0,100,0")
    ep = Endpoint(v, 0)
    sent = []
    link = Link("test", sent.append, v.cfg.sysid, v.t_s)
    enc = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    v.set_mode(CopterMode.LOITER)
    lat = 10.0 - 8.0 / 110_600  # ~8 m south
    cmd = enc.command_int_encode(v.cfg.sysid, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                 -1, 0, 0, float("nan"), int(lat * 1e7), int(20.0 * 1e7), 6.0)
    ep.handle(link, mav2.MAVLink(None).parse_buffer(cmd.pack(enc))[0])
    ack = mav2.MAVLink(None).parse_buffer(sent[-1])[0]
    assert ack.get_type() == "COMMAND_ACK" and ack.result == M.MAV_RESULT_FAILED  # not GUIDED, no mode flag
    cmd = enc.command_int_encode(v.cfg.sysid, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                 -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, float("nan"), int(lat * 1e7),
                                 int(20.0 * 1e7), 6.0)
    ep.handle(link, mav2.MAVLink(None).parse_buffer(cmd.pack(enc))[0])
    assert mav2.MAVLink(None).parse_buffer(sent[-1])[0].result == M.MAV_RESULT_ACCEPTED
    assert v.mode == CopterMode.GUIDED
    run_for(v, 12)
    x, y, z = v.sim.pos_enu_m
    assert abs(y + 8.0) < 0.3 and abs(x) < 0.3 and abs(z - 6.0) < 0.2


def test_streamed_position_velocity_target_is_tracked_closely():
    """An agent streams pos+vel targets along a line at 3 m/s (10 Hz); ArduCopter follows a moving
    position with velocity feed-forward, so the lag stays small."""
    v = guided_hover()
    errs = []
    for k in range(10 * 25):
        t = k * 0.1
        speed = min(3.0, 0.5 * t)  # ramp up at 0.5 m/s^2
        x = 0.5 * 0.5 * t * t if t < 6.0 else 9.0 + 3.0 * (t - 6.0)
        v.set_target((x, 0.0, 5.0), (speed, 0.0, 0.0), 0.0)
        run_for(v, 0.1)
        if t > 8.0:
            errs.append(abs(v.sim.pos_enu_m[0] - (x + speed * 0.1)))
    assert max(errs) < 0.3, max(errs)
    print(f"max tracking error {max(errs):.3f} m")
    # the stream stops: after GUID_TIMEOUT the velocity is dropped and the last position is held
    x_last = v.sim.shaper.goal_pos[0]
    run_for(v, 10)
    # like ArduCopter, the goal keeps moving at the last velocity until the timeout (3 s at 3 m/s)
    assert abs(v.sim.vel_enu_mps[0]) < 0.1 and abs(v.sim.pos_enu_m[0] - (x_last + 9.0)) < 1.0


def test_truth_log_records_the_simulated_flight(sitl_factory, tmp_path):
    # the loopback's separation figures come from this log, not from the agents
    import json

    import numpy as np

    from skynet.frames import Origin, geodetic_to_enu
    from skynet.mcaplog import read_messages

    path = tmp_path / "logs" / "sitl-uav4.mcap"
    s = sitl_factory("--home", "51.5,-0.1,30,90", "--truth-log", str(path))
    conn = s.connect()
    request_streams(conn)
    airborne(conn, 6.0)
    wall_end = time.time_ns()
    conn.close()
    assert s.close() == 0
    rows = [(t, json.loads(d)) for topic, _s, t, d in read_messages(path)
            if topic.startswith("/uav") and topic.endswith("/sitl/truth")]   # /uavN/sitl/truth
    assert rows, "no /uavN/sitl/truth in the log"
    t_sim = np.array([r["t_sim_s"] for _t, r in rows])
    t_wall = np.array([t for t, _r in rows], float)
    assert (np.diff(t_sim) > 0).all() and (np.diff(t_wall) >= 0).all()
    assert np.median(np.diff(t_sim)) == pytest.approx(0.05, abs=0.011)   # 20 Hz of sim time
    assert t_wall[-1] <= wall_end + 20e9                                  # stamped with the wall clock
    top = max(rows, key=lambda r: r[1]["pos_enu_m"][2])[1]
    assert top["pos_enu_m"][2] == pytest.approx(6.0, abs=0.5) and top["armed"] and top["mode"] == "GUIDED"
    assert top["alt_amsl_m"] == top["alt_m"] == pytest.approx(30.0 + top["pos_enu_m"][2])  # AMSL = home + up
    enu = geodetic_to_enu(top["lat_deg"], top["lon_deg"], top["alt_m"], Origin(51.5, -0.1, 30.0))
    np.testing.assert_allclose(enu, top["pos_enu_m"], atol=0.01)          # geodetic and local agree
