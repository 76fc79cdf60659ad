"""skynet.mesh with real Zenoh sessions: in-process and across processes on
loopback (explicit tcp endpoints on free ports, multicast scouting off)."""

from __future__ import annotations

import asyncio
import hashlib
import json
import random
import signal
import threading
import time

import pytest

from conftest import PROCS
from skynet import config, keys
from skynet.mesh.session import NO_SERVER_RETRY_S
from skynet.mesh import (Mesh, MeshClosed, MeshConfig, Mode, Policy, QoS, QueryTimeout,
                         RemoteError)

PEER = str(PROCS / "meshpeer.py")


def ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def local_cfg(port: int | None = None, connect: tuple[str, ...] = ()) -> MeshConfig:
    return MeshConfig(listen=(ep(port),) if port else ("tcp/127.0.0.1:0",), connect=connect)


# --------------------------------------------------------------------------- config


def test_config_builds_from_toml_table_and_names_bad_endpoint() -> None:
    cfg = config.build(MeshConfig, {"mode": "client", "connect": ["tcp/127.0.0.1:7447"]})
    assert cfg.mode is Mode.CLIENT and cfg.connect == ("tcp/127.0.0.1:7447",)
    assert cfg.multicast_scouting is False
    with pytest.raises(config.ConfigError, match="mesh.*tcp:1.2.3.4:5"):
        config.build(MeshConfig, {"listen": ["tcp:1.2.3.4:5"]}, file="x.toml", key="mesh")
    with pytest.raises(config.ConfigError, match="mode"):
        config.build(MeshConfig, {"mode": "bridge"})
    z = cfg.to_zenoh()
    assert json.loads(z.get_json("transport/link/tx/lease")) == 1000
    assert json.loads(z.get_json("scouting/multicast/enabled")) is False
    assert json.loads(MeshConfig(allow_insecure=True).to_zenoh().get_json("mode")) == "peer"


def test_zenoh_config_file_kept_where_fields_are_unset() -> None:
    deploy = PROCS.parent.parent / "deploy" / "zenoh"
    z = MeshConfig(zenoh_config=deploy / "client.json5").to_zenoh()
    assert json.loads(z.get_json("mode")) == "client"
    assert json.loads(z.get_json("transport/link/tx/lease")) == 5000
    z = MeshConfig(zenoh_config=deploy / "router.json5", lease_ms=2000,
                   listen=("tcp/127.0.0.1:9999",)).to_zenoh()
    assert json.loads(z.get_json("mode")) == "router"
    assert json.loads(z.get_json("transport/link/tx/lease")) == 2000
    assert json.loads(z.get_json("listen/endpoints")) == ["tcp/127.0.0.1:9999"]
    for name in ("peer", "router", "client"):
        zc = MeshConfig(zenoh_config=deploy / f"{name}.json5").to_zenoh()
        assert json.loads(zc.get_json("scouting/multicast/enabled")) is False


async def test_client_without_router_fails_to_open(free_port: int) -> None:
    cfg = MeshConfig(mode=Mode.CLIENT, connect=(ep(free_port),), open_timeout_s=20)
    from skynet.mesh import MeshOpenError
    with pytest.raises(MeshOpenError):
        await Mesh.connect(cfg)


# --------------------------------------------------------------------------- in process


async def test_state_policy_keeps_newest_per_key_and_counts_drops() -> None:
    async with Mesh.open(local_cfg()) as mesh:
        sub = mesh.subscribe("t/state/*", QoS.STATE)
        remote = mesh.subscribe("t/state/*", QoS.STATE, remote_only=True)
        assert sub.policy is Policy.LATEST
        n = 200
        # no await in this loop: the consumer cannot run, so samples pile up
        for i in range(n):
            mesh.put("t/state/a", b"%d" % i, QoS.STATE)
            mesh.put("t/state/b", b"%d" % (1000 + i), QoS.STATE)
        got: dict[str, list[int]] = {"t/state/a": [], "t/state/b": []}
        while not (got["t/state/a"][-1:] == [n - 1] and got["t/state/b"][-1:] == [1000 + n - 1]):
            s = await sub.recv(10)
            got[s.key].append(int(s.payload))
        for seqs in got.values():
            assert seqs == sorted(seqs)  # newest only: never goes back
        delivered = len(got["t/state/a"]) + len(got["t/state/b"])
        assert sub.received == 2 * n  # local best effort does not lose
        assert sub.dropped == sub.received - delivered
        assert sub.dropped > 0
        assert mesh.stats().dropped >= sub.dropped
        assert remote.received == 0  # our own publications are local


