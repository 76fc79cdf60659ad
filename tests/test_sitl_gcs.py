"""`skynet sitl` answers a ground station as ArduCopter 4.6.2 does:
MAVFTP refused at once with a NAK, typed and clamped parameters, DO_PAUSE_CONTINUE / log list / motor
test answered, SYS_STATUS health bits and battery as AP sets them, the GCS streams on request, a
HEARTBEAT at once on a mode change, "Arm:" refusals and a STATUSTEXT before every FAILED ACK, and
version 4.6.2. Each test drives a real SITL process over TCP with pymavlink and synchronises on
messages; time bounds are in simulated time (message timestamps) wherever the load could matter.
"""

from __future__ import annotations

import math
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

M = mavutil.mavlink
SPEEDUP = 10.0
INSTANCE = 4
SYSID = INSTANCE + 1
#: FILE_TRANSFER_PROTOCOL header (seq, session, opcode, size, req_opcode, burst_complete, pad, offset)
FTP_HEADER = struct.Struct("<HBBBBBxI")
FTP_OPEN_RO, FTP_LIST, FTP_RESET, FTP_ACK, FTP_NAK = 4, 3, 2, 128, 129
FTP_ERR_FILE_NOT_FOUND = 10
#: MAVProxy (pip install MAVProxy), when it is installed next to this interpreter
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


def sitl(spawn, port, *extra):
    p = spawn(sys.executable, "-m", "skynet.cli", "sitl", "-I", str(INSTANCE), "--port", str(port),
              "--speedup", str(SPEEDUP), "--ekf-delay", "3", *extra)
    p.wait_line(f"sitl {INSTANCE} ready", timeout=60)
    return p


def connect(port):
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                                      autoreconnect=False)
    conn.texts = []
    conn.message_hooks.append(lambda c, m: c.texts.append(m.text) if m.get_type() == "STATUSTEXT" else None)
    assert conn.wait_heartbeat(timeout=30) is not None
    return conn


def wait_msg(conn, mtype, pred=lambda m: True, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=mtype, blocking=True, timeout=0.5)
        if m is not None and m.get_srcSystem() == SYSID and pred(m):
            return m
    raise AssertionError(f"no {mtype} matching within {timeout} s; texts {conn.texts}")


