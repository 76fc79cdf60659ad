"""A neighbour whose state stops while its liveliness token stays, end to end.

A real `skynet agent` (uav1) flies a real `skynet sitl` through the one-UAV plan of
tests/data/mission-solo.toml, with members [1, 3]: uav3 is a fake peer, the test's own mesh
session, which declares uav3's liveliness token and publishes uav3 states (its progress mirrors
uav1's, so the shared progress runs). Mid-formation the fake stops publishing but keeps its token:
a silent member whose link is up (a hung agent, a dead radio behind a live router). The agent must
judge it by its state (failsafe ``stale_s``), not by the token, and hold; after ``hold_timeout_s``
it does what ``after_hold`` says: fly on without uav3 ("continue") or land ("land").
Checked from uav1's own UavStatus on the mesh and, for the hold itself, from the vehicle's
telemetry (its UavState): it stops along the path.
"""

from __future__ import annotations

import asyncio
import contextlib
import pathlib
import signal
import sys
import time

import numpy as np
import pytest

from skynet import frames, keys, messages
from skynet.mesh import Mesh, MeshConfig, Mode, QoS

ROOT = pathlib.Path(__file__).resolve().parent
SPEEDUP = 4.0
STALE_S = 1.0          # [failsafe] stale_s: a state older than this is a lost member (the default)
HOLD_TIMEOUT_S = 4.0   # [failsafe] hold_timeout_s, short for the test (20 s by default)
STATUS_PERIOD_S = 0.5  # the agent's UavStatus comes at 2 Hz: each phase change is seen up to this late
SLACK_S = 1.5          # mesh latency, the 25 Hz control tick and this shared 2-core machine's scheduling
pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


@pytest.fixture(scope="module")
def plan():
    from rcu.planning.pipeline import plan_mission
    from skynet.mission import load_mission

    p = plan_mission(load_mission(ROOT / "data" / "mission-solo.toml"))
    assert p.feasible and p.uav_ids == (1,)
    return p


def toml(d: dict) -> str:
    from loopback.toml_writer import toml_text

    return toml_text(d)


class FakeUav3:
    """uav3 on the mesh: its liveliness token, and states at 25 Hz until :meth:`silence`."""

    def __init__(self, mesh: Mesh, site: str) -> None:
        self.mesh, self.site = mesh, site
        self.token = mesh.token(keys.alive(site, "uav", 3))
        self.progress_s = 0.0          # uav1's, as last heard
        self.sending = True
        self.last_sent_s = time.monotonic()
        self.tasks = [asyncio.create_task(self._mirror()), asyncio.create_task(self._publish())]

    async def _mirror(self) -> None:
        async with self.mesh.subscribe(keys.uav_state(self.site, 1), QoS.STATE) as sub:
            async for s in sub:
                self.progress_s = max(0.0, messages.UavState.decode(s.payload).progress_s)

    async def _publish(self) -> None:
        pub = self.mesh.publisher(keys.uav_state(self.site, 3), QoS.STATE)
        seq = 0
        while self.sending:
            seq += 1
            pub.put(messages.UavState(
                sender="uav3", seq=seq, t_ns=time.time_ns(), uav_id=3, pos_enu_m=(0.0, 15.0, 4.0),
                lat_deg=0.0, lon_deg=0.0, alt_amsl_m=588.0, vel_enu_mps=(0.0, 0.0, 0.0),
                att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True, battery_pct=90.0, battery_v=16.0,
                progress_s=self.progress_s).encode())
            self.last_sent_s = time.monotonic()
            await asyncio.sleep(0.04)

    def silence(self) -> float:
        """Stop the states (the token stays); the time of the last one sent (monotonic s)."""
        self.sending = False
        return self.last_sent_s

    async def close(self) -> None:
        self.sending = False
        for t in self.tasks:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t


class Uav1:
    """uav1's newest status and states, from the mesh, with the time each phase was first seen."""

    def __init__(self, mesh: Mesh, site: str) -> None:
        self.status: messages.UavStatus | None = None
        self.phase_seen: list[tuple[float, messages.Phase]] = []
        self.states: list[tuple[float, np.ndarray, str]] = []
        self.tasks = [asyncio.create_task(self._status(mesh, site)), asyncio.create_task(self._state(mesh, site))]

    async def _status(self, mesh, site) -> None:
        async with mesh.subscribe(keys.uav_status(site, 1), QoS.CONTROL) as sub:
            async for s in sub:
                self.status = messages.UavStatus.decode(s.payload)
                if not self.phase_seen or self.phase_seen[-1][1] is not self.status.phase:
                    self.phase_seen.append((time.monotonic(), self.status.phase))

    async def _state(self, mesh, site) -> None:
        async with mesh.subscribe(keys.uav_state(site, 1), QoS.STATE) as sub:
            async for s in sub:
                st = messages.UavState.decode(s.payload)
                self.states.append((time.monotonic(), np.array(st.pos_enu_m), st.mode))

    async def until(self, pred, timeout_s: float, what: str) -> float:
        t0 = time.monotonic()
        while not (self.status is not None and pred(self.status)):
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(f"{what} not within {timeout_s} s; phases {self.phase_seen}, "
                                     f"health {self.status and self.status.health!r}")
            await asyncio.sleep(0.05)
        return time.monotonic()

    def first_seen(self, phase: messages.Phase, after_s: float) -> float:
        return next(t for t, p in self.phase_seen if p is phase and t >= after_s)

    async def close(self) -> None:
        for t in self.tasks:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t


