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

from .monitor import LinkMonitor, report_all, report_key
from .stats import LinkStats, LinkSummary, percentile

__all__ = ["LinkStats", "LinkSummary", "LinkMonitor", "percentile", "report_key", "report_all"]
