"""The gateway process: Zenoh router of the site, its link monitor, the log.

The router session is the process; around it one skynet.lifecycle.Lifecycle
runs the liveliness tracker (who is up: the uavs and the RCU are probed),
the gateway's own :class:`LinkMonitor` and the recorder of every link report
of the site as protected tasks: a crash of one is logged, shown in systemd's
STATUS and retried under a backoff policy, and never takes the site's router
down. Shutdown is an ``asyncio.Event`` set by SIGTERM/SIGINT: stop the
tasks, close the router session, stop the uplink emulation, flush the MCAP;
a second signal forces exit. ``gateway ready ENDPOINT...`` goes to stdout
once the router listens, ``gateway uplink ENDPOINT ...`` when an emulated 4G
uplink is up.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import pathlib
import sys

from skynet import keys, mcaplogging
from skynet.lifecycle import Lifecycle, install_shutdown
from skynet.linkmon import LinkMonitor, report_all
from skynet.mcaplog import LogLevel, McapLog
from skynet.mesh import Mesh, Policy
from skynet.messages import LinkReport, WireError
from skynet.sdnotify import Notifier
from skynet.supervision import Supervisor, backoff

from . import netem
from .live_nodes import LiveNodes, node_name
from .router import GatewayConfig, NetemMode, router_config, tcp_target

__all__ = ["Gateway", "main"]

log = logging.getLogger("gateway")

#: the gateway's node name in the link monitor and the log
ME = "gateway"
#: reports from the rest of the site waiting to be logged
REPORT_QUEUE_MAX = 4096
#: a crashed task (liveliness, link monitor, recorder) is restarted after this, doubling to the max (s)
TASK_RETRY_FIRST_S = 1.0
TASK_RETRY_MAX_S = 30.0


class Gateway:
    """The gateway service for ``cfg``; ``out_dir`` holds ``gateway.mcap``."""

    def __init__(self, cfg: GatewayConfig, out_dir: pathlib.Path) -> None:
        self.cfg = cfg
        self.site = cfg.site
        self.out_dir = pathlib.Path(out_dir)
        self.stop = asyncio.Event()
        self.notifier = Notifier()
        self.alive = LiveNodes()
        self.recorded = 0
        self.mcap: McapLog | None = None
        self.monitor: LinkMonitor | None = None

    def peers(self) -> list[str]:
        return self.alive.names()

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
        install_shutdown(self.stop)   # until the Lifecycle takes the signals over
        self.out_dir.mkdir(parents=True, exist_ok=True)
        async with contextlib.AsyncExitStack() as stack:
            self.mcap = McapLog(self.out_dir / "gateway.mcap", profile="skynet", recorder=ME)
            stack.callback(self.mcap.close)
            stack.callback(mcaplogging.detach, mcaplogging.attach(self.mcap, ME))
            extra, uplink = await self._start_uplink(stack)
            mcfg = router_config(cfg, extra, emulation=True)
            mesh = await stack.enter_async_context(Mesh.open(mcfg))
            mesh.token(keys.alive(self.site, "gateway", 0))
            lm = cfg.linkmon
            self.monitor = LinkMonitor(mesh, self.site, ME, self.peers, rate_hz=lm.rate_hz,
                                       timeout_s=lm.timeout_s, report_s=lm.report_s,
                                       window_s=lm.window_s, mcap=self.mcap)
            async with Lifecycle(f"gateway {self.site}", notifier=self.notifier, stop=self.stop) as lc:
                policy = backoff(first_s=TASK_RETRY_FIRST_S, max_s=TASK_RETRY_MAX_S)
                lc.protected(lambda: self._track_alive(mesh), "alive", policy, on_change=self._on_change)
                lc.protected(lambda: self._record_reports(mesh), "reports", policy, on_change=self._on_change)
                lc.protected(self.monitor.run, "linkmon", policy, on_change=self._on_change)
                await self.monitor.ready.wait()
                eps = " ".join(mcfg.listen)
                self.mcap.log(LogLevel.INFO, ME, f"router listening on {eps}")
                if uplink:
                    self.mcap.log(LogLevel.INFO, ME, f"uplink {uplink}")
                    print(f"gateway uplink {uplink}", flush=True)
                print(f"gateway ready {eps}", flush=True)
                listening = f"site {self.site}: listening on {eps}"
                lc.ready(listening)
                lc.critical(self._status(lc, listening), "status")
                await lc.wait_stop()
        return 0

    def _on_change(self, sup: Supervisor) -> None:
        """A crashed task: in the log at ERROR and in the MCAP (supervise logs the retry)."""
        if sup.failed:
            log.error("%s", sup.describe(), extra=mcaplogging.SKIP_MCAP)
            if self.mcap is not None:
                self.mcap.log(LogLevel.ERROR, ME, sup.describe())

    async def _status(self, lc: Lifecycle, listening: str) -> None:
        """systemd's STATUS: what the router listens on, and any task that failed."""
        shown = listening
        while True:
            text = "; ".join([listening, *lc.problems()])
            if text != shown:
                self.notifier.status(text)
                shown = text
            await asyncio.sleep(lc.watchdog_interval_s)

    async def _track_alive(self, mesh: Mesh) -> None:
        async with mesh.liveliness(keys.alive_all(self.site)) as sub:
            async for ev in sub:
                if self.mcap is not None:
                    self.mcap.event("/gateway/alive", {"key": ev.key, "alive": ev.alive}, ev.t_ns)
                name = node_name(ev.key)
                if name is not None:
                    self.alive.update(name, ev.key, ev.alive)

    async def _record_reports(self, mesh: Mesh) -> None:
        # our own reports are logged by our LinkMonitor: remote ones only here
        async with mesh.subscribe(report_all(self.site), Policy.QUEUE, maxsize=REPORT_QUEUE_MAX,
                                  remote_only=True) as sub:
            async for s in sub:
                try:
                    LinkReport.decode(s.payload)
                except WireError:
                    continue
                self.mcap.raw(s.key, s.payload, s.t_ns)
                self.recorded += 1


def main(cfg: GatewayConfig, out_dir: pathlib.Path) -> int:
    return asyncio.run(Gateway(cfg, out_dir).run())
