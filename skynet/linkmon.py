"""Link monitor: delay (RTT/2), jitter and loss of every mesh link (Fig. 4.10, 7.1).

Two layers:

* :class:`LinkStats` -- pure bookkeeping of one directed link ``a -> b``
  over a sliding window of probes: delay = mean of RTT/2 (ms), jitter =
  population standard deviation of RTT/2 (ms), loss = probes that timed out
  over probes resolved (%), percentiles of RTT/2. No I/O, no clock of its
  own: callers pass times in ns on one clock.
* :class:`LinkMonitor` -- the asyncio node on a :class:`skynet.mesh.Mesh`:

  - responder: subscribes ``skynet/{site}/link/probe/*/{me}`` and echoes
    each :class:`LinkProbe` on ``skynet/{site}/link/echo/{origin}/{me}``
    with ``echo=True``;
  - prober: every ``1/rate_hz`` s sends a probe to each name of
    ``peers_fn()`` on ``link/probe/{me}/{peer}``, matches echoes on
    ``link/echo/{me}/*`` by ``probe_id``, and every ``report_s`` publishes a
    :class:`LinkReport` on ``link/report/{me}/{peer}`` and logs it (and
    every echo it received) to the MCAP.

Names are node names: ``uav1``, ``uav2``, ..., ``rcu``, ``gateway``.

QoS: probes and echoes are published with ``QoS.STATE`` (best effort,
express, priority REAL_TIME) so they take the same path through Zenoh's
queues as UavState does: the delay we report is the one formation keeping
sees. They are *received* with ``Policy.QUEUE`` though, not STATE's
``LATEST``: LATEST would replace a probe not yet read by the next one of the
same key and turn a busy event loop into fake loss. Reports are published
with ``QoS.CONTROL`` (reliable): at 0.5 Hz per link they cost nothing and a
lost report is a hole in the delay histogram.

Times: RTT is measured on the prober's clock, ``time.time_ns()`` at send
and the receive stamp Zenoh's callback put on the echo (``Sample.t_ns``),
so the prober's event-loop latency on receipt is not counted; the
responder's is (it is part of what a node sees).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import logging
import math
import secrets
import time
from collections.abc import Callable, Iterable
from typing import Any

from skynet import keys
from skynet.messages import LinkProbe, LinkReport, WireError

__all__ = ["LinkStats", "LinkSummary", "LinkMonitor", "percentile"]

log = logging.getLogger("linkmon")


# --------------------------------------------------------------------------- pure stats


def percentile(sorted_values: list[float], q: float) -> float:
    """Percentile ``q`` in [0, 100] of ascending ``sorted_values`` by linear
    interpolation between closest ranks (numpy's default); NaN when empty."""
    if not sorted_values:
        return math.nan
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile {q} is not in [0, 100]")
    pos = (len(sorted_values) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)


@dataclasses.dataclass(frozen=True, slots=True)
class LinkSummary:
    """Statistics of one link over the window. Delays are RTT/2 in ms;
    ``n`` probes echoed in time, ``lost`` timed out, ``pending`` still
    waiting (not counted in the loss)."""

    a: str
    b: str
    n: int
    lost: int
    pending: int
    delay_ms: float
    jitter_ms: float
    loss_pct: float
    min_ms: float
    p50_ms: float
    p90_ms: float
    p99_ms: float
    max_ms: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: NaN (no data) becomes None."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = None if isinstance(v, float) and math.isnan(v) else v
        return out


class LinkStats:
    """Sliding-window statistics of the directed link ``a -> b``.

    ``sent(probe_id, t_ns)`` registers a probe; ``echoed(probe_id, t_ns)``
    resolves it (RTT = t_ns - send time) unless it is unknown or older than
    ``timeout_s`` (then it was already, or is now, counted lost);
    ``expire(now_ns)`` counts probes without an echo after ``timeout_s`` as
    lost. Resolved probes older than ``window_s`` (by send time) leave the
    window. All times in ns on the caller's clock.

    Loss is measured on an established link: until the first echo every
    probe counts as lost (a peer that never answers shows 100 %); the first
    echo forgets the probes sent before it, which met a responder or a
    route not up yet (start-up, not loss).
    """

    def __init__(self, a: str, b: str, *, window_s: float = 10.0, timeout_s: float = 1.0,
                 max_pending: int = 10_000) -> None:
        if window_s <= 0 or timeout_s <= 0:
            raise ValueError("window_s and timeout_s must be positive")
        self.a = a
        self.b = b
        self.window_ns = int(window_s * 1e9)
        self.timeout_ns = int(timeout_s * 1e9)
        self.max_pending = max_pending
        self._pending: collections.OrderedDict[int, int] = collections.OrderedDict()
        # (t_send_ns, delay_ms or None for lost), in send order
        self._done: collections.deque[tuple[int, float | None]] = collections.deque()
        self.total_sent = 0
        self.total_echoed = 0
        self.total_lost = 0
        self.late = 0  # echoes after the timeout, or of unknown probes
        self.established = False  # an echo came back once
        self.forgotten = 0  # probes before the first echo, not counted as lost

    def sent(self, probe_id: int, t_ns: int) -> None:
        if probe_id in self._pending:
            raise ValueError(f"probe {probe_id} of {self.a}->{self.b} is already pending")
        self._pending[probe_id] = t_ns
        self.total_sent += 1
        while len(self._pending) > self.max_pending:  # a peer that never answers
            _, t0 = self._pending.popitem(last=False)
            self._resolve(t0, None)

    def echoed(self, probe_id: int, t_ns: int) -> float | None:
        """The probe's delay RTT/2 in ms, or None (unknown, duplicate or late)."""
        t0 = self._pending.pop(probe_id, None)
        if t0 is None:
            self.late += 1
            return None
        rtt = t_ns - t0
        if rtt > self.timeout_ns:
            self.late += 1
            self._resolve(t0, None)
            return None
        delay_ms = max(rtt, 0) / 2e6  # RTT/2, ns -> ms
        if not self.established:
            self._establish(t0)
        self._resolve(t0, delay_ms)
        return delay_ms

    def _establish(self, t0: int) -> None:
        """First echo: forget the probes sent before it (the peer's responder
        or the route to it was not up yet: that is start-up, not loss)."""
        self.established = True
        self._done = collections.deque((t, d) for t, d in self._done if d is not None)
        for pid in [p for p, t in self._pending.items() if t < t0]:
            del self._pending[pid]
            self.forgotten += 1
        self.forgotten += self.total_lost
        self.total_lost = 0

    def expire(self, now_ns: int) -> int:
        """Count probes older than the timeout as lost; the number expired."""
        n = 0
        while self._pending:
            pid, t0 = next(iter(self._pending.items()))
            if now_ns - t0 <= self.timeout_ns:
                break
            del self._pending[pid]
            self._resolve(t0, None)
            n += 1
        return n

    def _resolve(self, t_send_ns: int, delay_ms: float | None) -> None:
        if delay_ms is None:
            self.total_lost += 1
        else:
            self.total_echoed += 1
        self._done.append((t_send_ns, delay_ms))

    def _trim(self, now_ns: int) -> None:
        while self._done and now_ns - self._done[0][0] > self.window_ns:
            self._done.popleft()

    def summary(self, now_ns: int) -> LinkSummary:
        """Expire, trim the window to ``now_ns`` and summarise it."""
        self.expire(now_ns)
        self._trim(now_ns)
        delays = sorted(d for _, d in self._done if d is not None)
        lost = sum(1 for _, d in self._done if d is None)
        n = len(delays)
        if n:
            mean = math.fsum(delays) / n
            # population standard deviation of RTT/2: the jitter of Fig. 4.10
            std = math.sqrt(math.fsum((d - mean) ** 2 for d in delays) / n)
        else:
            mean = std = math.nan
        resolved = n + lost
        return LinkSummary(
            a=self.a, b=self.b, n=n, lost=lost, pending=len(self._pending),
            delay_ms=mean, jitter_ms=std,
            loss_pct=100.0 * lost / resolved if resolved else math.nan,
            min_ms=delays[0] if n else math.nan, p50_ms=percentile(delays, 50),
            p90_ms=percentile(delays, 90), p99_ms=percentile(delays, 99),
            max_ms=delays[-1] if n else math.nan)

    def report(self, *, sender: str, seq: int, t_ns: int, now_ns: int | None = None) -> LinkReport | None:
        """The window as a LinkReport (header ``sender``/``seq``/``t_ns``),
        or None while no probe has been resolved. ``now_ns`` (default
        ``t_ns``) is the time on the probe clock."""
        s = self.summary(t_ns if now_ns is None else now_ns)
        if s.n + s.lost == 0:
            return None
        # a link with every probe lost has no delay: report 0 with loss 100 %
        return LinkReport(sender=sender, seq=seq, t_ns=t_ns, a=self.a, b=self.b, n=s.n,
                          delay_ms=0.0 if s.n == 0 else s.delay_ms,
                          jitter_ms=0.0 if s.n == 0 else s.jitter_ms, loss_pct=s.loss_pct)


# --------------------------------------------------------------------------- the node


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
            from skynet.mesh import Policy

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
        from skynet.mesh import MeshError, QoS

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
            except (MeshError, keys.KeyError_, WireError):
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
        from skynet.mesh import MeshError, QoS

        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while True:
            for peer in self._peers():
                st = self.stats.get(peer)
                if st is None:
                    try:
                        key = _probe_key(self.site, self.me, peer)
                    except keys.KeyError_:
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
        from skynet.mesh import MeshError, QoS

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
                    self.mcap.event(f"/link/summary/{self.me}/{peer}",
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
