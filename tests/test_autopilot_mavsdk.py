"""The agent's MAVSDK 4.x backend against a real `skynet sitl` over TCP.

What MAVSDK does against our ArduPilot-flavoured SITL, asserted as it is:
telemetry (position, velocity, attitude, armed, exact custom_mode, battery, home,
health), typed arming refusals before the EKF is ready, arm, takeoff (MAVSDK
switches to GUIDED itself), offboard global position targets, goto_location targets
(MAV_CMD_DO_REPOSITION, AMSL altitude), hold, land, a link that drops and comes
back, photos through the mavlink_direct fallback, and a close() that cannot leave
blocked MAVSDK threads behind.
"""

from __future__ import annotations

import asyncio
import sys
import textwrap
import time

import numpy as np
import pytest

from agent.autopilot.base import CommandRefused, CommandTimeout, LinkState, NotConnected
from skynet.ardupilot import mode_name
from agent.autopilot.mavsdk_backend import MavsdkAutopilot, MavsdkCommandRefused, to_mavsdk_url
from skynet import frames

pytestmark = pytest.mark.timeout(240)
SPEEDUP = 8
HOME = (-35.363261, 149.165230, 584.0)  # skynet sitl's default home


def sitl(spawn, port, *extra):
    p = spawn(sys.executable, "-m", "skynet", "sitl", "-I", "43", "--port", str(port), "--speedup", str(SPEEDUP),
              *extra)
    p.wait_line("sitl", timeout=60)
    return p


# A `skynet sitl` whose vehicle has a camera that writes one small file per capture
# (skynet sitl itself has no camera option yet).
_SITL_WITH_CAMERA = textwrap.dedent("""
    import argparse, pathlib, sys
    from sitl import cli
    from sitl.mavlink import CaptureResult, serve
    from sitl.sitl_command import build_vehicle
    port, out = int(sys.argv[1]), pathlib.Path(sys.argv[2])
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["sitl", "-I", "44", "--port", str(port), "--speedup", "%d"])
    class FileCamera:
        def capture(self, index, t_ns, pos_enu_m, att_rpy_rad, lat_deg, lon_deg, alt_m):
            path = out / f"IMG_{index:04d}.txt"
            path.write_text(f"{t_ns} {lat_deg} {lon_deg} {alt_m}")
            return CaptureResult(str(path), (0.0, 0.0, 0.0, 1.0))
    vehicle = build_vehicle(args, camera_factory=lambda a, home, i: FileCamera())
    sys.exit(serve(vehicle, port=port, instance=44, speedup=%d))
""" % (SPEEDUP, SPEEDUP))


# close() while MAVSDK requests are still blocked on a dead link: Mavsdk.destroy() must
# wait for them, or their executor threads never return and the process cannot exit.
_CLOSE_WHILE_BLOCKED = textwrap.dedent("""
    import asyncio, subprocess, sys
    from agent.autopilot.base import LinkState
    from agent.autopilot.mavsdk_backend import MavsdkAutopilot
    port = int(sys.argv[1])
    async def main():
        sitl = subprocess.Popen([sys.executable, "-m", "skynet", "sitl", "-I", "45", "--port", str(port),
                                 "--speedup", "8"], stdout=subprocess.PIPE, text=True)
        sitl.stdout.readline()
        ap = MavsdkAutopilot()
        await ap.connect(f"tcp:127.0.0.1:{port}", 20)
        sitl.kill()
        sitl.wait()
        ap._set_link(LinkState.CONNECTED)  # before MAVSDK notices: the requests go out and block
        calls = [asyncio.create_task(ap.land()), asyncio.create_task(ap.takeoff(3.0))]
        await asyncio.sleep(0.3)
        for c in calls:
            c.cancel()
        await ap.close()
        print("closed", flush=True)
    asyncio.run(main())
    print("exited", flush=True)
""")


async def until(pred, timeout_s, what):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"{what} not within {timeout_s} s")
        await asyncio.sleep(0.05)


def enu_error(ap, home, target_enu):
    st = ap.state
    e = frames.geodetic_to_enu(st.lat_deg, st.lon_deg, st.alt_amsl_m, home)
    return float(np.linalg.norm(e - np.asarray(target_enu)))


async def fly_to(ap, home, target_enu, timeout_s=60.0):
    lat, lon, _ = frames.enu_to_geodetic(list(target_enu), home)
    t0 = time.monotonic()
    while enu_error(ap, home, target_enu) > 0.5:
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"not within 0.5 m of {target_enu} after {timeout_s} s "
                                 f"(error {enu_error(ap, home, target_enu):.2f} m)")
        await ap.set_target(float(lat), float(lon), float(target_enu[2]), (0.0, 0.0, 0.0), 0.0)
        await asyncio.sleep(0.1)


