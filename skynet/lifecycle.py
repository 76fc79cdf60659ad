"""Process lifecycle shared by every SkyNet process (STYLE 7).

:func:`install_shutdown` turns SIGTERM/SIGINT into a graceful shutdown: the
first signal sets ``stop`` (or calls ``on_first``), so the process stops its
inputs, makes its vehicle safe, flushes its log and closes its links; a
second signal forces the exit at once (uvicorn's graceful-then-forced).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
from collections.abc import Callable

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
