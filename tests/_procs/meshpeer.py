"""A mesh peer for tests/test_mesh.py, run as a subprocess.

Modes (first argument):

* ``exchange --id N --peers 1,2,3 --count C``: subscribe to every UavState
  of the site (CONTROL, FIFO), declare ``alive/uav/N``, wait until all
  peers' tokens are seen, print ``READY``, publish C UavState (seq 0..C-1,
  reliable CONTROL class), wait for C from every other peer, print
  ``RESULT {json}``; exit when stdin closes.
* ``token --role R --id N``: declare ``alive/R/N``, print ``READY``, wait.
* ``serve``: queryables ``t/q/echo`` (reply: ``len sha256``), ``t/q/fail``
  (raises); print ``READY``, wait.
* ``stream --id N``: publish UavState at 25 Hz (STATE, as an agent does) and
  subscribe to every other one; print ``READY`` once every peer of
  ``--peers`` was heard, then ``AGES {json}`` every 0.1 s: per other peer, the
  seconds since its newest state arrived (monotonic, this process's clock).

Common: ``--listen EP`` and ``--connect EP`` (repeatable), ``--site S``,
``--mode-zenoh peer|router|client``.
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import sys
import time

from skynet import keys
from skynet.mesh import Mesh, MeshConfig, Mode, Policy, QoS
from skynet.messages import UavState


def state(uid: int, seq: int) -> UavState:
    return UavState(sender=f"uav{uid}", seq=seq, t_ns=time.time_ns(), uav_id=uid,
                    pos_enu_m=(float(seq), 0.0, 10.0), lat_deg=45.0, lon_deg=7.0, alt_amsl_m=300.0,
                    vel_enu_mps=(1.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.5), mode="GUIDED",
                    armed=True, battery_pct=90.0, battery_v=16.0)


async def stdin_closed() -> None:
    await asyncio.to_thread(sys.stdin.read)


async def exchange(mesh: Mesh, a: argparse.Namespace) -> None:
    peers = [int(x) for x in a.peers.split(",")]
    sub = mesh.subscribe(keys.uav_state_all(a.site), Policy.QUEUE, maxsize=1_000_000)
    mesh.token(keys.alive(a.site, "uav", a.id))
    seen: set[int] = set()
    async with mesh.liveliness(keys.alive_all(a.site, "uav")) as lv:
        while not set(peers) <= seen:
            ev = await lv.recv(60)
            if ev.alive:
                seen.add(int(keys.parse(ev.key).ident))
    print("READY", flush=True)
    pub = mesh.publisher(keys.uav_state(a.site, a.id), QoS.CONTROL)
    for seq in range(a.count):
        pub.put(state(a.id, seq).encode())
        if seq % 50 == 49:
            await asyncio.sleep(0)  # let received samples be handed over
    others = {p: [] for p in peers if p != a.id}
    bad = 0
    deadline = time.monotonic() + 90
    while any(len(v) < a.count for v in others.values()) and time.monotonic() < deadline:
        try:
            s = await sub.recv(deadline - time.monotonic())
        except TimeoutError:
            break
        try:
            m = UavState.decode(s.payload)
        except Exception:
            bad += 1
            continue
        if m.uav_id in others:
            others[m.uav_id].append(m.seq)
    result = {
        "id": a.id,
        "counts": {str(k): len(v) for k, v in others.items()},
        "in_order": {str(k): v == sorted(v) and len(set(v)) == len(v) for k, v in others.items()},
        "complete": {str(k): v == list(range(a.count)) for k, v in others.items()},
        "bad": bad, "dropped": sub.dropped, "published": pub.published,
    }
    print("RESULT " + json.dumps(result), flush=True)
    await stdin_closed()


async def token(mesh: Mesh, a: argparse.Namespace) -> None:
    mesh.token(keys.alive(a.site, a.role, a.id))
    print("READY", flush=True)
    await stdin_closed()


async def serve(mesh: Mesh, a: argparse.Namespace) -> None:
    async def echo(key: str, payload: bytes | None) -> bytes:
        data = payload or b""
        return f"{len(data)} {hashlib.sha256(data).hexdigest()}".encode()

    async def fail(key: str, payload: bytes | None) -> bytes:
        raise ValueError("refused on purpose")

    mesh.queryable("t/q/echo", echo)
    mesh.queryable("t/q/fail", fail)
    mesh.token(keys.alive(a.site, "serve", 1))
    print("READY", flush=True)
    await stdin_closed()


#: ``stream``: the state rate of an agent (flight.state_rate_hz) and how often the ages are printed (s)
STREAM_PERIOD_S = 1 / 25
AGES_PERIOD_S = 0.1


async def stream(mesh: Mesh, a: argparse.Namespace) -> None:
    others = {p for p in (int(x) for x in a.peers.split(",")) if p != a.id}
    heard: dict[int, float] = {}

    async def rx() -> None:
        async with mesh.subscribe(keys.uav_state_all(a.site), QoS.STATE, remote_only=True) as sub:
            async for smp in sub:
                heard[UavState.decode(smp.payload).uav_id] = time.monotonic()

    async def tx() -> None:
        pub = mesh.publisher(keys.uav_state(a.site, a.id), QoS.STATE)
        seq = 0
        while True:
            pub.put(state(a.id, seq).encode())
            seq += 1
            await asyncio.sleep(STREAM_PERIOD_S)

    async def report() -> None:
        while not others <= set(heard):
            await asyncio.sleep(AGES_PERIOD_S)
        print("READY", flush=True)
        while True:
            now = time.monotonic()
            print("AGES " + json.dumps({str(p): round(now - heard[p], 3) for p in sorted(others)}), flush=True)
            await asyncio.sleep(AGES_PERIOD_S)

    tasks = [asyncio.ensure_future(c) for c in (rx(), tx(), report())]
    try:
        await stdin_closed()
    finally:
        for t in tasks:
            t.cancel()


async def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["exchange", "token", "serve", "stream"])
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--site", default="t")
    ap.add_argument("--id", type=int, default=1)
    ap.add_argument("--role", default="uav")
    ap.add_argument("--peers", default="1")
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--mode-zenoh", choices=[m.value for m in Mode], default=Mode.PEER.value)
    a = ap.parse_args()
    cfg = MeshConfig(mode=Mode(a.mode_zenoh), listen=tuple(a.listen), connect=tuple(a.connect))
    async with Mesh.open(cfg) as mesh:
        await {"exchange": exchange, "token": token, "serve": serve, "stream": stream}[a.mode](mesh, a)


if __name__ == "__main__":
    asyncio.run(main())
