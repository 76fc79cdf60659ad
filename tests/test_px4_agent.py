"""The agent flies PX4 through its MAVSDK backend, against `skynet sitl --autopilot px4` over UDP.

As on PX4 SITL's onboard link (the agent's MAVSDK listens, the vehicle sends to it): the backend knows
the autopilot is PX4 from its HEARTBEAT; the start parameters are PX4's (no ArduPilot name, each of which
PX4 would leave unanswered for a timeout); after takeoff (PX4 ends it in AUTO.LOITER) the first target
enters OFFBOARD, flown in AMSL (PX4's relative frame would put it 2 (origin - home) = 3.5 m too high);
hold leaves OFFBOARD for AUTO.LOITER and stays there; a mode a pilot sets from another link is
reported as external and not fought. The pymavlink backend (ArduPilot GUIDED) knows PX4 too, and
refuses to arm it rather than fly it wrongly.
"""

from __future__ import annotations

import asyncio
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from agent.autopilot.base import AutopilotKind, CommandRefused
from agent.autopilot.mavlink import MavlinkAutopilot
from agent.autopilot.mavsdk_backend import MavsdkAutopilot
from agent.config import AgentConfig
from agent.vehicle import set_start_params
from skynet import frames
from skynet.ardupilot import MavResult
from skynet.px4 import Px4Mode

pytestmark = pytest.mark.timeout(240)
SPEEDUP = 4
TAKEOFF_M = 8.0


def px4_sitl(spawn, port, pilot_port):
    p = spawn(sys.executable, "-m", "skynet", "sitl", "--autopilot", "px4", "-I", "0", "--companion-port", str(port),
              "--udp-local-port", "0", "--speedup", str(SPEEDUP), "--ekf-delay", "2",
              "--out", f"udp:127.0.0.1:{pilot_port}")
    p.wait_line("sitl", timeout=60)
    return p


async def until(pred, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, what
        await asyncio.sleep(0.05)


def events(ap) -> list[tuple[str, str]]:
    out = []
    while not ap.mode_events.empty():
        out.append(ap.mode_events.get_nowait())
    return out


async def fly_targets(ap, target_enu, origin, wall_s):
    """Stream targets (ENU about home, m) at 20 Hz for wall_s, as the agent's control loop does."""
    lat, lon, alt = frames.enu_to_geodetic(target_enu, origin)
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        await ap.set_target(float(lat), float(lon), float(alt - origin.alt_amsl_m), None, 0.0)
        await asyncio.sleep(0.05)


async def test_px4_params_offboard_hold_and_external_mode(spawn, free_ports):
    port, pilot_port = free_ports(2)
    px4_sitl(spawn, port, pilot_port)
    pilot = mavutil.mavlink_connection(f"udpin:127.0.0.1:{pilot_port}", source_system=250, source_component=190)
    ap = MavsdkAutopilot()
    try:
        await ap.connect(f"udpin://127.0.0.1:{port}", 20)
        await until(lambda: ap.autopilot_kind is AutopilotKind.PX4, 5, "autopilot kind from the HEARTBEAT")
        t0 = time.monotonic()
        await set_start_params(ap, AgentConfig(uav_id=1, site="s", mission="m"))
        # PX4 echoes an existing parameter in ~2 ms; a missing one costs MAVSDK's timeout and retries
        # (the old ArduPilot names took 6 s on PX4): 2 s is four round trips' worth of slack on a loaded machine
        assert time.monotonic() - t0 < 2.0
        param = ap._session.plugins.param
        assert await param.get_param_float("NAV_DLL_ACT") == 1       # brake -> Hold
        assert await param.get_param_float("COM_OBL_RC_ACT") == 5    # brake -> Hold
        assert await param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)

        st = await ap.wait_ready(60)
        origin = frames.Origin(*st.home)
        assert st.mode == "AUTO.LOITER"
        await ap.arm(30)
        await ap.takeoff(TAKEOFF_M)
        await until(lambda: ap.state.alt_rel_m > TAKEOFF_M - 0.5, 60, "takeoff altitude")
        await until(lambda: ap.state.mode == "AUTO.LOITER", 30, "PX4's hold after takeoff")

        await fly_targets(ap, (0.0, 5.0, TAKEOFF_M), origin, 4.0)   # 16 s simulated for a 5 m move
        assert ap.state.mode == "OFFBOARD"
        here = frames.geodetic_to_enu(ap.state.lat_deg, ap.state.lon_deg, ap.state.alt_amsl_m, origin)
        # the 5 m move flown to within 0.5 m (the position loop's settling); in particular the height is
        # the one asked, not 3.5 m higher as PX4 flies a relative-frame setpoint
        assert abs(here[1] - 5.0) < 0.5 and abs(here[2] - TAKEOFF_M) < 0.5, here
        assert events(ap) == [("AUTO.TAKEOFF", "commanded"), ("AUTO.LOITER", "commanded"), ("OFFBOARD", "commanded")]

        await ap.hold()
        await until(lambda: ap.state.mode == "AUTO.LOITER", 5, "hold")
        await fly_targets(ap, (0.0, 5.0, TAKEOFF_M), origin, 1.0)  # the hold point: stays held
        assert ap.state.mode == "AUTO.LOITER"
        await fly_targets(ap, (0.0, 10.0, TAKEOFF_M), origin, 1.0)  # a target elsewhere: flies it
        await until(lambda: ap.state.mode == "OFFBOARD", 5, "OFFBOARD after the hold")

        # a pilot on another link switches to RTL: reported, and not fought by the next targets
        pilot.wait_heartbeat(timeout=5)
        main, sub = Px4Mode.AUTO_RTL.value
        pilot.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    int(main), int(sub), 0, 0, 0, 0)
        await until(lambda: ap.state.mode == "AUTO.RTL", 5, "the pilot's RTL")
        await fly_targets(ap, (0.0, 10.0, TAKEOFF_M), origin, 1.5)
        assert ap.state.mode == "AUTO.RTL"
        assert ("AUTO.RTL", "external") in events(ap)
        await ap.land()
        await until(lambda: ap.state.mode == "AUTO.LAND", 5, "land")
    finally:
        await ap.close()


async def test_pymavlink_backend_knows_px4_and_refuses_to_fly_it(spawn, free_ports):
    port, pilot_port = free_ports(2)
    px4_sitl(spawn, port, pilot_port)
    ap = MavlinkAutopilot()
    try:
        await ap.connect(f"udpin:127.0.0.1:{port}", 20)
        assert ap.autopilot_kind is AutopilotKind.PX4
        # its arming enters GUIDED, which PX4 does not have: a typed refusal naming the backend to use
        with pytest.raises(CommandRefused, match="mavsdk") as exc:
            await ap.arm(5)
        assert exc.value.result == MavResult.UNSUPPORTED
    finally:
        await ap.close()