async def take_off(ap, alt_m=10.0):
    await ap.wait_ready(60)
    await ap.arm(60)
    assert ap.state.armed
    await ap.takeoff(alt_m)
    await until(lambda: ap.state.alt_rel_m > alt_m - 0.5, 60, f"{alt_m} m")
    # MAVSDK's ArduPilot takeoff switched to GUIDED (its FlightMode.OFFBOARD) first
    assert ap.state.mode == "GUIDED" and ap.state.custom_mode == 4


def test_url_mapping():
    assert to_mavsdk_url("tcp:127.0.0.1:5760") == "tcpout://127.0.0.1:5760"
    assert to_mavsdk_url("udpin:0.0.0.0:14550") == "udpin://0.0.0.0:14550"
    assert to_mavsdk_url("serial:///dev/ttyUSB0:57600") == "serial:///dev/ttyUSB0:57600"
    for bad in ("tcp:127.0.0.1", "udp:1.2.3.4:5", "tcp:host:port"):
        with pytest.raises(ValueError):
            to_mavsdk_url(bad)


async def test_connect_without_vehicle_raises_not_connected(free_port):
    ap = MavsdkAutopilot()
    try:
        with pytest.raises(NotConnected):
            await ap.connect(f"tcp:127.0.0.1:{free_port}", 2.0)
        with pytest.raises(NotConnected):
            await ap.takeoff(5.0)
    finally:
        await ap.close()
    assert ap.link_state is LinkState.CLOSED


async def test_telemetry_refusal_then_takeoff_target_hold_land(spawn, free_port):
    sitl(spawn, free_port, "--ekf-delay", "20")
    ap = MavsdkAutopilot()
    await ap.connect(f"tcp:127.0.0.1:{free_port}", 20)
    try:
        assert ap.link_state is LinkState.CONNECTED and ap.is_ardupilot
        # telemetry arrives (MAVSDK asked for the streams with SET_MESSAGE_INTERVAL)
        first = await asyncio.wait_for(anext(ap.telemetry()), 20)
        await until(lambda: ap.state.custom_mode >= 0 and abs(ap.state.lat_deg - HOME[0]) < 1e-4, 20,
                    "position and HEARTBEAT mode")
        st = ap.state
        assert st.t_mono_ns >= first.t_mono_ns
        assert abs(st.lon_deg - HOME[1]) < 1e-4 and abs(st.alt_amsl_m - HOME[2]) < 1.0 and abs(st.alt_rel_m) < 0.5
        assert not st.armed and st.mode == mode_name(st.custom_mode)
        assert abs(st.att_rpy_rad[0]) < 0.1 and abs(st.att_rpy_rad[1]) < 0.1
        assert 0.0 < st.battery_pct <= 100.0 and st.battery_v > 10.0
        assert not st.position_ok  # the EKF has no position for 20 simulated seconds

        # before the EKF is ready ArduPilot refuses to arm: typed, with MAVSDK's result and the refusal's
        # text ("Arm: ..." for the request, "PreArm: ..." in the periodic report)
        with pytest.raises(MavsdkCommandRefused) as ei:
            await ap.arm(timeout_s=1.5, require_ready=False)
        assert ei.value.command == 400 and ei.value.result != 0
        assert ei.value.text.startswith(ei.value.mavsdk_result)
        assert any(t.startswith(("Arm: ", "PreArm: ")) for t in ap.texts)

        st = await ap.wait_ready(60)
        assert st.position_ok and st.home is not None
        assert abs(st.home[0] - HOME[0]) < 1e-5 and abs(st.home[2] - HOME[2]) < 0.5
        await take_off(ap, 10.0)

        home = frames.Origin(*ap.state.home)
        await fly_to(ap, home, (20.0, 0.0, 10.0))
        assert ap.stats["vel_ff_dropped"] > 0  # offboard's global setpoint carries no velocity

        await ap.hold()  # a target at the current position, still GUIDED
        here = frames.geodetic_to_enu(ap.state.lat_deg, ap.state.lon_deg, ap.state.alt_amsl_m, home)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:
            assert enu_error(ap, home, here) < 1.0
            await asyncio.sleep(0.1)
        assert ap.state.mode == "GUIDED"

        await ap.land()
        await until(lambda: ap.state.mode == "LAND", 10, "mode LAND")
        await until(lambda: not ap.state.armed, 90, "landed and disarmed")
        assert ap.state.alt_rel_m < 0.5
        assert enu_error(ap, home, (here[0], here[1], 0.0)) < 2.0  # landed where it held
    finally:
        await ap.close()