@pytest.mark.parametrize("after_hold,then", [("continue", messages.Phase.FORMATION),
                                            ("land", messages.Phase.LAND)])
async def test_silent_neighbour_with_live_token_holds_then_after_hold(after_hold, then, spawn, free_ports,
                                                                      tmp_path, plan):
    sitl_port, agent_port, gcs_port = free_ports(3)
    lat, lon, alt = frames.enu_to_geodetic(plan.uav(1).takeoff, frames.Origin.from_seq(plan.origin))
    sitl = spawn(sys.executable, "-m", "skynet", "sitl", "-I", "72", "--port", str(sitl_port), "--speedup",
                 str(SPEEDUP), "--ekf-delay", "2", f"--home={lat:.9f},{lon:.9f},{alt:.3f},0")
    sitl.wait_line("sitl", 60)
    (tmp_path / "plan.json").write_text(plan.to_json())
    cfg = {"uav_id": 1, "site": plan.site, "mission": plan.mission_id, "members": [1, 3],
           "plan_file": str(tmp_path / "plan.json"), "autopilot": {"url": f"tcp:127.0.0.1:{sitl_port}"},
           "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{agent_port}"],
                    "connect": [f"tcp/127.0.0.1:{gcs_port}"]},
           "photos": {"queue_dir": str(tmp_path / "queue")}, "log": {"dir": str(tmp_path / "logs")},
           # uav3 has no slot in this plan: uav1 starts the formation once it is at its own
           "flight": {"time_scale": SPEEDUP, "wait_all_at_slot": False},
           "failsafe": {"stale_s": STALE_S, "hold_timeout_s": HOLD_TIMEOUT_S, "after_hold": after_hold}}
    (tmp_path / "agent.toml").write_text(toml(cfg))
    gcs = MeshConfig(mode=Mode.PEER, listen=(f"tcp/127.0.0.1:{gcs_port}",), connect=(f"tcp/127.0.0.1:{agent_port}",))
    async with Mesh.open(gcs) as mesh:
        fake = FakeUav3(mesh, plan.site)
        agent = spawn(sys.executable, "-m", "skynet", "agent", "--config", str(tmp_path / "agent.toml"))
        await agent.await_line("agent uav1 ready", 90)
        uav1 = Uav1(mesh, plan.site)
        try:
            cmd = messages.Command(sender="gcs", seq=1, t_ns=time.time_ns(), uav_id=1,
                                   action=messages.CommandAction.TAKEOFF)
            reply = messages.CommandReply.decode(await mesh.request(keys.uav_cmd(plan.site, 1), cmd.encode(),
                                                                    timeout=60))
            assert reply.accepted, reply.message
            # flying the formation with uav3 heard: no hold so far (the fake's states keep it a member)
            await uav1.until(lambda s: s.phase is messages.Phase.FORMATION and s.progress_s > 1.0, 120,
                             "formation under way")
            assert messages.Phase.HOLD not in [p for _t, p in uav1.phase_seen], uav1.phase_seen
            t_last = fake.silence()
            t_hold = await uav1.until(lambda s: s.phase is messages.Phase.HOLD, STALE_S + 10, "hold")
            assert "uav3 lost" in uav1.status.health, uav1.status.health
            # the token never went: stale judged by the state alone, within stale_s of the last one
            assert STALE_S - 0.05 <= t_hold - t_last <= STALE_S + STATUS_PERIOD_S + SLACK_S, t_hold - t_last
            held_s = uav1.status.progress_s
            print(f"\n{after_hold}: hold seen {t_hold - t_last:.2f} s after uav3's last state", end="")
            t_then = await uav1.until(lambda s: s.phase is then, HOLD_TIMEOUT_S + 10, then.value)
            # the hold lasted hold_timeout_s (both ends seen on the 2 Hz status)
            assert HOLD_TIMEOUT_S - STATUS_PERIOD_S - 0.1 <= t_then - t_hold <= HOLD_TIMEOUT_S + SLACK_S + \
                STATUS_PERIOD_S, t_then - t_hold
            print(f"; {then.value} seen {t_then - t_hold:.2f} s after the hold")
            # during the hold, the vehicle stopped (its telemetry): it moved < 0.3 m over the last
            # 2 s of the hold (the keeper's brake slew takes the first ~1 s); progress stayed put
            tail = [p for t, p, _m in uav1.states if t_then - 2.0 - STATUS_PERIOD_S <= t <= t_then - STATUS_PERIOD_S]
            assert len(tail) > 10 and float(np.linalg.norm(tail[-1] - tail[0])) < 0.3, (tail[:1], tail[-1:])
            if then is messages.Phase.FORMATION:
                # flew on without uav3 to the end of the path and landed
                await uav1.until(lambda s: s.phase is messages.Phase.DONE, 120, "done")
                assert uav1.status.progress_s > held_s + 1.0
                assert [p for _t, p in uav1.phase_seen][-4:] == [messages.Phase.HOLD, messages.Phase.FORMATION,
                                                                  messages.Phase.LAND, messages.Phase.DONE]
            else:
                # landed where it held, short of the end of the path
                await uav1.until(lambda s: s.phase is messages.Phase.DONE, 120, "done")
                assert uav1.states[-1][1][2] < 0.5 and uav1.status.progress_s < plan.duration_s - 1.0
                assert messages.Phase.FORMATION not in [p for t, p in uav1.phase_seen if t > t_hold]
        finally:
            await uav1.close()
            await fake.close()
    agent.signal(signal.SIGTERM)
    assert agent.popen.wait(30) == 0
