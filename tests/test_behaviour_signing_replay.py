"""The agent refuses a replayed packet from its vehicle (MAVLink 2 signing on), end to end.

A real `skynet sitl` signs everything it sends; a real `skynet agent` holds the same key. Between
them sits the test's TCP relay (a man in the middle on the autopilot link). While the vehicle is
on the ground the relay records its signed HEARTBEAT (disarmed) and GLOBAL_POSITION_INT (on the
ground); once the agent has the vehicle in the air, the relay replays them, unchanged, into the
agent's link. Each GLOBAL_POSITION_INT the agent accepts becomes a UavState on the mesh at once
(agent/autopilot/mavlink/telemetry.py), so had it taken one, the mesh would show this UAV on the
ground, and disarmed. It must show the vehicle flying throughout. Positive control on the same
link: the same content, signed afresh (a new timestamp), is taken and shows up on the mesh, so
the relay's injection reaches the agent and the mesh would show a replay that got through.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import pathlib
import signal
import struct
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from skynet import frames, keys, messages
from skynet.ardupilot import check_signed
from skynet.mesh import Mesh, MeshConfig, Mode, QoS
from skynet.mesh.errors import QueryTimeout

ROOT = pathlib.Path(__file__).resolve().parent
SPEEDUP = 4.0
KEY = bytes(range(1, 33))
SYSID = 1
REPLAYS = 40                      # each recorded packet sent this many times, 25 Hz
FLYING_M = 2.0                    # above this the vehicle is in the air (the plan's slot is 4 m up)
GROUND_M = 0.5                    # a GLOBAL_POSITION_INT at or below this says "on the ground"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


def mavlink_frames(buf: bytearray) -> list[bytes]:
    """Whole MAVLink packets cut from the front of ``buf`` (v2: 12 + len (+ 13 signed), v1: 8 + len)."""
    out = []
    while True:
        starts = [i for i in (buf.find(0xFD), buf.find(0xFE)) if i >= 0]
        if not starts:
            buf.clear()
            return out
        del buf[:min(starts)]
        if len(buf) < 3:
            return out
        total = 12 + buf[1] + (13 if buf[2] & 1 else 0) if buf[0] == 0xFD else 8 + buf[1]
        if len(buf) < total:
            return out
        out.append(bytes(buf[:total]))
        del buf[:total]


def msgid(pkt: bytes) -> int:
    return pkt[7] | pkt[8] << 8 | pkt[9] << 16 if pkt[0] == 0xFD else pkt[5]


def payload(pkt: bytes, size: int) -> bytes:
    """A v2 packet's payload, its trailing zeros (cut by MAVLink 2) put back."""
    return pkt[10:10 + pkt[1]].ljust(size, b"\0")


def relative_alt_m(pkt: bytes) -> float:
    return struct.unpack_from("<i", payload(pkt, 28), 16)[0] / 1000.0


def is_armed(pkt: bytes) -> bool:
    return bool(payload(pkt, 9)[6] & M.MAV_MODE_FLAG_SAFETY_ARMED)


class Relay:
    """agent <-> relay <-> sitl; records the vehicle's packets and injects into the agent's stream."""

    def __init__(self, sitl_port: int) -> None:
        self.sitl_port = sitl_port
        self.ground: dict[int, bytes] = {}    # msg id -> the newest one recorded on the ground
        self.recording = True
        self.to_agent: asyncio.StreamWriter | None = None
        self.connected = asyncio.Event()
        self.tasks: list[asyncio.Task] = []

    async def start(self, port: int) -> None:
        self.server = await asyncio.start_server(self._client, "127.0.0.1", port)

    async def _client(self, r_agent: asyncio.StreamReader, w_agent: asyncio.StreamWriter) -> None:
        r_sitl, w_sitl = await asyncio.open_connection("127.0.0.1", self.sitl_port)
        self.to_agent = w_agent
        self.connected.set()
        self.tasks += [asyncio.create_task(self._pipe(r_agent, w_sitl)),
                       asyncio.create_task(self._vehicle(r_sitl, w_agent))]

    async def _pipe(self, r, w) -> None:
        while data := await r.read(65536):
            w.write(data)
            await w.drain()

    async def _vehicle(self, r, w) -> None:
        buf = bytearray()
        while data := await r.read(65536):
            buf += data
            for pkt in mavlink_frames(buf):
                if self.recording and pkt[0] == 0xFD and pkt[2] & 1:
                    mid = msgid(pkt)
                    if (mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and relative_alt_m(pkt) <= GROUND_M) or \
                            (mid == M.MAVLINK_MSG_ID_HEARTBEAT and not is_armed(pkt)):
                        self.ground[mid] = pkt
                w.write(pkt)          # whole packets only, so an injected one never splits another
            await w.drain()

    def inject(self, pkt: bytes) -> None:
        assert self.to_agent is not None
        self.to_agent.write(pkt)

    async def close(self) -> None:
        for t in self.tasks:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionError):
                await t
        self.server.close()


def resigned(pkt: bytes, link_id: int) -> bytes:
    """The same message from the same sysid/compid, signed now with the key (what a replay is not)."""
    msg = M.MAVLink(None).parse_buffer(pkt)[0]
    enc = M.MAVLink(None, srcSystem=pkt[5], srcComponent=pkt[6])
    enc.signing.secret_key, enc.signing.link_id, enc.signing.sign_outgoing = KEY, link_id, True
    enc.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return msg.pack(enc)


