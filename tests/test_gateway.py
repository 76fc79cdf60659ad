"""The gateway with real processes on loopback: ``skynet gateway`` (a Zenoh
router subprocess) and ``skynet linkmon`` nodes (subprocesses) connected to
it; link reports on the mesh and in the gateway's MCAP (read back after
SIGTERM); the emulated 4G uplink (user-space relay here, tc netem where the
kernel has it); config. The systemd unit: tests/test_systemd_units.py."""

from __future__ import annotations

import ipaddress
import json
import pathlib
import random
import shutil
import signal
import statistics
import subprocess
import sys

import pytest
from mcap.reader import make_reader

from skynet import config, keys
from skynet.linkmon import report_all
from skynet.mcapjson import decode_logged
from skynet.mcaptopics import mesh_topic
from skynet.mesh import Mesh, MeshConfig, Mode, Policy
from skynet.messages import LinkReport

from gateway import netem, router
from gateway.netem import netns_available
from gateway.live_nodes import node_name

ROOT = pathlib.Path(__file__).resolve().parent.parent
SKYNET = [sys.executable, "-m", "skynet"]
SITE = "gwtest"


def ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def write_site(tmp: pathlib.Path, port: int, *, insecure: bool = False, **netem_table: object) -> pathlib.Path:
    lines = [f'site = "{SITE}"', "[mesh]", f'listen = ["{ep(port)}"]', f"allow_insecure = {str(insecure).lower()}", "[log]",
             f'dir = "{tmp / "log"}"', "[linkmon]", "rate_hz = 5.0", "report_s = 0.5"]
    if netem_table:
        lines.append("[netem]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in netem_table.items()]
    p = tmp / "site.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def linkmon(spawn, me: str, *args: str):
    return spawn(*SKYNET, "linkmon", "--site", SITE, "--me", me, "--rate", "5", "--report",
                 "0.5", "--stdin", *args)


def read_reports(path: pathlib.Path) -> dict[str, list[LinkReport]]:
    out: dict[str, list[LinkReport]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None  # closed cleanly: summary written
        for _, ch, msg in reader.iter_messages():
            if "/link/report/" in ch.topic:
                out.setdefault(ch.topic, []).append(decode_logged(LinkReport, msg.data))
    return out


def reports_of(proc, a: str, b: str, count: int, timeout: float = 60.0) -> list[dict]:
    got = []
    while len(got) < count:
        r = json.loads(proc.wait_line("report ", timeout).split(" ", 1)[1])
        if (r["a"], r["b"]) == (a, b):
            got.append(r)
    return got


# --------------------------------------------------------------------------- config


def test_example_site_config_loads_and_errors_name_the_key(tmp_path) -> None:
    cfg = router.load(ROOT / "deploy" / "etc" / "site.toml")
    assert cfg.site == "bridge" and cfg.mesh.listen == ("tls/0.0.0.0:7447",)
    assert cfg.netem.mode is router.NetemMode.OFF and cfg.linkmon.rate_hz == 2.0
    assert router.router_config(cfg).mode is Mode.ROUTER
    bad = tmp_path / "bad.toml"
    bad.write_text('site = "s"\n[netem]\nmode = "tc"\n')
    with pytest.raises(config.ConfigError, match=r"bad.toml: netem.mode.*'relay'"):
        router.load(bad)
    bad.write_text('site = "s"\n[mesh]\nmode = "peer"\n')
    with pytest.raises(config.ConfigError, match="router"):
        router.load(bad)
    bad.write_text('site = "a/b"\n')
    with pytest.raises(config.ConfigError, match="site"):
        router.load(bad)
    assert router.tcp_target(("udp/1.2.3.4:5", "tcp/0.0.0.0:7447")) == ("127.0.0.1", 7447)
    with pytest.raises(ValueError):
        router.tcp_target(("tcp/127.0.0.1:0",))


def test_node_names_from_liveliness_keys() -> None:
    assert node_name(keys.alive("s", "uav", 3)) == "uav3"
    assert node_name(keys.alive("s", "rcu", 0)) == "rcu"
    assert node_name(keys.alive("s", "gateway", 0)) is None
    assert node_name("not/a/key") is None


def test_bad_config_exits_2(tmp_path) -> None:
    p = tmp_path / "site.toml"
    p.write_text('site = "s"\n[linkmon]\nrate_hz = -1\n')
    r = subprocess.run([*SKYNET, "gateway", "--config", str(p)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "rate_hz" in r.stderr


# --------------------------------------------------------------------------- processes


async def test_gateway_router_monitors_links_and_logs_every_report(tmp_path, spawn,
                                                                    free_ports) -> None:
    free_port, uav1_port = free_ports(2)
    site = write_site(tmp_path, free_port)
    gw = spawn(*SKYNET, "gateway", "--config", site, "--out", tmp_path / "out")
    line = await gw.await_line("gateway ready", 60)
    assert ep(free_port) in line
    gw_ep = ep(free_port)
    # wired as the loopback wires its agents: each dials the gateway and the ones before it
    uav1 = linkmon(spawn, "uav1", "--connect", gw_ep, "--listen", ep(uav1_port), "--token", "uav/1",
                   "--peers", "rcu,uav2")
    uav2 = linkmon(spawn, "uav2", "--connect", gw_ep, "--connect", ep(uav1_port), "--token", "uav/2",
                   "--peers", "uav1")
    rcu = linkmon(spawn, "rcu", "--mode", "client", "--connect", gw_ep, "--token", "rcu/0",
                  "--peers", "")
    for p in (uav1, uav2, rcu):
        await p.await_line("linkmon ready", 60)
    want = {("gateway", "uav1"), ("gateway", "uav2"), ("gateway", "rcu"), ("uav1", "rcu"),
            ("uav1", "uav2"), ("uav2", "uav1")}
    seen: dict[tuple[str, str], LinkReport] = {}
    async with Mesh.open(MeshConfig(mode=Mode.CLIENT, connect=(gw_ep,))) as mesh:
        async with mesh.subscribe(report_all(SITE), Policy.QUEUE) as sub:
            while not all(k in seen and seen[k].n >= 5 for k in want):
                s = await sub.recv(60)
                r = LinkReport.decode(s.payload)
                seen[(r.a, r.b)] = r
    for k in want:
        assert seen[k].delay_ms > 0 and seen[k].loss_pct == 0.0, seen[k]
    for p in (uav1, uav2, rcu):
        p.close_stdin()
        assert p.popen.wait(30) == 0, p.stderr
    gw.signal(signal.SIGTERM)
    assert gw.popen.wait(30) == 0, gw.stderr
    logged = read_reports(tmp_path / "out" / "gateway.mcap")
    for a, b in want:
        topic = mesh_topic(keys.link(SITE, "report", a, b), "gateway")
        assert topic in logged, sorted(logged)
        assert all(r.a == a and r.b == b for r in logged[topic])
    # the gateway logs its own reports once (from its monitor), not twice
    own = logged[mesh_topic(keys.link(SITE, "report", "gateway", "uav1"), "gateway")]
    assert len({r.seq for r in own}) == len(own)


def test_relay_delays_each_direction_in_order() -> None:
    rng = random.Random(3)
    relay = netem.DelayRelay("127.0.0.1", 0, "127.0.0.1", 1, delay_ms=32.6, jitter_ms=20.2,
                             rng=rng)
    d = [relay.sample_delay_s() * 1e3 for _ in range(20000)]
    # one-way figures per direction: mean delay, std jitter*sqrt(2); RTT/2 then has std jitter
    assert statistics.fmean(d) == pytest.approx(32.6, rel=0.03)
    assert statistics.pstdev(d) == pytest.approx(20.2 * 2 ** 0.5, rel=0.05)
    assert min(d) >= 0
    half_rtt = [(a + b) / 2 for a, b in zip(d[::2], d[1::2])]
    assert statistics.pstdev(half_rtt) == pytest.approx(20.2, rel=0.05)
    lossy = netem.DelayRelay("127.0.0.1", 0, "127.0.0.1", 1, delay_ms=10, loss_pct=20,
                             rng=random.Random(1))
    extra = [lossy.sample_delay_s() > 0.15 for _ in range(20000)]
    assert sum(extra) / len(extra) == pytest.approx(0.10, abs=0.01)  # 20 % round trip / 2


async def test_relay_forwards_bytes_in_order_after_the_delay() -> None:
    import asyncio
    import time

    async def echo(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        while data := await r.read(65536):
            w.write(data)
            await w.drain()
        w.close()

    server = await asyncio.start_server(echo, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    fixed = netem.DelayRelay("127.0.0.1", 0, "127.0.0.1", port, delay_ms=40.0)
    jittery = netem.DelayRelay("127.0.0.1", 0, "127.0.0.1", port, delay_ms=20.0, jitter_ms=30.0,
                               rng=random.Random(5))
    await fixed.start()
    await jittery.start()
    try:
        r, w = await asyncio.open_connection("127.0.0.1", fixed.port)
        t0 = time.monotonic()
        w.write(b"ping")
        await w.drain()
        assert await asyncio.wait_for(r.readexactly(4), 30) == b"ping"
        assert time.monotonic() - t0 >= 0.080  # 40 ms each way
        w.close()
        r, w = await asyncio.open_connection("127.0.0.1", jittery.port)
        payload = b"".join(i.to_bytes(4, "big") for i in range(50_000))
        for i in range(0, len(payload), 4096):  # many chunks, random delays: order kept
            w.write(payload[i:i + 4096])
            await w.drain()
            await asyncio.sleep(0.001)
        assert await asyncio.wait_for(r.readexactly(len(payload)), 60) == payload
        assert jittery.connections == 1 and jittery.chunks >= 10
        w.close()
    finally:
        await fixed.close()
        await jittery.close()
        server.close()


@pytest.mark.slow
async def test_emulated_uplink_shows_its_delay_in_the_rcu_links(tmp_path, spawn,
                                                                  free_ports) -> None:
    port, uplink = free_ports(2)
    site = write_site(tmp_path, port, mode="relay", delay_ms=30.0, jitter_ms=0.0,
                      uplink=f"127.0.0.1:{uplink}")
    gw = spawn(*SKYNET, "gateway", "--config", site, "--out", tmp_path)
    up = await gw.await_line("gateway uplink", 60)
    assert f"tcp/127.0.0.1:{uplink} relay" in up
    await gw.await_line("gateway ready", 60)
    rcu = linkmon(spawn, "rcu", "--mode", "client", "--connect", f"tcp/127.0.0.1:{uplink}",
                  "--token", "rcu/0", "--peers", "")
    await rcu.await_line("linkmon ready", 60)
    uav1 = linkmon(spawn, "uav1", "--connect", ep(port), "--token", "uav/1",
                   "--peers", "rcu,gateway", "--window", "2")
    # 2 s windows, median of 8 reports: one stall of this busy machine does not decide
    to_rcu = await _reports(uav1, "uav1", "rcu", 10)
    to_gw = await _reports(uav1, "uav1", "gateway", 1)
    delay = statistics.median(r["delay_ms"] for r in to_rcu[-8:])
    assert delay == pytest.approx(30.0, abs=10.0), to_rcu
    assert to_gw[-1]["delay_ms"] < delay - 15  # the local link does not pass the relay
    assert all(r["loss_pct"] == 0.0 for r in to_rcu)
    for p in (uav1, rcu):
        p.close_stdin()
        p.popen.wait(30)
    gw.signal(signal.SIGTERM)
    assert gw.popen.wait(30) == 0, gw.stderr


async def _reports(proc, a: str, b: str, count: int) -> list[dict]:
    import asyncio

    return await asyncio.to_thread(reports_of, proc, a, b, count)


def _rcu_in_namespace_and_uav1(tmp_path, spawn, port: int, link) -> list[dict]:
    """Gateway on loopback and the namespace's host end, an RCU link monitor
    inside the namespace, uav1 on loopback probing it: uav1's reports."""
    ns, host_ip, ns_ip = link
    assert link.argv_in_ns(["true"])[:4] == ["ip", "netns", "exec", ns]
    site = write_site(tmp_path, port, insecure=True)   # the namespace's veth end: plain tcp by design
    gw = spawn(*SKYNET, "gateway", "--config", site, "--out", tmp_path,
               "--listen", ep(port), "--listen", f"tcp/{host_ip}:{port}")
    gw.wait_line("gateway ready", 60)
    rcu = spawn(*link.argv_in_ns([*SKYNET, "linkmon", "--site", SITE, "--me", "rcu",
                                  "--mode", "client", "--connect", f"tcp/{host_ip}:{port}",
                                  "--token", "rcu/0", "--peers", "", "--stdin",
                                  "--allow-insecure"]))   # the namespace's veth: plain tcp by design
    rcu.wait_line("linkmon ready", 60)
    uav1 = linkmon(spawn, "uav1", "--connect", ep(port), "--token", "uav/1", "--peers", "rcu",
                   "--window", "2")
    got = reports_of(uav1, "uav1", "rcu", 10)
    for p in (uav1, rcu):
        p.close_stdin()
        p.popen.wait(30)
    gw.signal(signal.SIGTERM)
    assert gw.popen.wait(30) == 0, gw.stderr
    return got


def test_rcu_in_its_own_namespace_reaches_the_gateway(tmp_path, spawn, free_port) -> None:
    check = netns_available()
    if not check:
        pytest.skip(f"network namespaces unavailable: {check.reason}")
    with netem.NetemLink.create(f"skt{free_port}", 0.0) as link:
        assert ipaddress.ip_address(link.host_ip) in netem.SUBNET
        got = _rcu_in_namespace_and_uav1(tmp_path, spawn, free_port, link)
    assert all(r["loss_pct"] == 0.0 and r["delay_ms"] > 0 for r in got[-4:]), got
    assert f"skt{free_port}" not in _netns_list()


def test_netem_link_in_a_namespace_shows_30ms(tmp_path, spawn, free_port) -> None:
    check = netem.available()
    if not check:
        pytest.skip(f"tc netem unavailable: {check.reason}")
    with netem.NetemLink.create(f"skt{free_port}", 30.0) as link:
        got = _rcu_in_namespace_and_uav1(tmp_path, spawn, free_port, link)
    delay = statistics.median(r["delay_ms"] for r in got[-8:])
    assert delay == pytest.approx(30.0, abs=10.0), got


def _netns_list() -> str:
    if shutil.which("ip") is None:
        return ""
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True,
                          timeout=30).stdout


def test_netem_check_gives_a_reason() -> None:
    check = netem.available()
    assert isinstance(check.ok, bool) and check.reason
    with pytest.raises(netem.NetemError, match="name"):
        netem.NetemLink.create("bad/name", 1.0)
    with pytest.raises(netem.NetemError, match="loss"):
        netem.NetemLink.create("ok", 1.0, 0.0, 101.0)
    assert "sknchk" not in _netns_list()  # the probe link is gone, whatever the outcome