def command(conn, cmd, *params, timeout=20.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(SYSID, 1, cmd, 0, *p)
    return wait_msg(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout).result


def set_mode(conn, mode):
    conn.mav.set_mode_send(SYSID, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
    return wait_msg(conn, "COMMAND_ACK", lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE).result


def wait_text(conn, needle, timeout=30.0):
    end = time.monotonic() + timeout
    while not any(needle in t for t in conn.texts):
        assert time.monotonic() < end, f"no STATUSTEXT with {needle!r}; saw {conn.texts}"
        conn.recv_match(blocking=True, timeout=0.5)


def ftp(conn, seq, opcode, data=b""):
    payload = (FTP_HEADER.pack(seq, 7, opcode, len(data), 0, 0, 0) + data).ljust(251, b"\0")
    conn.mav.file_transfer_protocol_send(0, SYSID, 1, list(payload))
    reply = wait_msg(conn, "FILE_TRANSFER_PROTOCOL", timeout=10)
    head = FTP_HEADER.unpack_from(bytes(reply.payload))
    return head, bytes(reply.payload[FTP_HEADER.size:FTP_HEADER.size + head[3]])


def airborne(conn, alt_m=10.0):
    wait_text(conn, "using GPS", timeout=60)
    assert set_mode(conn, 4) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == M.MAV_RESULT_ACCEPTED
    wait_msg(conn, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > (alt_m - 0.3) * 1000, 60)


def test_ftp_gets_a_nak_at_once_and_the_parameter_list_follows(spawn, free_port):
    sitl(spawn, free_port)
    conn = connect(free_port)
    # MAVProxy's parameter download opens @PARAM/param.pck: an empty filesystem says FileNotFound
    head, data = ftp(conn, 41, FTP_OPEN_RO, b"@PARAM/param.pck")
    assert head[0] == 42 and head[1] == 7 and head[2] == FTP_NAK and head[4] == FTP_OPEN_RO
    assert data == bytes([FTP_ERR_FILE_NOT_FOUND])
    head, data = ftp(conn, 43, FTP_LIST, b"/")
    assert (head[2], head[4], data) == (FTP_NAK, FTP_LIST, bytes([FTP_ERR_FILE_NOT_FOUND]))
    head, _ = ftp(conn, 45, FTP_RESET)
    assert (head[2], head[4]) == (FTP_ACK, FTP_RESET)
    # the fallback: every parameter, typed, after ArduCopter's banner
    t0 = time.monotonic()
    conn.mav.param_request_list_send(SYSID, 1)
    got = {}
    first = wait_msg(conn, "PARAM_VALUE")
    got[first.param_id] = first
    while len(got) < first.param_count:
        m = wait_msg(conn, "PARAM_VALUE", timeout=5)
        got[m.param_id] = m
    # all are sent at once; 3 s is the bound for a whole download with MAVProxy
    assert time.monotonic() - t0 < 3.0
    assert sorted(m.param_index for m in got.values()) == list(range(first.param_count))
    assert any(t.startswith("ArduCopter V4.6.2") for t in conn.texts)


def test_parameters_are_typed_and_clamped_as_ardupilot_stores_them(spawn, free_port):
    sitl(spawn, free_port)
    conn = connect(free_port)

    def read(name):
        conn.mav.param_request_read_send(SYSID, 1, name.encode(), -1)
        return wait_msg(conn, "PARAM_VALUE", lambda m: m.param_id == name)

    def set_(name, value):
        conn.mav.param_set_send(SYSID, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        return wait_msg(conn, "PARAM_VALUE", lambda m: m.param_id == name)

    wp = read("WPNAV_SPEED")
    assert (wp.param_value, wp.param_type) == (1000.0, M.MAV_PARAM_TYPE_REAL32)  # AC_WPNav's 10 m/s
    assert read("RTL_ALT").param_type == M.MAV_PARAM_TYPE_INT32
    assert read("LAND_SPEED").param_type == M.MAV_PARAM_TYPE_INT16
    dd = read("DISARM_DELAY")
    assert (dd.param_value, dd.param_type, dd.param_index) == (10.0, M.MAV_PARAM_TYPE_INT8, 65535)
    # an AP_Int8 stores 300 as 127, and 2.7 as 2 (AP_Param::set_float truncates)
    echo = set_("DISARM_DELAY", 300.0)
    assert (echo.param_value, echo.param_type) == (127.0, M.MAV_PARAM_TYPE_INT8)
    assert set_("DISARM_DELAY", 2.7).param_value == 2.0
    # what our agent sets (a REAL32 PARAM_SET of an integer parameter) lands as the integer
    assert set_("FS_GCS_ENABLE", 5.0).param_value == 5.0
    assert set_("GUID_TIMEOUT", 1.5).param_value == 1.5
    # an unknown name gets no answer: the next PARAM_VALUE is the one asked for after it
    conn.mav.param_set_send(SYSID, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    conn.mav.param_request_read_send(SYSID, 1, b"ANGLE_MAX", -1)
    assert wait_msg(conn, "PARAM_VALUE").param_id == "ANGLE_MAX"


def test_sys_status_fence_and_battery_bits_as_ardupilot_sets_them(spawn, free_port):
    sitl(spawn, free_port)
    conn = connect(free_port)
    fence = M.MAV_SYS_STATUS_GEOFENCE
    st = wait_msg(conn, "SYS_STATUS")
    # FENCE_ENABLE 0: present (FENCE_TYPE's default), not enabled, healthy: no false "fence breach"
    assert st.onboard_control_sensors_present & fence and st.onboard_control_sensors_health & fence
    assert not st.onboard_control_sensors_enabled & fence
    # battery: a full 4S pack (16.8 V open circuit), a small idle current, 100 % remaining
    assert 15_000 < st.voltage_battery < 17_000 and st.current_battery >= 0 and st.battery_remaining == 100
    assert st.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
    # altitude and position control are enabled in GUIDED, not in STABILIZE
    pos = M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    wait_text(conn, "using GPS", timeout=60)
    assert not wait_msg(conn, "SYS_STATUS").onboard_control_sensors_enabled & pos
    assert set_mode(conn, 4) == M.MAV_RESULT_ACCEPTED
    wait_msg(conn, "SYS_STATUS", lambda m: m.onboard_control_sensors_enabled & pos)
    conn.mav.param_set_send(SYSID, 1, b"FENCE_ENABLE", 1.0, M.MAV_PARAM_TYPE_REAL32)
    wait_msg(conn, "SYS_STATUS", lambda m: m.onboard_control_sensors_enabled & fence
             and m.onboard_control_sensors_health & fence)


def test_streams_heartbeat_pause_and_motor_test_in_flight(spawn, free_port):
    sitl(spawn, free_port)
    conn = connect(free_port)
    for stream in (M.MAV_DATA_STREAM_EXTENDED_STATUS, M.MAV_DATA_STREAM_RC_CHANNELS, M.MAV_DATA_STREAM_EXTRA1,
                   M.MAV_DATA_STREAM_EXTRA3, M.MAV_DATA_STREAM_POSITION):
        conn.mav.request_data_stream_send(SYSID, 1, stream, 5, 1)
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000) == M.MAV_RESULT_ACCEPTED
    for mtype in ("RC_CHANNELS", "SERVO_OUTPUT_RAW", "NAV_CONTROLLER_OUTPUT", "MISSION_CURRENT", "VIBRATION",
                  "AHRS", "AHRS2"):
        wait_msg(conn, mtype, timeout=20)
    # on the ground: log list is empty, pause fails with AP's text, the motor test runs and ends
    conn.mav.log_request_list_send(SYSID, 1, 0, 0xFFFF)
    entry = wait_msg(conn, "LOG_ENTRY")
    assert (entry.id, entry.num_logs, entry.last_log_num, entry.size) == (0, 0, 0, 0)
    assert command(conn, M.MAV_CMD_DO_PAUSE_CONTINUE, 0) == M.MAV_RESULT_FAILED
    assert "Failed to pause" in conn.texts
    assert command(conn, M.MAV_CMD_DO_MOTOR_TEST, 2, 1, 1300, 1, 1) == M.MAV_RESULT_ACCEPTED  # motor 2, PWM
    assert "starting motor test" in conn.texts
    wait_msg(conn, "SERVO_OUTPUT_RAW", lambda m: m.servo2_raw == 1300 and m.servo1_raw == 1000)
    wait_text(conn, "finished motor test")
    airborne(conn)
    # ATTITUDE at 50 Hz stamps the stream in simulated time: the last one before the SET_MODE ACK and the
    # last one before the new mode's HEARTBEAT are at most 0.1 s apart (AP measured; the old 1 Hz beat
    # took up to 1 s), whatever the client's lag
    conn.mav.set_mode_send(SYSID, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)
    last, t_cmd, t_hb = 0, None, None
    while t_hb is None:
        m = wait_msg(conn, ["ATTITUDE", "HEARTBEAT", "COMMAND_ACK"])
        if m.get_type() == "ATTITUDE":
            last = m.time_boot_ms
        elif m.get_type() == "COMMAND_ACK" and m.command == M.MAVLINK_MSG_ID_SET_MODE:
            t_cmd = last
        elif m.get_type() == "HEARTBEAT" and m.custom_mode == 5 and t_cmd is not None:
            t_hb = last
    assert t_hb - t_cmd <= 100
    assert set_mode(conn, 4) == M.MAV_RESULT_ACCEPTED
    servo = wait_msg(conn, "SERVO_OUTPUT_RAW")
    assert all(1150 < getattr(servo, f"servo{i}_raw") < 1900 for i in range(1, 5))  # hover thrust, PWM
    assert command(conn, M.MAV_CMD_DO_MOTOR_TEST, 1, 1, 1300, 1, 1) == M.MAV_RESULT_FAILED
    assert "Motor Test: vehicle not landed" in conn.texts
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == M.MAV_RESULT_ACCEPTED
    # a 40 m move north, paused as it starts: it stops (well short: 2.5 m/s^2 from rest covers < 5 m in the
    # ~1 s a slow client takes), then continues to the target
    home = wait_msg(conn, "GLOBAL_POSITION_INT")
    lat = home.lat + int(40.0 / 111_320.0 * 1e7)
    conn.mav.set_position_target_global_int_send(0, SYSID, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0x0DF8, lat,
                                                  home.lon, 10.0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert command(conn, M.MAV_CMD_DO_PAUSE_CONTINUE, 0) == M.MAV_RESULT_ACCEPTED
    t_pause = wait_msg(conn, "LOCAL_POSITION_NED").time_boot_ms
    stopped = wait_msg(conn, "LOCAL_POSITION_NED", lambda m: m.time_boot_ms > t_pause + 8000)
    assert stopped.x < 20.0 and math.hypot(stopped.vx, stopped.vy) < 0.3
    assert command(conn, M.MAV_CMD_DO_PAUSE_CONTINUE, 1) == M.MAV_RESULT_ACCEPTED
    nav = wait_msg(conn, "NAV_CONTROLLER_OUTPUT", lambda m: 5 < m.wp_dist <= 40)
    assert abs(nav.target_bearing) < 5 or abs(nav.target_bearing - 360) < 5  # north
    wait_msg(conn, "LOCAL_POSITION_NED", lambda m: abs(m.x - 40.0) < 1.0, timeout=60)
    a2 = wait_msg(conn, "AHRS2")
    assert abs(a2.roll) < 0.2 and abs(a2.altitude - (home.alt / 1000.0)) < 12.0  # hovering, 10 m up


def test_refusals_say_why_before_the_ack_and_version_is_4_6_2(spawn, free_port):
    sitl(spawn, free_port, "--ekf-delay", "40")
    conn = connect(free_port)

    def refused_with_text(cmd, *params):
        n = len(conn.texts)
        assert command(conn, cmd, *params) in (M.MAV_RESULT_FAILED, M.MAV_RESULT_DENIED)
        return conn.texts[n:]  # texts seen before the ACK

    texts = refused_with_text(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert texts and texts[-1].startswith("Arm: ")  # the command's own text, just before its ACK
    assert refused_with_text(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == ["Takeoff failed: not armed"]
    assert refused_with_text(M.MAV_CMD_DO_SET_MODE, 1, 99) == ["No such mode 99"]
    assert refused_with_text(M.MAV_CMD_DO_SET_MODE, 1, 14) == ["Mode change to FLIP failed: not modelled"]
    assert refused_with_text(M.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 100_000) == ["Message 12345 cannot be streamed"]
    n = len(conn.texts)
    assert set_mode(conn, 99) == M.MAV_RESULT_FAILED and conn.texts[n:] == ["No such mode 99"]
    # the periodic report while disarmed is "PreArm:" (every 30 s simulated, the first at 4 s)
    wait_text(conn, "PreArm: ", timeout=60)
    conn.mav.command_long_send(SYSID, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                               0, 0, 0, 0, 0, 0)
    version = wait_msg(conn, "AUTOPILOT_VERSION")
    assert version.flight_sw_version == (4 << 24) | (6 << 16) | (2 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
    assert not version.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is not installed")
def test_mavproxy_downloads_parameters_at_once_and_sees_no_fence_breach(spawn, free_port, tmp_path):
    sitl(spawn, free_port)
    mp = subprocess.Popen([sys.executable, str(MAVPROXY), "--master", f"tcp:127.0.0.1:{free_port}", "--non-interactive",
                           "--nowait", "--state-basedir", str(tmp_path), "--default-modules", "param,ftp,fence"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, t_detect, t_params = [], None, None
    try:
        end = time.monotonic() + 60
        while t_params is None and time.monotonic() < end:
            line = mp.stdout.readline()
            if not line:
                break
            lines.append(line.strip())
            if "Detected vehicle" in line and t_detect is None:
                t_detect = time.monotonic()
            if re.search(r"Received \d+ parameters", line):
                t_params = time.monotonic()
    finally:
        mp.terminate()
        rest, _ = mp.communicate(timeout=15)
    lines += rest.splitlines()
    assert t_detect is not None and t_params is not None, lines
    # the bound: ArduCopter gave 1397 parameters over MAVFTP in 2 s; FTP's retries took 12.7 s
    assert t_params - t_detect < 3.0, lines
    assert not any("fence breach" in line for line in lines), lines
