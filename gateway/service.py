"""The gateway process: Zenoh router of the site, its link monitor, the log.

One ``asyncio.TaskGroup``: the liveliness tracker (who is up: the uavs and
the RCU are probed), the gateway's own :class:`LinkMonitor`, the recorder
of every link report of the site and the systemd watchdog. Shutdown is an
``asyncio.Event`` set by SIGTERM/SIGINT: stop the tasks, close the router
session, stop the uplink emulation, flush the MCAP; a second signal forces
exit. ``gateway ready ENDPOINT...`` goes to stdout once the router listens,
``gateway uplink ENDPOINT ...`` when an emulated 4G uplink is up.

Also :func:`run_linkmon`, the standalone link monitor behind ``skynet
linkmon`` (a probe node for tests and for measuring a link by hand).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import pathlib
import sys
import threading

from skynet import keys
from skynet.lifecycle import install_shutdown
from skynet.linkmon import LinkMonitor, report_all
from skynet.mcaplog import LogLevel, McapLog
from skynet.mesh import Mesh, MeshConfig, Policy
from skynet.messages import LinkReport, WireError
from skynet.sdnotify import Notifier

from . import netem
from .router import GatewayConfig, NetemMode, router_config, tcp_target

log = logging.getLogger("gateway")

ME = "gateway"


def node_name(key: str) -> str | None:
    """The node name of a liveliness key (``alive/uav/3`` -> ``uav3``,
    ``alive/rcu/*`` -> ``rcu``); None for the gateway and anything else."""
    try:
        k = keys.parse(key)
    except keys.KeyExprError:
        return None
    if k.kind != "alive":
        return None
    if k.role == "uav":
        return f"uav{k.ident}"
    if k.role == "rcu":
        return "rcu"
    return None


class Gateway:
    """The gateway service for ``cfg``; ``out_dir`` holds ``gateway.mcap``."""

    def __init__(self, cfg: GatewayConfig, out_dir: pathlib.Path) -> None:
        self.cfg = cfg
        self.site = cfg.site
        self.out_dir = pathlib.Path(out_dir)
        self.stop = asyncio.Event()
        self.notifier = Notifier()
        self.alive: dict[str, set[str]] = {}  # node name -> liveliness keys
        self.recorded = 0
        self.mcap: McapLog | None = None
        self.monitor: LinkMonitor | None = None

    def peers(self) -> list[str]:
        return sorted(n for n, ks in self.alive.items() if ks)

    async def _start_uplink(self, stack: contextlib.AsyncExitStack) -> tuple[tuple[str, ...], str]:
        """Bring up the emulated 4G uplink; (extra listen endpoints, description)."""
        ne = self.cfg.netem
        mode = ne.mode
        if mode is NetemMode.OFF:
            return (), ""
        if mode is NetemMode.AUTO:
            check = netem.available()
            mode = NetemMode.NETNS if check else NetemMode.RELAY
            if not check:
                print(f"gateway: tc netem unavailable ({check.reason}); using the user-space relay",
                      file=sys.stderr, flush=True)
        figures = f"{ne.delay_ms:g}+-{ne.jitter_ms:g}ms loss {ne.loss_pct:g}%"
        if mode is NetemMode.NETNS:
            check = netem.available()
            if not check:
                raise netem.NetemError(f"netem mode 'netns': {check.reason}")
            link = await asyncio.to_thread(netem.NetemLink.create, ne.name, ne.delay_ms,
                                           ne.jitter_ms, ne.loss_pct)
            stack.callback(link.destroy)
            ep = f"tcp/{link.host_ip}:{ne.uplink_port}"
            return (ep,), f"{ep} netns {link.ns} {figures}"
        host, port = tcp_target(self.cfg.mesh.listen)
        relay = netem.DelayRelay(ne.uplink_host, ne.uplink_port, host, port, delay_ms=ne.delay_ms,
                                 jitter_ms=ne.jitter_ms, loss_pct=ne.loss_pct)
        await relay.start()
        stack.push_async_callback(relay.close)
        return (), f"{relay.endpoint} relay {figures}"

    async def run(self) -> int:
        cfg = self.cfg
        install_shutdown(self.stop)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        async with contextlib.AsyncExitStack() as stack:
            self.mcap = McapLog(self.out_dir / "gateway.mcap", profile="skynet")
            stack.callback(self.mcap.close)
            extra, uplink = await self._start_uplink(stack)
            mcfg = router_config(cfg, extra)
            mesh = await stack.enter_async_context(Mesh.open(mcfg))
            mesh.token(keys.alive(self.site, "gateway", 0))
            lm = cfg.linkmon
            self.monitor = LinkMonitor(mesh, self.site, ME, self.peers, rate_hz=lm.rate_hz,
                                       timeout_s=lm.timeout_s, report_s=lm.report_s,
                                       window_s=lm.window_s, mcap=self.mcap)
            async with asyncio.TaskGroup() as tg:
                tasks = [
                    tg.create_task(self._track_alive(mesh), name="alive"),
                    tg.create_task(self._record_reports(mesh), name="reports"),
                    tg.create_task(self.monitor.run(), name="linkmon"),
                    tg.create_task(self._watchdog(), name="watchdog"),
                ]
                await self.monitor.ready.wait()
                eps = " ".join(mcfg.listen)
                self.mcap.log(LogLevel.INFO, ME, f"router listening on {eps}")
                if uplink:
                    self.mcap.log(LogLevel.INFO, ME, f"uplink {uplink}")
                    print(f"gateway uplink {uplink}", flush=True)
                print(f"gateway ready {eps}", flush=True)
                self.notifier.ready(f"site {self.site}: listening on {eps}")
                await self.stop.wait()
                self.notifier.stopping()
                for t in tasks:
                    t.cancel()
        return 0

    async def _track_alive(self, mesh: Mesh) -> None:
        async with mesh.liveliness(keys.alive_all(self.site)) as sub:
            async for ev in sub:
                if self.mcap is not None:
                    self.mcap.event("/gateway/alive", {"key": ev.key, "alive": ev.alive}, ev.t_ns)
                name = node_name(ev.key)
                if name is None:
                    continue
                ks = self.alive.setdefault(name, set())
                (ks.add if ev.alive else ks.discard)(ev.key)

    async def _record_reports(self, mesh: Mesh) -> None:
        # our own reports are logged by our LinkMonitor: remote ones only here
        async with mesh.subscribe(report_all(self.site), Policy.QUEUE, maxsize=4096,
                                  remote_only=True) as sub:
            async for s in sub:
                try:
                    LinkReport.decode(s.payload)
                except WireError:
                    continue
                self.mcap.raw(s.key, s.payload, s.t_ns)
                self.recorded += 1

    async def _watchdog(self) -> None:
        interval = Notifier.watchdog_interval_s()
        if interval is None:
            return
        while True:
            self.notifier.watchdog()
            await asyncio.sleep(interval)


def main(cfg: GatewayConfig, out_dir: pathlib.Path) -> int:
    return asyncio.run(Gateway(cfg, out_dir).run())


# --------------------------------------------------------------------------- skynet linkmon


async def run_linkmon(mesh_cfg: MeshConfig, site: str, me: str, peers: list[str] | None, *,
                      token: str | None, rate_hz: float, report_s: float, timeout_s: float,
                      window_s: float = 10.0,
                      mcap_path: pathlib.Path | None, watch_stdin_eof: bool = False) -> int:
    """A link-monitor node: prints ``linkmon ready`` then one ``report
    {json}`` line per LinkReport it publishes, until SIGTERM/SIGINT (or,
    with ``watch_stdin_eof``, stdin closes). ``peers`` None: follow the site's liveliness (uavs, rcu,
    gateway); [] responder only."""
    stop = asyncio.Event()
    install_shutdown(stop)
    alive: dict[str, set[str]] = {}

    def peers_fn() -> list[str]:
        if peers is not None:
            return peers
        return sorted(n for n, ks in alive.items() if ks)

    def on_report(r: LinkReport) -> None:
        s = mon.summaries().get((r.a, r.b))
        print("report " + json.dumps({"a": r.a, "b": r.b, "n": r.n, "delay_ms": r.delay_ms,
                                      "jitter_ms": r.jitter_ms, "loss_pct": r.loss_pct,
                                      "p50_ms": s.to_dict()["p50_ms"] if s else None,
                                      "p99_ms": s.to_dict()["p99_ms"] if s else None}),
              flush=True)

    async def track(mesh: Mesh) -> None:
        async with mesh.liveliness(keys.alive_all(site)) as sub:
            async for ev in sub:
                name = node_name(ev.key) or ("gateway" if "/alive/gateway/" in ev.key else None)
                if name is not None:
                    ks = alive.setdefault(name, set())
                    (ks.add if ev.alive else ks.discard)(ev.key)

    loop = asyncio.get_running_loop()

    def watch_stdin() -> None:  # a daemon thread: never holds up the exit
        with contextlib.suppress(Exception):
            sys.stdin.read()
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(stop.set)

    async with contextlib.AsyncExitStack() as stack:
        mcap = None
        if mcap_path is not None:
            mcap = McapLog(mcap_path)
            stack.callback(mcap.close)
        mesh = await stack.enter_async_context(Mesh.open(mesh_cfg))
        if token:
            role, _, ident = token.partition("/")
            mesh.token(keys.alive(site, role, ident))
        mon = LinkMonitor(mesh, site, me, None if peers == [] else peers_fn, rate_hz=rate_hz,
                          report_s=report_s, timeout_s=timeout_s, window_s=window_s, mcap=mcap,
                          on_report=on_report)
        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(mon.run()), tg.create_task(track(mesh))]
            if watch_stdin_eof:
                threading.Thread(target=watch_stdin, daemon=True).start()
            await mon.ready.wait()
            print(f"linkmon ready {me}", flush=True)
            await stop.wait()
            for t in tasks:
                t.cancel()
    return 0

