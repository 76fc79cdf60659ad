"""Sliding-window statistics of one directed link: delay (RTT/2), jitter,
loss and percentiles, from probe send and echo times. Pure: no I/O, no clock
of its own (callers pass times in ns on one clock)."""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

from skynet.messages import LinkReport

__all__ = ["percentile", "LinkSummary", "LinkStats"]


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