async def test_a_non_waking_subscription_is_drained_newest_per_key_without_waking_the_loop() -> None:
    async with Mesh.open(local_cfg()) as mesh:
        sub = mesh.subscribe("t/state/*", QoS.STATE, wake=False)
        woken = mesh.subscribe("t/state/*", QoS.STATE)
        before = time.monotonic_ns()
        for i in range(5):
            mesh.put("t/state/a", b"%d" % i, QoS.STATE)
            mesh.put("t/state/b", b"%d" % (1000 + i), QoS.STATE)
        # the waking one is woken by these samples; by then both have had all of them
        await woken.recv(10)
        after = time.monotonic_ns()
        assert sub.received == 10
        assert not sub._event.is_set()          # no sample asked the loop to run its consumer
        items = sub.drain()
        assert sorted((s.key, s.payload) for s in items) == [("t/state/a", b"4"), ("t/state/b", b"1004")]
        # each carries its arrival on the monotonic clock
        assert all(before <= s.mono_ns <= after for s in items)
        assert sub.drain() == [] and sub.delivered == 2 and sub.dropped == 8
        assert not sub.closed
    assert sub.closed


async def test_prefilter_keeps_a_flood_of_garbage_from_displacing_the_real_state() -> None:
    from skynet import messages

    real = messages.UavState(sender="uav3", seq=7, t_ns=time.time_ns(), uav_id=3, pos_enu_m=(1.0, 2.0, 3.0),
                             lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, vel_enu_mps=(0.0, 0.0, 0.0),
                             att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True, battery_pct=50.0,
                             battery_v=16.0).encode()
    rnd = random.Random(3)
    garbage = [bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 200))) for _ in range(100)]
    garbage += [b"\x93\x01" + bytes(40), real[:-1] + b"\xff" * 70_000]
    async with Mesh.open(local_cfg()) as mesh:
        plain = mesh.subscribe("t/uav/*/state", QoS.STATE, max_payload=10**9)   # no size cap: see below
        checked = mesh.subscribe("t/uav/*/state", QoS.STATE,
                                 prefilter=lambda _key, payload: messages.UavState.plausible(payload))
        # no await: the real state arrives first, then the flood, before anyone reads
        mesh.put("t/uav/3/state", real, QoS.STATE)
        for g in garbage:
            mesh.put("t/uav/3/state", g, QoS.STATE)
        assert (await checked.recv(10)).payload == real
        assert checked.rejected == len(garbage) and checked.received == len(garbage) + 1
        assert (await plain.recv(10)).payload == garbage[-1]   # without it, the newest garbage won
        assert plain.rejected == 0


async def test_queue_policy_bounded_counts_drops() -> None:
    async with Mesh.open(local_cfg()) as mesh:
        sub = mesh.subscribe("t/ctl", QoS.CONTROL, maxsize=10)
        assert sub.policy is Policy.QUEUE
        for i in range(50):
            mesh.put("t/ctl", b"%d" % i, QoS.CONTROL)
        # wait until all 50 reached the subscription without consuming
        deadline = time.monotonic() + 10
        while sub.received < 50 and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        assert sub.received == 50 and sub.dropped == 40
        got = [int((await sub.recv(5)).payload) for _ in range(10)]
        assert got == list(range(10))  # FIFO, the new ones were dropped
        assert sub.pending() == 0


async def test_subscription_ends_when_closed_and_mesh_closes() -> None:
    mesh = await Mesh.connect(local_cfg())
    sub = mesh.subscribe("t/x")
    pub = mesh.publisher("t/x", QoS.CONTROL)
    pub.put(b"one")
    assert (await sub.recv(5)).payload == b"one"
    await mesh.close()
    assert [s async for s in sub] == []
    with pytest.raises(MeshClosed):
        mesh.put("t/x", b"two")
    with pytest.raises(MeshClosed):
        pub.put(b"three")
    await mesh.close()  # idempotent