async def test_replayed_vehicle_packets_are_refused_by_the_agent(spawn, free_ports, tmp_path):
    from loopback.toml_writer import toml_text
    from rcu.planning.pipeline import plan_mission
    from skynet.mission import load_mission

    plan = plan_mission(load_mission(ROOT / "data" / "mission-solo.toml"))
    key = tmp_path / "mavlink.key"
    key.write_bytes(KEY)
    os.chmod(key, 0o600)
    sitl_port, relay_port, agent_port, gcs_port = free_ports(4)
    lat, lon, alt = frames.enu_to_geodetic(plan.uav(1).takeoff, frames.Origin.from_seq(plan.origin))
    spawn(sys.executable, "-m", "skynet", "sitl", "-I", "73", "--port", str(sitl_port), "--sysid", str(SYSID),
          "--speedup", str(SPEEDUP), "--ekf-delay", "2", f"--home={lat:.9f},{lon:.9f},{alt:.3f},0",
          "--signing-key-file", str(key)).wait_line("sitl", 60)
    relay = Relay(sitl_port)
    await relay.start(relay_port)
    (tmp_path / "plan.json").write_text(plan.to_json())
    cfg = {"uav_id": 1, "site": plan.site, "mission": plan.mission_id, "members": [1],
           "plan_file": str(tmp_path / "plan.json"),
           "autopilot": {"url": f"tcp:127.0.0.1:{relay_port}", "signing_key_file": str(key)},
           "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{agent_port}"],
                    "connect": [f"tcp/127.0.0.1:{gcs_port}"]},
           "photos": {"queue_dir": str(tmp_path / "queue")}, "log": {"dir": str(tmp_path / "logs")},
           "flight": {"time_scale": SPEEDUP}}
    (tmp_path / "agent.toml").write_text(toml_text(cfg))
    agent = spawn(sys.executable, "-m", "skynet", "agent", "--config", str(tmp_path / "agent.toml"))
    states: list[tuple[float, messages.UavState]] = []
    gcs = MeshConfig(mode=Mode.PEER, listen=(f"tcp/127.0.0.1:{gcs_port}",), connect=(f"tcp/127.0.0.1:{agent_port}",))
    try:
        async with Mesh.open(gcs) as mesh:
            async def watch():
                async with mesh.subscribe(keys.uav_state(plan.site, 1), QoS.STATE) as sub:
                    async for s in sub:
                        states.append((time.monotonic(), messages.UavState.decode(s.payload)))

            watcher = asyncio.create_task(watch())
            await agent.await_line("agent uav1 ready", 90)
            assert relay.connected.is_set()
            cmd = messages.Command(sender="gcs", seq=1, t_ns=time.time_ns(), uav_id=1,
                                   action=messages.CommandAction.TAKEOFF)
            reply = None
            for _ in range(10):   # the agent's queryable may take a moment to reach this session
                with contextlib.suppress(QueryTimeout):
                    reply = messages.CommandReply.decode(await mesh.request(keys.uav_cmd(plan.site, 1),
                                                                            cmd.encode(), timeout=60))
                    break
                await asyncio.sleep(1.0)
            assert reply is not None, agent.stderr
            assert reply.accepted, reply.message
            t0 = time.monotonic()
            while not (states and states[-1][1].pos_enu_m[2] > FLYING_M + 0.5):
                assert time.monotonic() - t0 < 60, "not airborne"
                await asyncio.sleep(0.05)
            relay.recording = False
            gpi, hb = relay.ground[M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT], relay.ground[M.MAVLINK_MSG_ID_HEARTBEAT]
            # genuine: the vehicle's key signed them; only their timestamp is old
            assert check_signed(KEY, gpi, SYSID, 1, {}, int.from_bytes(gpi[-12:-6], "little")) is None
            assert relative_alt_m(gpi) <= GROUND_M and not is_armed(hb)
            # the replay: both recorded packets, unchanged, 25 Hz for REPLAYS / 25 s
            t_replay = time.monotonic()
            for _ in range(REPLAYS):
                relay.inject(hb)
                relay.inject(gpi)
                await asyncio.sleep(0.04)
            await asyncio.sleep(0.5)   # the last one's state, had it been taken, is on the mesh by now
            during = [st for t, st in states if t >= t_replay]
            assert len(during) > REPLAYS // 2, "the agent stopped publishing"
            taken = [(round(st.pos_enu_m[2], 2), st.armed) for st in during
                     if st.pos_enu_m[2] <= FLYING_M or not st.armed]
            assert taken == [], f"replayed ground/disarmed packets were taken (height m, armed): {taken[:5]}"
            # positive control: the same ground position signed afresh (a stream of its own, link 7)
            t_fresh = time.monotonic()
            relay.inject(resigned(gpi, link_id=7))
            while not any(st.pos_enu_m[2] <= GROUND_M + 0.5 for t, st in states if t >= t_fresh):
                assert time.monotonic() - t_fresh < 5, "a freshly signed packet did not reach the agent"
                await asyncio.sleep(0.02)
            print(f"\n{REPLAYS} replays of HEARTBEAT + GLOBAL_POSITION_INT refused; "
                  f"{len(during)} states published meanwhile, min height "
                  f"{min(st.pos_enu_m[2] for st in during):.2f} m")
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watcher
    finally:
        agent.signal(signal.SIGTERM)
        await asyncio.to_thread(agent.popen.wait, 30)
        await relay.close()
