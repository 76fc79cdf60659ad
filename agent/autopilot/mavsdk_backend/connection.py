"""One MAVSDK instance, its autopilot system and plugins, and the requests in flight.

URLs: ``tcp:HOST:PORT`` -> ``tcpout://HOST:PORT``, ``udpin:HOST:PORT`` ->
``udpin://HOST:PORT``; a URL already in MAVSDK's form (``scheme://...``) is
passed on. MAVSDK reconnects a dropped link by itself; the backend only
watches ``is_connected_state``.

Blocking: every MAVSDK call that may block runs in the default executor
(``mavsdk.asyncio`` does that); subscriptions arrive on MAVSDK's thread and
are handed to the loop with ``call_soon_threadsafe`` by ``mavsdk.asyncio``. A
blocking call cannot be cancelled, and one still blocked when
``Mavsdk.destroy()`` runs never returns (its thread then blocks interpreter
exit), so every request is tracked (:class:`Requests`) and :meth:`Session.close`
waits for them (MAVSDK times them out itself) before destroying.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

from mavsdk import LogLevel, MavsdkError, log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.camera import CameraAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from ..base import CommandTimeout, NotConnected
from .errors import translate

log = logging.getLogger(__name__)
_mavsdk_log = logging.getLogger("mavsdk")

#: MAVSDK log lines repeated at every send while the link is down: logged at DEBUG.
NOISY_PREFIXES = ("Sending message failed", "Connect error")
_LEVELS = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING,
           LogLevel.ERROR: logging.ERROR}
#: How long close() waits for requests still blocked in MAVSDK (s); MAVSDK times them out within seconds.
DRAIN_TIMEOUT_S = 30.0


def to_mavsdk_url(url: str) -> str:
    """``tcp:HOST:PORT`` -> ``tcpout://HOST:PORT``; ``udpin:HOST:PORT`` -> ``udpin://HOST:PORT``."""
    if "://" in url:
        return url
    try:
        scheme, host, port = url.split(":")
        int(port)
    except ValueError:
        scheme = ""
    if scheme == "tcp":
        return f"tcpout://{host}:{port}"
    if scheme == "udpin":
        return f"udpin://{host}:{port}"
    raise ValueError(f"autopilot url {url!r}: expected tcp:HOST:PORT, udpin:HOST:PORT or a MAVSDK url")


def route_mavsdk_log() -> None:
    """Send MAVSDK's own log lines to Python logging (process-wide, as MAVSDK's is)."""

    def on_log(level, message, file, line):  # MAVSDK's thread; logging is thread-safe
        lvl = _LEVELS.get(level, logging.INFO)
        if message.startswith(NOISY_PREFIXES):
            lvl = logging.DEBUG
        _mavsdk_log.log(lvl, "%s (%s:%s)", message, file, line)
        return True  # suppress MAVSDK's own printing

    log_subscribe(on_log)


@dataclasses.dataclass(frozen=True, slots=True)
class Plugins:
    """The MAVSDK plugins the backend uses, on one system."""

    telemetry: TelemetryAsync
    action: ActionAsync
    offboard: OffboardAsync
    param: ParamAsync
    camera: CameraAsync
    direct: MavlinkDirectAsync

    @classmethod
    def of(cls, system: System) -> Plugins:
        return cls(TelemetryAsync(system), ActionAsync(system), OffboardAsync(system), ParamAsync(system),
                   CameraAsync(system), MavlinkDirectAsync(system))


class Requests:
    """MAVSDK requests whose executor thread has not returned yet."""

    def __init__(self) -> None:
        self._inflight: set[asyncio.Future] = set()

    def track(self, aw: Awaitable) -> asyncio.Future:
        """Run a MAVSDK request as its own task, kept until its thread returns (cancelling
        the caller does not stop a blocking MAVSDK call)."""
        fut = asyncio.ensure_future(aw)
        self._inflight.add(fut)
        fut.add_done_callback(self._inflight.discard)
        fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # retrieved: no warning
        return fut

    async def drain(self, timeout_s: float) -> int:
        """Wait for the requests in flight; the number still blocked after ``timeout_s``."""
        if not self._inflight:
            return 0
        _, stuck = await asyncio.wait(set(self._inflight), timeout=timeout_s)
        return len(stuck)


async def pump(name: str, gen: Callable[[], AsyncIterator], handler: Callable[[Any], bool],
               on_change: Callable[[], None]) -> None:
    """Feed one MAVSDK subscription to ``handler``; call ``on_change`` when it returns True.
    A bad sample is logged, not fatal."""
    agen = gen()
    try:
        async for item in agen:
            try:
                if handler(item):
                    on_change()
            except Exception:
                log.exception("bad MAVSDK %s sample", name)
    finally:
        with contextlib.suppress(Exception):
            await agen.aclose()


class Session:
    """A Mavsdk instance (our system/component ids, as a companion computer) and the
    first autopilot it finds, with its plugins."""

    def __init__(self, system_id: int, component_id: int, route_log: bool) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.route_log = route_log
        self.requests = Requests()
        self.mavsdk: Mavsdk | None = None
        self.system: System | None = None
        self.plugins: Plugins | None = None
        self.autopilot_name = ""
        self._sysid: int | None = None

    @property
    def is_ardupilot(self) -> bool:
        return "ARDU" in self.autopilot_name.upper()

    async def add_connection(self, murl: str) -> None:
        """Create the Mavsdk instance (once) and open ``murl``; NotConnected if MAVSDK cannot."""
        if self.mavsdk is not None:
            return
        if self.route_log:
            route_mavsdk_log()
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        cfg.system_id = self.system_id
        cfg.component_id = self.component_id
        self.mavsdk = Mavsdk(cfg)
        try:
            await self.mavsdk.add_any_connection(murl)
        except MavsdkConnectionError as exc:
            raise NotConnected(f"MAVSDK could not open {murl}: {exc}") from exc

    async def find_autopilot(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for an autopilot; True once one is known (with its plugins)."""
        if self.system is not None:
            return True
        system = await self.mavsdk.first_autopilot(timeout_s)
        if system is None:
            return False
        self.system = system
        self.autopilot_name = (await system.autopilot_type()).name
        self.plugins = Plugins.of(system)
        return True

    def sysid(self) -> int:
        """The autopilot's MAVLink system id."""
        if self._sysid is None:
            self._sysid = self.system._system.get_system_id()
        return self._sysid

    async def call(self, command: int | str, request: Callable[[], Awaitable], timeout_s: float,
                   last_text: Callable[[], str]) -> Any:
        """Run one MAVSDK request (``request()`` makes its awaitable) within ``timeout_s``;
        its error becomes CommandRefused/CommandTimeout/NotConnected."""
        t0 = time.monotonic()
        try:
            return await asyncio.wait_for(asyncio.shield(self.requests.track(request())), timeout_s)
        except TimeoutError:
            raise CommandTimeout(command, timeout_s) from None
        except MavsdkError as exc:
            raise translate(exc, command, time.monotonic() - t0, last_text()) from exc

    async def close(self) -> None:
        """Wait for the requests in flight, then destroy the Mavsdk instance (off the loop:
        destroy() joins MAVSDK's threads)."""
        stuck = await self.requests.drain(DRAIN_TIMEOUT_S)
        if stuck:
            log.error("closing MAVSDK with %d requests still blocked", stuck)
        if self.mavsdk is not None:
            mv, self.mavsdk = self.mavsdk, None
            await asyncio.get_running_loop().run_in_executor(None, mv.destroy)
        self.system = None