async def test_query_in_process_ok_error_and_timeouts() -> None:
    async with Mesh.open(local_cfg()) as mesh:
        async def handler(key: str, payload: bytes | None) -> bytes:
            if payload == b"boom":
                raise ValueError("boom!")
            return b"ack " + (payload or b"-")

        async def slow(key: str, payload: bytes | None) -> bytes:
            await asyncio.sleep(30)
            return b"late"

        mesh.queryable("t/svc/*", handler)
        mesh.queryable("t/slow", slow)
        assert await mesh.request("t/svc/a", b"hi", timeout=5) == b"ack hi"
        [r] = await mesh.query("t/svc/b", timeout=5)
        assert r.ok and r.key == "t/svc/b" and r.payload == b"ack -"
        with pytest.raises(RemoteError, match="boom!"):
            await mesh.request("t/svc/a", b"boom", timeout=5)
        with pytest.raises(QueryTimeout):  # nobody serves this key
            await mesh.query("t/nobody", timeout=0.5)
        # two queryables on one key: BEST_MATCHING asks one, all_targets both
        async def other(key: str, payload: bytes | None) -> bytes:
            return b"other"
        mesh.queryable("t/svc/*", other)
        both = await mesh.query("t/svc/c", b"x", timeout=5, all_targets=True)
        assert sorted(r.payload for r in both) == [b"ack x", b"other"]
        assert all(r.ok for r in both)
        t0 = time.monotonic()
        with pytest.raises(QueryTimeout):  # served, but too late
            await mesh.query("t/slow", timeout=0.5)
        assert time.monotonic() - t0 < 10


# --------------------------------------------------------------------------- processes


def test_three_processes_exchange_uavstate_reliably_in_order(spawn, free_ports) -> None:
    ports = free_ports(3)
    count = 300
    procs = []
    for i, port in enumerate(ports, start=1):
        args = [PEER, "exchange", "--id", str(i), "--peers", "1,2,3", "--count", str(count),
                "--listen", ep(port)]
        for other in ports[: i - 1]:
            args += ["--connect", ep(other)]
        procs.append(spawn(*args))
    for p in procs:
        p.wait_line("READY", 60)
    results = [json.loads(p.wait_line("RESULT", 120).split(" ", 1)[1]) for p in procs]
    for p in procs:
        assert p.stop(20) == 0, p.stderr
    for r in results:
        assert r["bad"] == 0 and r["dropped"] == 0 and r["published"] == count
        assert set(r["counts"]) == {"1", "2", "3"} - {str(r["id"])}
        assert all(c == count for c in r["counts"].values()), r
        assert all(r["in_order"].values()) and all(r["complete"].values()), r


