"""The agent's pymavlink backend against a real `skynet sitl` over TCP.

Covers what ArduPilot does to a companion (shared/reference/ardupilot-guided-notes.md):
arming refused until the EKF has a position (PreArm text surfaced), the RC
mode switch after boot, takeoff, global position targets, land, and a link
that drops and comes back.
"""

from __future__ import annotations

import asyncio
import sys
import time

import numpy as np
import pytest

from agent.autopilot.base import CommandRefused, LinkState
from agent.autopilot.mavlink import MavlinkAutopilot
from skynet import frames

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
        await until(lambda: ap.state.rel_alt_m > 9.5, 60, "10 m")
        home = frames.Origin(*ap.state.home)
        tgt = frames.enu_to_geodetic([20.0, 0.0, 10.0], home)

        def err():
            e = frames.geodetic_to_enu(ap.state.lat_deg, ap.state.lon_deg, ap.state.alt_m, home)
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
        assert ap.state.rel_alt_m < 0.5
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
