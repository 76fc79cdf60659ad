"""The RCU's link to the site: the client session to the gateway, and the
link monitor over it.

:func:`open_uplink` opens the session (as over 4G). A client cannot open
while the router is unreachable, so opening runs under a supervision policy
(skynet.supervision): exponential backoff from ``mesh_retry_s`` up to
:data:`GATEWAY_RETRY_MAX_S`, never giving up (the RCU has nothing to do
without the gateway, and a restart would only wait again). Every failure is
logged (stderr and rcu.mcap); from :data:`PERSISTENT_FAILURES` failures on,
and every as many failures after, at ERROR. A stop between attempts ends the
wait at once; an attempt in flight is let finish (it is bounded by the
mesh's ``open_timeout_s``, and a session opened by a cancelled attempt
would be left open).

:class:`UavLinks` runs skynet.linkmon.LinkMonitor as node "rcu": it answers
the gateway's probes and probes every UAV whose liveliness token is up, so
the gateway's log holds the UAV-RCU delays (Fig. 4.10).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from skynet import keys
from skynet.linkmon import LinkMonitor
from skynet.mcaplog import LogLevel
from skynet.mesh import Mesh, MeshOpenError
from skynet.supervision import Policy, Supervisor, SupervisorState, backoff, supervise

from .config import LinkmonConfig, RcuConfig
from .journal import SENDER, Journal

log = logging.getLogger("rcu.uplink")

#: the retry delay doubles after each failure to open the session, up to this (s)
GATEWAY_RETRY_FACTOR = 2.0
GATEWAY_RETRY_MAX_S = 30.0
#: this many failures in a row make an unreachable gateway an ERROR (and every as many after)
PERSISTENT_FAILURES = 5
#: the supervisor's name, in the log and the status
UPLINK = "uplink"


class GatewayUnreachable(MeshOpenError):
    """The client session to the gateway could not be opened."""


def gateway_policy(first_s: float) -> Policy:
    """Backoff from ``first_s`` (s), doubling to :data:`GATEWAY_RETRY_MAX_S`, never giving up."""
    return backoff(first_s=first_s, factor=GATEWAY_RETRY_FACTOR, max_s=max(first_s, GATEWAY_RETRY_MAX_S))


class _Stopped(Exception):
    """Raised into the retry loop when the daemon stops after a failed attempt."""


async def open_uplink(cfg: RcuConfig, stop: asyncio.Event, journal: Journal) -> Mesh | None:
    """The client session to the gateway, or None when ``stop`` is set first.
    Raises skynet.supervision.GaveUp only if the policy gives up (this one does not)."""
    sup = Supervisor(UPLINK, gateway_policy(cfg.mesh_retry_s))

    async def attempt() -> Mesh:
        try:
            return await Mesh.connect(cfg.mesh)
        except MeshOpenError as exc:
            raise GatewayUnreachable(f"gateway not reachable ({exc})") from exc

    def on_change(s: Supervisor) -> None:
        if not s.failed:
            return
        if s.attempts % PERSISTENT_FAILURES == 0:
            journal.log(LogLevel.ERROR, f"{s.last_error}: {s.attempts} failures in a row, still retrying")
        elif journal.mcap is not None:   # supervise logs each retry on stderr; the MCAP hears it here
            journal.mcap.log(LogLevel.WARNING, SENDER, f"{s.last_error}: retrying")
        if stop.is_set():
            raise _Stopped

    run = asyncio.create_task(supervise(sup, attempt, retry_on=(GatewayUnreachable,), log=log,
                                        on_change=on_change), name="uplink")
    stopped = asyncio.create_task(stop.wait(), name="uplink-stop")
    try:
        await asyncio.wait({run, stopped}, return_when=asyncio.FIRST_COMPLETED)
        if not run.done() and sup.state is SupervisorState.RETRYING:   # waiting between attempts
            run.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await run
            return None
        try:
            return await run
        except _Stopped:
            return None
    finally:
        stopped.cancel()


class UavLinks:
    """The RCU's LinkMonitor: :meth:`follow` tracks the UAVs' liveliness,
    ``monitor.run`` probes them (two tasks, each supervised by the daemon)."""

    def __init__(self, mesh: Mesh, site: str, cfg: LinkmonConfig, journal: Journal) -> None:
        self.mesh = mesh
        self.site = site
        self._uavs: dict[str, int] = {}   # node name -> live tokens
        self.monitor = LinkMonitor(mesh, site, SENDER, self.live_uavs, rate_hz=cfg.rate_hz,
                                   timeout_s=cfg.timeout_s, report_s=cfg.report_s, window_s=cfg.window_s,
                                   mcap=journal.mcap)

    def live_uavs(self) -> list[str]:
        return sorted(n for n, c in self._uavs.items() if c > 0)

    async def follow(self) -> None:
        async with self.mesh.liveliness(keys.alive_all(self.site, "uav")) as sub:
            async for ev in sub:
                name = f"uav{ev.key.rsplit('/', 1)[-1]}"
                self._uavs[name] = max(0, self._uavs.get(name, 0) + (1 if ev.alive else -1))
