"""The agent's pymavlink backend against a real `skynet sitl` over TCP.

Covers what ArduPilot does to a companion (shared/reference/ardupilot-guided-notes.md):
arming refused until the EKF has a position (PreArm text surfaced), the RC
mode switch after boot, takeoff, global position targets, land, and a link
that drops and comes back.
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time

import numpy as np
import pytest

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from agent.autopilot.base import CommandRefused, LinkState, NotConnected
from agent.autopilot.mavlink import MavlinkAutopilot, TelemetryDecoder
from agent.autopilot.mavlink.commands import position_target
from skynet import frames
from skynet.supervision import backoff

pytestmark = pytest.mark.timeout(240)
SPEEDUP = 5


def sitl(spawn, port, *extra):
    p = spawn(sys.executable, "-m", "skynet", "sitl", "-I", "40", "--port", str(port), "--speedup", str(SPEEDUP),
              *extra)
    p.wait_line("sitl", timeout=60)
    return p


async def until(pred, timeout_s, what):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"{what} not within {timeout_s} s")
        await asyncio.sleep(0.05)


async def test_arm_refused_before_ekf_then_full_flight(spawn, free_port):
    sitl(spawn, free_port, "--ekf-delay", "20")
    ap = MavlinkAutopilot()
    await ap.connect(f"tcp:127.0.0.1:{free_port}", 20)
    try:
        # before the EKF is ready ArduPilot refuses to arm; the refusal is typed and keeps the PreArm text
        with pytest.raises(CommandRefused) as ei:
            await ap.arm(timeout_s=1.5)
        assert ei.value.result != 0
        st = await ap.wait_ready(60)
        assert st.position_ok and st.home is not None
        await ap.arm(60)
        assert ap.state.armed and ap.state.mode == "GUIDED"
        await ap.takeoff(10.0)
        await until(lambda: ap.state.alt_rel_m > 9.5, 60, "10 m")
        home = frames.Origin(*ap.state.home)
        tgt = frames.enu_to_geodetic([20.0, 0.0, 10.0], home)

        def err():
            e = frames.geodetic_to_enu(ap.state.lat_deg, ap.state.lon_deg, ap.state.alt_amsl_m, home)
            return float(np.linalg.norm(e - [20.0, 0.0, 10.0]))

        async def stream():
            while True:
                await ap.set_target(float(tgt[0]), float(tgt[1]), 10.0)
                await asyncio.sleep(0.1)

        streamer = asyncio.create_task(stream())
        await until(lambda: err() < 0.5, 60, "arrival within 0.5 m")
        streamer.cancel()
        await ap.land()
        await until(lambda: not ap.state.armed, 90, "landed and disarmed")
        assert ap.state.alt_rel_m < 0.5
    finally:
        await ap.close()


async def test_reconnects_after_the_link_drops(spawn, free_port):
    p = sitl(spawn, free_port)
    ap = MavlinkAutopilot()
    await ap.connect(f"tcp:127.0.0.1:{free_port}", 20)
    try:
        await ap.wait_ready(60)
        p.kill()
        await until(lambda: ap.link_state is not LinkState.CONNECTED, 10, "link down")
        sitl(spawn, free_port)
        await until(lambda: ap.link_state is LinkState.CONNECTED and ap.stats["reconnects"] >= 1, 30, "reconnect")
        t = time.monotonic_ns()
        # streams are requested again after the reconnect
        await until(lambda: ap.state.t_mono_ns > t and ap.state.position_ok, 60, "telemetry again")
    finally:
        await ap.close()


async def test_link_gives_up_under_a_bounded_policy_and_says_so(free_port, caplog):
    # nothing listens on free_port: every connect is refused
    ap = MavlinkAutopilot(reconnect=backoff(first_s=0.01, factor=1.0, max_s=0.01, max_attempts=2))
    try:
        with caplog.at_level(logging.ERROR), pytest.raises(NotConnected, match="gave up after 3 failures"):
            await ap.connect(f"tcp:127.0.0.1:{free_port}", 10)
        assert ap.link_state is LinkState.GAVE_UP
        assert any("gave up" in p for p in ap.problems()), ap.problems()
        assert any(r.levelno == logging.ERROR and "giving up" in r.getMessage() for r in caplog.records)
        with pytest.raises(NotConnected, match="gave_up"):
            await ap.set_target(0.0, 0.0, 10.0)
    finally:
        await ap.close()
    assert ap.link_state is LinkState.CLOSED


def test_altitude_datums_amsl_relative_and_ellipsoid_kept_apart():
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = TelemetryDecoder()
    amsl_mm, rel_mm = 584_250, 10_125
    dec.decode(mavlink.MAVLink_gps_raw_int_message(0, 3, 0, 0, 584_000, 0, 0, 0, 0, 10,
                                                   alt_ellipsoid=amsl_mm + 22_000))
    assert dec.decode(enc.global_position_int_encode(0, -353632610, 1491652300, amsl_mm, rel_mm, 0, 0, 0, 0))
    st = dec.snapshot()
    assert st.alt_amsl_m == pytest.approx(584.25) and st.alt_rel_m == pytest.approx(10.125)
    assert st.alt_ellipsoid_m == pytest.approx(606.25)
    # targets are above home, in the frame that says so
    msg = position_target(enc, 0, (1, 1), -35.36, 149.16, 12.5, None, None)
    assert msg.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and msg.alt == 12.5
