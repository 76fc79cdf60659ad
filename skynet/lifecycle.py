"""Process lifecycle shared by every SkyNet process (STYLE 6, 7, 15).

:func:`install_shutdown` turns SIGTERM/SIGINT into a graceful shutdown: the
first signal sets ``stop`` (or calls ``on_first``), so the process stops its
inputs, makes its vehicle safe, flushes its log and closes its links; a
second signal forces the exit at once (uvicorn's graceful-then-forced).
:class:`Lifecycle` holds a process's tasks, critical and protected, with
readiness, the systemd watchdog and the stop.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

from .sdnotify import Notifier
from .supervision import GaveUp, Policy, Supervisor, supervise

log = logging.getLogger(__name__)


def install_shutdown(stop: asyncio.Event | None = None, *, on_first: Callable[[], None] | None = None,
                     forced_exit_code: int = 1) -> None:
    """Install the SIGTERM/SIGINT handlers on the running loop."""
    if stop is None and on_first is None:
        raise ValueError("give stop or on_first")
    loop = asyncio.get_running_loop()
    count = 0

    def on_signal() -> None:
        nonlocal count
        count += 1
        if count > 1:
            log.error("second signal: exiting now")
            os._exit(forced_exit_code)
        if on_first is not None:
            on_first()
        if stop is not None:
            stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, on_signal)


class Lifecycle:
    """The lifecycle every SkyNet process shares (after flockwave-ext): start,
    ready, watchdog, stop, with its tasks in one ``asyncio.TaskGroup``.

    * :meth:`critical` tasks are the process itself (telemetry, control): if one
      fails, the TaskGroup cancels the rest and the process exits non-zero, so
      systemd restarts it.
    * :meth:`protected` tasks (photos, camera, uplinks) run under a supervision
      policy: a failure is logged, counted in the task's :class:`Supervisor`
      (which the process publishes in its status) and retried; when the policy
      gives up the task ends, logged and visible, and nothing else is cancelled.
    * :meth:`ready` tells systemd READY=1; the watchdog pings WATCHDOG=1 at half
      of WatchdogSec while ``alive()`` (default: always) holds, so a hung event
      loop or a stalled main loop stops the pings and systemd restarts the unit.
    * :meth:`wait_stop` returns on SIGTERM/SIGINT (a second one forces the exit);
      then the process makes itself safe and leaves the ``async with``, which
      cancels the remaining tasks in reverse order of start.

    Usage::

        async with Lifecycle("agent uav1") as lc:
            lc.critical(control_loop(), "control")
            lc.protected(forwarder.run, "forwarder", backoff(max_s=10))
            lc.ready("flying")
            await lc.wait_stop()
            await make_safe()
    """

    def __init__(self, name: str, *, notifier: Notifier | None = None, stop: asyncio.Event | None = None,
                 alive: Callable[[], bool] | None = None, watchdog_default_s: float = 5.0) -> None:
        self.name = name
        self.notifier = notifier or Notifier()
        self.stop = stop or asyncio.Event()
        self.alive = alive or (lambda: True)
        self.watchdog_interval_s = Notifier.watchdog_interval_s() or watchdog_default_s
        self.supervisors: dict[str, Supervisor] = {}
        self.watchdog_pings = 0
        self._tg: asyncio.TaskGroup | None = None
        self._tasks: list[asyncio.Task[Any]] = []

    async def __aenter__(self) -> Lifecycle:
        install_shutdown(self.stop)
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self.critical(self._watchdog(), "watchdog")
        return self

    async def __aexit__(self, et: Any, exc: Any, tb: Any) -> bool | None:
        self.notifier.stopping()
        for task in reversed(self._tasks):
            task.cancel()
        assert self._tg is not None
        return await self._tg.__aexit__(et, exc, tb)

    def critical(self, coro: Coroutine[Any, Any, Any], name: str) -> asyncio.Task[Any]:
        """A task whose failure ends the process."""
        assert self._tg is not None, "use inside `async with Lifecycle(...)`"
        task = self._tg.create_task(coro, name=name)
        self._tasks.append(task)
        return task

    def protected(self, work: Callable[[], Awaitable[Any]], name: str, policy: Policy, *,
                  retry_on: tuple[type[BaseException], ...] = (Exception,),
                  on_change: Callable[[Supervisor], None] | None = None) -> Supervisor:
        """A task restarted by ``policy`` when it fails; its failure never cancels the others."""
        sup = Supervisor(name, policy)
        self.supervisors[name] = sup
        proc_log = logging.getLogger(f"skynet.{name}")

        async def run() -> None:
            try:
                await supervise(sup, work, retry_on=retry_on, log=proc_log, on_change=on_change)
            except GaveUp:
                pass  # logged by supervise and kept in sup.state for the status

        self.critical(run(), name)
        return sup

    def problems(self) -> list[str]:
        """What the supervised tasks report now (empty when all are well)."""
        return [d for d in (s.describe() for s in self.supervisors.values()) if d]

    def ready(self, status: str = "") -> None:
        self.notifier.ready(status)

    async def wait_stop(self) -> None:
        await self.stop.wait()

    async def _watchdog(self) -> None:
        while True:
            if self.alive():
                self.notifier.watchdog()
                self.watchdog_pings += 1
            else:
                log.error("%s: main loop not alive; withholding the watchdog ping", self.name)
            await asyncio.sleep(self.watchdog_interval_s)