async def test_goto_location_then_rtl(spawn, free_port):
    """action.goto_location: MAV_CMD_DO_REPOSITION, AMSL altitude from the home altitude; then RTL."""
    sitl(spawn, free_port)
    ap = MavsdkAutopilot(setpoints="goto")
    await ap.connect(f"tcp:127.0.0.1:{free_port}", 20)
    try:
        await take_off(ap, 8.0)
        home = frames.Origin(*ap.state.home)
        # 8 m above home only if alt_rel_m + home AMSL was converted right (the SITL subtracts its home)
        await fly_to(ap, home, (0.0, 15.0, 8.0))
        await fly_to(ap, home, (-10.0, 5.0, 12.0))
        assert ap.state.mode == "GUIDED"
        await ap.rtl()  # action.return_to_launch: mode RTL, back over home, lands
        await until(lambda: ap.state.mode == "RTL", 10, "mode RTL")
        await until(lambda: not ap.state.armed, 120, "returned, landed and disarmed")
        assert enu_error(ap, home, (0.0, 0.0, 0.0)) < 2.0
    finally:
        await ap.close()


async def test_reconnects_after_the_link_drops(spawn, free_port):
    p = sitl(spawn, free_port)
    ap = MavsdkAutopilot()
    await ap.connect(f"tcp:127.0.0.1:{free_port}", 20)
    try:
        await ap.wait_ready(60)
        p.kill()
        await until(lambda: ap.link_state is LinkState.DISCONNECTED, 30, "link seen down")
        with pytest.raises(NotConnected):
            await ap.land()
        sitl(spawn, free_port)
        await until(lambda: ap.link_state is LinkState.CONNECTED, 30, "link back up")
        assert ap.stats["reconnects"] == 1
        # the new vehicle streams position again only because the rates were asked for again
        t_back = time.monotonic_ns()
        await until(lambda: ap.state.t_mono_ns > t_back and ap.state.position_ok, 30, "fresh position")
        await ap.wait_ready(30)
    finally:
        await ap.close()


async def test_photos_through_mavlink_direct(spawn, free_port, tmp_path):
    p = spawn(sys.executable, "-c", _SITL_WITH_CAMERA, str(free_port), str(tmp_path))
    p.wait_line("sitl", timeout=60)
    ap = MavsdkAutopilot()
    await ap.connect(f"tcp:127.0.0.1:{free_port}", 20)
    try:
        await ap.wait_ready(60)
        photos = ap.photos()
        for i in range(2):
            await ap.trigger_camera(i)
            ev = await asyncio.wait_for(anext(photos), 20)
            assert ev.ok and ev.index == i
            assert ev.file_url.endswith(f"IMG_{i:04d}.txt")
            assert abs(ev.lat_deg - HOME[0]) < 1e-4 and abs(ev.alt_amsl_m - HOME[2]) < 1.0
            assert ev.quat_wxyz == (1.0, 0.0, 0.0, 0.0)
            assert abs(ev.t_utc_ns - time.time_ns()) < 3600e9
            stamp = (tmp_path / f"IMG_{i:04d}.txt").read_text().split()[0]
            assert int(stamp) // 1000 == ev.t_utc_ns // 1000
    finally:
        await ap.close()


async def test_params_and_camera_refused_without_a_camera(spawn, free_port):
    sitl(spawn, free_port)
    ap = MavsdkAutopilot()
    await ap.connect(f"tcp:127.0.0.1:{free_port}", 20)
    try:
        # what the agent sets at start (FS_GCS_*), read back through MAVSDK's param plugin
        assert await ap.set_param("FS_GCS_TIMEOUT", 7.5) == 7.5
        assert await ap._param.get_param_float("FS_GCS_TIMEOUT") == pytest.approx(7.5)
        await ap.set_param("FS_GCS_ENABLE", 1)
        # an INT8 on ArduCopter 4.6 (and our SITL): read back as the integer it is
        assert await ap._param.get_param_int("FS_GCS_ENABLE") == 1
        with pytest.raises(CommandTimeout):  # never echoed: MAVSDK's retries run out
            await ap.set_param("NO_SUCH_PARAM", 1.0)
        # skynet sitl without a camera answers IMAGE_START_CAPTURE (sent via mavlink_direct) UNSUPPORTED
        with pytest.raises(CommandRefused) as ei:
            await ap.trigger_camera(0)
        assert ei.value.command == 2000 and ei.value.result == 3
    finally:
        await ap.close()


def test_close_waits_for_blocked_requests_then_the_process_exits(spawn, free_port):
    p = spawn(sys.executable, "-c", _CLOSE_WHILE_BLOCKED, str(free_port))
    p.wait_line("closed", timeout=90)
    p.wait_line("exited", timeout=30)
    assert p.popen.wait(30) == 0
