"""`skynet sitl --autopilot px4` speaks PX4's dialect (/work/shared/reference/px4-offboard-notes.md).

The mode encoding and the takeoff rules on the pure vehicle; over a real UDP socket with pymavlink, as
a companion on PX4 SITL's onboard link: the HEARTBEAT and AUTOPILOT_VERSION, PX4 parameter names only,
OFFBOARD refused without a setpoint stream and accepted with one, and what setpoint loss does
(COM_OBL_RC_ACT: the default descent reported as POSCTL, or Hold, and back to OFFBOARD when the
setpoints return).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from skynet.ardupilot import MavResult
from skynet.px4 import MAV_AUTOPILOT_PX4, Px4Mode
from sitl.px4_vehicle import PX4_DEFAULT_PARAMS, Px4Vehicle
from sitl.sim import SimConfig
from sitl.vehicle_config import VehicleConfig

pytestmark = pytest.mark.timeout(180)
#: Simulated seconds per wall second. COM_OF_LOSS_T = 1 s simulated is 0.25 s of wall clock: the test
#: streams setpoints every 0.05 s wall (0.2 s simulated), five per loss window
SPEEDUP = 4
SETPOINT_PERIOD_WALL_S = 0.05
#: The takeoff height (m above home) set through MIS_TAKEOFF_ALT
TAKEOFF_M = 5.0


def test_custom_mode_encoding_matches_px4():
    # values measured on PX4 v1.15 (notes section 1)
    assert Px4Mode.OFFBOARD.custom_mode == 393216
    assert Px4Mode.AUTO_LOITER.custom_mode == 50593792
    assert Px4Mode.AUTO_TAKEOFF.custom_mode == 33816576
    assert Px4Mode.AUTO_RTL.custom_mode == 84148224
    assert Px4Mode.AUTO_LAND.custom_mode == 100925440
    assert Px4Mode.POSCTL.custom_mode == 196608
    for m in Px4Mode:
        assert Px4Mode.of_custom_mode(m.custom_mode) is m
    assert Px4Mode.AUTO_LOITER.label == "AUTO.LOITER"


def _vehicle(**params) -> Px4Vehicle:
    v = Px4Vehicle(VehicleConfig(ekf_delay_s=1.0, params=tuple(params.items())), SimConfig(imu_noise=False),
                   np.random.default_rng(0))
    v.advance(1.5)
    return v


def test_takeoff_is_amsl_and_ends_in_loiter():
    v = _vehicle()
    assert v.px4_mode is Px4Mode.AUTO_LOITER          # PX4 boots in AUTO.LOITER
    assert v.takeoff_command(math.nan) is MavResult.ACCEPTED   # disarmed: ACCEPTED, no arming
    assert v.px4_mode is Px4Mode.AUTO_TAKEOFF and not v.armed
    assert v.arm() is MavResult.ACCEPTED
    # 10 meant as relative is far below home's AMSL: accepted, stays on the ground
    assert v.takeoff_command(10.0) is MavResult.ACCEPTED
    v.advance(2.0)
    assert v.sim.pos_enu_m[2] < 0.1
    assert v.takeoff_command(v.home_alt_amsl_m + 8.0) is MavResult.ACCEPTED
    v.advance(20.0)
    assert v.px4_mode is Px4Mode.AUTO_LOITER
    # within TAKEOFF_DONE_M of the AMSL altitude asked, and the shaper's settling
    assert abs(v.sim.pos_enu_m[2] - 8.0) < 0.5


def test_relative_frame_is_biased_as_measured():
    v = _vehicle()
    # achieved = requested + 2 (origin alt - home alt); measured 20 -> 22.1 m with the origin 1.74 m up
    assert v.relative_frame_bias_m == pytest.approx(2 * 1.74)
    assert v.origin_alt_amsl_m == pytest.approx(v.home_alt_amsl_m + 1.74)


def test_ardupilot_parameters_are_absent():
    v = _vehicle()
    assert "FS_GCS_ENABLE" not in v.mav_params and "GUID_TIMEOUT" not in v.mav_params
    assert set(PX4_DEFAULT_PARAMS) <= set(v.mav_params)
    assert not v.set_param("FS_GCS_ENABLE", 1)


# ------------------------------------------------------------------ over a UDP socket
def px4_sitl(spawn, port, *extra):
    p = spawn(sys.executable, "-m", "skynet", "sitl", "--autopilot", "px4", "-I", "0", "--companion-port", str(port),
              "--udp-local-port", "0", "--speedup", str(SPEEDUP), "--ekf-delay", "2", *extra)
    p.wait_line("sitl", timeout=60)
    return p


def companion(port):
    """pymavlink as MAVSDK is on PX4's onboard link: listening, the vehicle sends to us."""
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=195)


def heartbeat(m, timeout=5.0):
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout)
    assert hb is not None, "no HEARTBEAT"
    return hb


