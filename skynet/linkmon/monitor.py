"""The link-monitor node on a mesh: answers the probes addressed to it,
probes its peers, matches their echoes and publishes a LinkReport per link."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import time
from collections.abc import Callable, Iterable
from typing import Any

from skynet import keys
from skynet.mesh import MeshError, Policy, QoS
from skynet.messages import LinkProbe, LinkReport, WireError

from .stats import LinkStats, LinkSummary

__all__ = ["LinkMonitor", "report_key", "report_all"]

log = logging.getLogger("linkmon")


def _probe_key(site: str, origin: str, target: str) -> str:
    return keys.link(site, "probe", origin, target)


def _echo_key(site: str, origin: str, target: str) -> str:
    return keys.link(site, "echo", origin, target)


def report_key(site: str, a: str, b: str) -> str:
    """``skynet/{site}/link/report/{a}/{b}``."""
    return keys.link(site, "report", a, b)


def report_all(site: str) -> str:
    """Every link report of the site."""
    return f"{keys.link(site, 'report')}/**"


class LinkMonitor:
    """Probe the links from node ``me`` to the names ``peers_fn()`` returns,
    and answer the probes of others.

    ``mesh`` an open :class:`skynet.mesh.Mesh`; ``peers_fn`` a callable
    returning the node names to probe now (e.g. ``["uav2", "uav3", "rcu"]``;
    called every probe round, so it may follow liveliness), or None for a
    responder only. ``rate_hz`` probes per second per peer, ``timeout_s``
    after which a probe without echo is lost, ``report_s`` the report
    period, ``window_s`` the statistics window, ``mcap`` an optional
    :class:`skynet.mcaplog.McapLog` for reports and echoes, ``pad_bytes``
    of padding per probe (to measure a larger message). ``respond=False``
    disables the responder (when another monitor of the same name answers).

    ``await run()`` until cancelled (put it in the process's TaskGroup);
    ``reports()`` the latest LinkReport per (me, peer); ``summaries()`` the
    current :class:`LinkSummary` per link, with percentiles.
    """

    def __init__(self, mesh: Any, site: str, me: str,
                 peers_fn: Callable[[], Iterable[str]] | None = None, *,
                 rate_hz: float = 2.0, timeout_s: float = 1.0, report_s: float = 2.0,
                 window_s: float = 10.0, mcap: Any = None, pad_bytes: int = 0,
                 respond: bool = True,
                 on_report: Callable[[LinkReport], None] | None = None) -> None:
        if rate_hz <= 0 or timeout_s <= 0 or report_s <= 0:
            raise ValueError("rate_hz, timeout_s and report_s must be positive")
        keys.link(site, me)  # validates both as key chunks
        self.mesh = mesh
        self.site = site
        self.me = me
        self.peers_fn = peers_fn
        self.rate_hz = float(rate_hz)
        self.timeout_s = float(timeout_s)
        self.report_s = float(report_s)
        self.window_s = float(window_s)
        self.mcap = mcap
        self.pad = bytes(pad_bytes)
        self.respond = respond
        self.on_report = on_report
        self.stats: dict[str, LinkStats] = {}
        self._reports: dict[tuple[str, str], LinkReport] = {}
        self._seq = 0
        self._next_id = secrets.randbits(40) << 20  # distinct from a previous run's ids
        self.echoes_sent = 0
        self.bad = 0
        self.ready = asyncio.Event()

    # -- public
    def reports(self) -> dict[tuple[str, str], LinkReport]:
        """The latest LinkReport of each link (me, peer)."""
        return dict(self._reports)

    def summaries(self) -> dict[tuple[str, str], LinkSummary]:
        now = time.time_ns()
        return {(self.me, b): s.summary(now) for b, s in self.stats.items()}

    async def run(self) -> None:
        """Responder and prober until cancelled."""
        async with contextlib.AsyncExitStack() as stack:
            subs = []
            if self.respond:
                subs.append(stack.enter_context(_closing(self.mesh.subscribe(
                    f"{keys.link(self.site, 'probe')}/*/{self.me}", Policy.QUEUE, maxsize=4096))))
            if self.peers_fn is not None:
                echoes = stack.enter_context(_closing(self.mesh.subscribe(
                    f"{keys.link(self.site, 'echo', self.me)}/*", Policy.QUEUE, maxsize=4096)))
            async with asyncio.TaskGroup() as tg:
                if self.respond:
                    tg.create_task(self._respond(subs[0]), name=f"linkmon-{self.me}-respond")
                if self.peers_fn is not None:
                    tg.create_task(self._collect(echoes), name=f"linkmon-{self.me}-echoes")
                    tg.create_task(self._probe(), name=f"linkmon-{self.me}-probe")
                    tg.create_task(self._report(), name=f"linkmon-{self.me}-report")
                self.ready.set()

    # -- internals
    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    async def _respond(self, sub: Any) -> None:
        async for s in sub:
            try:
                p = LinkProbe.decode(s.payload)
            except WireError:
                self.bad += 1
                continue
            if p.echo or p.target != self.me:
                self.bad += 1
                continue
            now = time.time_ns()
            echo = LinkProbe(sender=self.me, seq=self._next_seq(), t_ns=now, probe_id=p.probe_id,
                             origin=p.origin, target=self.me, t_send_ns=p.t_send_ns,
                             echo=True, t_echo_ns=now, pad=p.pad)
            try:
                self.mesh.put(_echo_key(self.site, p.origin, self.me), echo.encode(), QoS.STATE)
            except (MeshError, keys.KeyExprError, WireError):
                self.bad += 1
                continue
            self.echoes_sent += 1

    async def _collect(self, sub: Any) -> None:
        async for s in sub:
            try:
                p = LinkProbe.decode(s.payload)
            except WireError:
                self.bad += 1
                continue
            st = self.stats.get(p.target)
            if not p.echo or p.origin != self.me or st is None:
                self.bad += 1
                continue
            if st.echoed(p.probe_id, s.t_ns) is not None and self.mcap is not None:
                self.mcap.raw(s.key, s.payload, s.t_ns)

    def _peers(self) -> list[str]:
        try:
            names = list(self.peers_fn()) if self.peers_fn is not None else []
        except Exception:  # a peers_fn bug must not stop the monitor
            log.exception("peers_fn failed")
            return []
        return [n for n in dict.fromkeys(names) if n != self.me]

    async def _probe(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while True:
            for peer in self._peers():
                st = self.stats.get(peer)
                if st is None:
                    try:
                        _probe_key(self.site, self.me, peer)   # raises for a bad node name
                    except keys.KeyExprError:
                        log.warning("not a node name: %r", peer)
                        continue
                    st = self.stats[peer] = LinkStats(self.me, peer, window_s=self.window_s,
                                                      timeout_s=self.timeout_s)
                self._next_id += 1
                t = time.time_ns()
                probe = LinkProbe(sender=self.me, seq=self._next_seq(), t_ns=t,
                                  probe_id=self._next_id, origin=self.me, target=peer,
                                  t_send_ns=t, pad=self.pad)
                st.sent(probe.probe_id, t)
                try:
                    self.mesh.put(_probe_key(self.site, self.me, peer), probe.encode(), QoS.STATE)
                except MeshError:
                    return  # the mesh closed under us: the owner is shutting down
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind (loop stalled): do not burst to catch up
                next_t = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))

    async def _report(self) -> None:
        while True:
            await asyncio.sleep(self.report_s)
            for peer, st in list(self.stats.items()):
                now = time.time_ns()
                rep = st.report(sender=self.me, seq=self._next_seq(), t_ns=now)
                if rep is None:
                    continue
                key = report_key(self.site, self.me, peer)
                payload = rep.encode()
                self._reports[(self.me, peer)] = rep
                if self.mcap is not None:
                    self.mcap.raw(key, payload, now)
                    # percentiles do not fit LinkReport: they go to the log only
                    self.mcap.event(f"/{self.me}/link/summary/{peer}",
                                    st.summary(now).to_dict(), now)
                try:
                    self.mesh.put(key, payload, QoS.CONTROL)
                except MeshError:
                    return
                if self.on_report is not None:
                    self.on_report(rep)
            # forget peers no longer probed once their window is empty
            active = set(self._peers())
            for peer in [p for p, s in self.stats.items() if p not in active]:
                s = self.stats[peer].summary(time.time_ns())
                if s.n + s.lost + s.pending == 0:
                    del self.stats[peer]


@contextlib.contextmanager
def _closing(sub: Any):
    try:
        yield sub
    finally:
        sub.close()
