"""Python logging into the MCAP's ``/log``: warnings, errors, and the lines marked for it.

``attach(mcap, "agent/uav2")`` adds a handler to the root logger that
writes every record at WARNING or above, and every record logged with
``extra=TO_MCAP`` at any level (the autopilot's STATUSTEXT), to
``/log`` as foxglove.Log named after the process and drone, with the
source file and line. Writing only enqueues (McapLog never blocks).
"""

from __future__ import annotations

import logging

from skynet.foxglove import LogLevel
from skynet.mcaplog import McapLog
from skynet.mcaptopics import LOG_TOPIC

#: ``log.info(..., extra=TO_MCAP)`` sends an INFO line to /log too.
MCAP_FLAG = "skynet_to_mcap"
TO_MCAP = {MCAP_FLAG: True}
#: ``log.warning(..., extra=SKIP_MCAP)``: a line its caller writes to /log itself.
SKIP_FLAG = "skynet_mcap_skip"
SKIP_MCAP = {SKIP_FLAG: True}

_LEVELS = ((logging.CRITICAL, LogLevel.FATAL), (logging.ERROR, LogLevel.ERROR),
           (logging.WARNING, LogLevel.WARNING), (logging.INFO, LogLevel.INFO),
           (logging.DEBUG, LogLevel.DEBUG))


def foxglove_level(levelno: int) -> LogLevel:
    for py, fx in _LEVELS:
        if levelno >= py:
            return fx
    return LogLevel.UNKNOWN


class McapHandler(logging.Handler):
    """Hands log records to an McapLog (see the module docstring)."""

    def __init__(self, mcap: McapLog, name: str) -> None:
        super().__init__(logging.DEBUG)
        self.mcap = mcap
        self.name_ = name

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(record, SKIP_FLAG, False):
            return
        if record.levelno < logging.WARNING and not getattr(record, MCAP_FLAG, False):
            return
        try:
            text = record.getMessage()
        except Exception:  # a bad format string must not break the caller
            text = str(record.msg)
        self.mcap.log(foxglove_level(record.levelno), self.name_, text, int(record.created * 1e9),
                      file=record.pathname, line=max(0, record.lineno or 0), topic=LOG_TOPIC)


def attach(mcap: McapLog, name: str) -> McapHandler:
    """Add a handler for ``mcap`` to the root logger; remove it with :func:`detach`."""
    h = McapHandler(mcap, name)
    root = logging.getLogger()
    root.addHandler(h)
    if root.level > logging.INFO or root.level == logging.NOTSET:
        # INFO lines marked TO_MCAP must reach the handler; the other handlers keep their level
        for other in root.handlers:
            if other is not h and other.level == logging.NOTSET:
                other.setLevel(root.getEffectiveLevel())
        root.setLevel(logging.INFO)
    return h


def detach(h: McapHandler) -> None:
    logging.getLogger().removeHandler(h)