async def test_query_across_processes_large_payload_and_error(spawn, free_port) -> None:
    server = spawn(PEER, "serve", "--listen", ep(free_port))
    await server.await_line("READY", 60)
    async with Mesh.open(local_cfg(connect=(ep(free_port),))) as mesh:
        # the server's token tells us its queryables are declared to us
        async with mesh.liveliness(keys.alive_all("t", "serve")) as lv:
            assert (await lv.recv(30)).alive
        assert await mesh.request("t/q/echo", b"hello", timeout=10) == (
            b"5 " + hashlib.sha256(b"hello").hexdigest().encode())
        photo = bytes(range(256)) * (24 * 1024 * 1024 // 256)  # 24 MiB
        reply = await mesh.request("t/q/echo", photo, timeout=60, qos=QoS.BULK)
        assert reply == f"{len(photo)} {hashlib.sha256(photo).hexdigest()}".encode()
        with pytest.raises(RemoteError, match="refused on purpose"):
            await mesh.request("t/q/fail", b"x", timeout=10)
        with pytest.raises(QueryTimeout):
            await mesh.request("t/q/nobody", b"x", timeout=1)
    server.stop()


async def test_a_request_sent_before_its_server_is_up_is_answered_once_the_server_is(spawn, free_port) -> None:
    """A command sent just after a node started, before its queryable reached us: the
    query is sent again until the server answers, within the one timeout. Nobody
    serving at all still ends in QueryTimeout, after the timeout, not at once."""
    async with Mesh.open(local_cfg(free_port)) as mesh:
        asked = asyncio.create_task(mesh.request("t/q/echo", b"early", timeout=60))
        await asyncio.sleep(0.5)
        assert not asked.done()  # no server yet: waiting, not failed
        server = spawn(PEER, "serve", "--connect", ep(free_port))
        assert await asked == b"5 " + hashlib.sha256(b"early").hexdigest().encode()
        t0 = time.monotonic()
        with pytest.raises(QueryTimeout):
            await mesh.request("t/q/nobody", b"x", timeout=1.0)
        # the whole timeout was waited (Zenoh itself finishes such a query at once)
        assert time.monotonic() - t0 >= 1.0 - NO_SERVER_RETRY_S
    server.stop()


@pytest.mark.parametrize("how", ["sigkill", "sigstop"])
async def test_liveliness_leave_within_2s_when_peer_dies(spawn, free_port, how) -> None:
    """SIGKILL closes the peer's socket; SIGSTOP keeps it open, so the leave
    comes from the transport lease (1 s in MeshConfig's defaults)."""
    async with Mesh.open(local_cfg(free_port)) as mesh:
        child = spawn(PEER, "token", "--role", "uav", "--id", "7", "--connect", ep(free_port))
        await child.await_line("READY", 60)
        key = keys.alive("t", "uav", 7)
        # subscribe after the token exists: history reports it as a join
        async with mesh.liveliness(keys.alive_all("t")) as lv:
            ev = await lv.recv(30)
            assert ev.key == key and ev.alive
            assert key in await mesh.members(keys.alive_all("t"))
            t0 = time.monotonic()
            child.signal(signal.SIGKILL if how == "sigkill" else signal.SIGSTOP)
            ev = await lv.recv(30)
            dt = time.monotonic() - t0
        assert ev.key == key and not ev.alive
        assert dt < 2.0, f"leave seen after {dt:.2f} s"
    child.signal(signal.SIGCONT)
    child.kill()


async def test_router_relays_between_peer_and_client(free_port: int) -> None:
    """The site layout: a drone peer and the RCU client meet at the gateway router."""
    router_cfg = MeshConfig(mode=Mode.ROUTER, listen=(ep(free_port),))
    async with Mesh.open(router_cfg) as router, \
            Mesh.open(MeshConfig(mode=Mode.PEER, listen=("tcp/127.0.0.1:0",),
                                 connect=(ep(free_port),))) as drone, \
            Mesh.open(MeshConfig(mode=Mode.CLIENT, connect=(ep(free_port),))) as rcu:
        assert rcu.routers() == [router.zid]
        async def ack(key: str, payload: bytes | None) -> bytes:
            return b"stored " + str(len(payload or b"")).encode()
        rcu.queryable("t/photo/*", ack)
        rcu.token("t/alive/rcu/0")
        sub = rcu.subscribe("t/status/*", QoS.CONTROL)
        async with drone.liveliness("t/alive/**") as lv:  # the RCU is reachable
            assert (await lv.recv(30)).key == "t/alive/rcu/0"
        assert await drone.request("t/photo/1", b"j" * 100_000, timeout=30,
                                   qos=QoS.BULK) == b"stored 100000"
        # the client's subscription is declared to the router: publish until it arrives
        for i in range(200):
            drone.put("t/status/1", b"%d" % i, QoS.CONTROL)
            try:
                s = await sub.recv(0.1)
                break
            except TimeoutError:
                continue
        else:
            raise AssertionError("status never reached the client through the router")
        assert s.key == "t/status/1"


async def test_zenoh_threads_keep_their_python_state_from_one_callback_to_the_next(free_port: int) -> None:
    # A threading.local lives in the calling thread's Python state: an attribute set in one callback is
    # still there in the next on that thread only if the thread kept its state (skynet.mesh.gilstate);
    # otherwise each callback on Zenoh's thread would start from a new, empty one.
    local = threading.local()
    calls: list[tuple[int, bool]] = []

    def prefilter(_key: str, _payload: bytes) -> bool:
        calls.append((threading.get_ident(), getattr(local, "seen", False)))
        local.seen = True
        return True

    n = 30
    async with Mesh.open(local_cfg(free_port)) as pub, \
            Mesh.open(local_cfg(connect=(ep(free_port),))) as sub_mesh:
        sub = sub_mesh.subscribe("t/pin", QoS.CONTROL, prefilter=prefilter)
        deadline = time.monotonic() + 20
        while not calls and time.monotonic() < deadline:   # until the subscription is routed
            pub.put("t/pin", b"x", QoS.CONTROL)
            await asyncio.sleep(0.1)
        for _ in range(n):
            pub.put("t/pin", b"x", QoS.CONTROL)
            await asyncio.sleep(0.005)
        while len(calls) < n and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        sub.close()
    assert len(calls) >= n
    main = threading.get_ident()
    assert all(ident != main for ident, _ in calls)        # called on Zenoh's threads, not ours
    # every callback after a thread's first found what the earlier one left
    later = [seen for k, (ident, seen) in enumerate(calls) if any(i == ident for i, _ in calls[:k])]
    assert later and all(later)