def command(m, cmd, *params, timeout=3.0):
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == cmd:
            return ack.result
    raise AssertionError(f"no COMMAND_ACK for {cmd}")


def set_mode(m, mode: Px4Mode):
    main, sub = mode.value
    return command(m, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(main), int(sub))


def wait_mode(m, mode: Px4Mode, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        hb = heartbeat(m)
        if hb.custom_mode == mode.custom_mode:
            return hb
    raise AssertionError(f"mode {mode.label} not reached within {timeout_s} s")


def param(m, name, timeout=1.0):
    m.mav.param_request_read_send(1, 1, name.encode(), -1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if pv is not None and pv.param_id == name:
            return pv.param_value
    return None


def airborne(m):
    """Arm (retrying until ready) and take off to TAKEOFF_M; returns once in AUTO.LOITER up there."""
    m.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", TAKEOFF_M, M.MAV_PARAM_TYPE_REAL32)
    deadline = time.monotonic() + 30
    while command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) != MavResult.ACCEPTED:
        assert time.monotonic() < deadline, "never armed"
        time.sleep(0.2)
    assert command(m, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == MavResult.ACCEPTED
    wait_mode(m, Px4Mode.AUTO_TAKEOFF, 5)
    wait_mode(m, Px4Mode.AUTO_LOITER, 30)


def setpoint(m, alt_amsl_m):
    pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
    m.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_INT, 0x0DF8, pos.lat, pos.lon,
                                              alt_amsl_m, 0, 0, 0, 0, 0, 0, 0, 0)


def latest_rel_alt_m(m) -> float:
    """The newest GLOBAL_POSITION_INT's height above home (m): the socket's backlog read first."""
    last = None
    while (msg := m.recv_match(type="GLOBAL_POSITION_INT", blocking=False)) is not None:
        last = msg
    last = last or m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
    return last.relative_alt / 1000


def stream_for(m, wall_s, alt_amsl_m):
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        setpoint(m, alt_amsl_m)
        time.sleep(SETPOINT_PERIOD_WALL_S)


def test_heartbeat_version_and_parameters_over_udp(spawn, free_port):
    px4_sitl(spawn, free_port)
    m = companion(free_port)
    hb = heartbeat(m)
    assert (hb.type, hb.autopilot, hb.base_mode) == (M.MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, 0x1D)
    assert hb.custom_mode == Px4Mode.AUTO_LOITER.custom_mode
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    m.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    ver = m.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3)
    assert (ver.flight_sw_version, ver.capabilities) == (0x010F0400, 0xE8FF)
    assert param(m, "COM_OF_LOSS_T") == pytest.approx(1.0)
    assert param(m, "NAV_DLL_ACT") == 0
    # PX4 has no FS_GCS_ENABLE and does not answer for it (ArduPilot's name, asked as the old agent did)
    assert param(m, "FS_GCS_ENABLE") is None


def test_offboard_needs_setpoints_and_its_loss_descends(spawn, free_port):
    px4_sitl(spawn, free_port)
    m = companion(free_port)
    home = m.recv_match(type="HOME_POSITION", blocking=True, timeout=10)
    airborne(m)
    assert set_mode(m, Px4Mode.OFFBOARD) == MavResult.TEMPORARILY_REJECTED  # no setpoint yet
    alt_amsl_m = home.altitude / 1000 + TAKEOFF_M
    stream_for(m, 0.3, alt_amsl_m)
    assert set_mode(m, Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    stream_for(m, 1.0, alt_amsl_m)
    hb = heartbeat(m)
    assert hb.custom_mode == Px4Mode.OFFBOARD.custom_mode and hb.base_mode == 0x91
    # setpoints stop: after COM_OF_LOSS_T (0.25 s wall) the default COM_OBL_RC_ACT 0 without RC descends,
    # reported as POSCTL with system_status CRITICAL (5)
    hb = wait_mode(m, Px4Mode.POSCTL, 3)
    assert hb.system_status == M.MAV_STATE_CRITICAL
    z0 = latest_rel_alt_m(m)
    time.sleep(1.0)  # 4 s simulated at MPC_LAND_SPEED 0.7 m/s: ~2.8 m lower
    assert z0 - latest_rel_alt_m(m) > 1.5


def test_offboard_loss_with_hold_action_then_setpoints_return(spawn, free_port):
    px4_sitl(spawn, free_port, "--param", "COM_OBL_RC_ACT=5")
    m = companion(free_port)
    home = m.recv_match(type="HOME_POSITION", blocking=True, timeout=10)
    airborne(m)
    alt_amsl_m = home.altitude / 1000 + TAKEOFF_M
    stream_for(m, 0.3, alt_amsl_m)
    assert set_mode(m, Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    stream_for(m, 0.5, alt_amsl_m)
    wait_mode(m, Px4Mode.AUTO_LOITER, 3)       # Hold after the loss
    stream_for(m, 0.5, alt_amsl_m)
    wait_mode(m, Px4Mode.OFFBOARD, 3)          # still intended: fresh setpoints bring it back
