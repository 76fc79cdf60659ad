"""What the RCU records about itself: its log lines (stderr and ``rcu.mcap``),
the header of every message it sends, and its counters.

Every component of the daemon (plan service, photo intake, detection) writes
through one :class:`Journal`, so a log line reaches both the process log and
the MCAP, and the RCU's messages (PhotoAck, Detection) share one sequence.
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import time
from collections.abc import Mapping
from typing import Any

from skynet import mcaplogging
from skynet.mcaplog import LogLevel, McapLog
from skynet.mcaptopics import LOG_TOPIC, mesh_topic

from .scene_log import DefectScene

log = logging.getLogger("rcu")

#: the ``sender`` of every message the RCU sends, and its name in the MCAP log
SENDER = "rcu"

#: the log file's name in ``log_dir``; a previous run's is renamed with its time
MCAP_NAME = "rcu.mcap"


@dataclasses.dataclass(slots=True)
class Counters:
    """What the daemon did since it started (written to the MCAP at stop)."""

    plan_queries: int = 0
    photo_queries: int = 0
    stored: int = 0
    duplicates: int = 0
    conflicts: int = 0
    bad_photos: int = 0
    refused: int = 0          # decoded, but its claims disagree with its key or the mission
    store_errors: int = 0
    detected: int = 0
    detect_errors: int = 0
    defects: int = 0
    overflowed: int = 0


def mcap_path(log_dir: pathlib.Path) -> pathlib.Path:
    """``log_dir/rcu.mcap``; a previous run's log there is kept as ``rcu-{time}.mcap``."""
    log_dir.mkdir(parents=True, exist_ok=True)
    p = log_dir / MCAP_NAME
    if p.exists():
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(p.stat().st_mtime))
        p.rename(log_dir / f"rcu-{stamp}.mcap")
    return p


class Journal:
    """The RCU's log (``mcap`` None: stderr only) and counters."""

    def __init__(self, mcap: McapLog | None) -> None:
        self._mcap: McapLog | None = None
        self._to_log: mcaplogging.McapHandler | None = None
        self.mcap = mcap
        self.n = Counters()
        self._seq = 0
        self.defects = DefectScene()

    @property
    def mcap(self) -> McapLog | None:
        return self._mcap

    @mcap.setter
    def mcap(self, mcap: McapLog | None) -> None:
        """The MCAP; while there is one, the process's warnings and errors go to its /log."""
        if self._to_log is not None:
            mcaplogging.detach(self._to_log)
            self._to_log = None
        self._mcap = mcap
        if mcap is not None:
            self._to_log = mcaplogging.attach(mcap, SENDER)

    def header(self) -> dict[str, Any]:
        """sender, seq and t_ns of the next message the RCU sends."""
        self._seq += 1
        return dict(sender=SENDER, seq=self._seq, t_ns=time.time_ns())

    def log(self, level: LogLevel, text: str) -> None:
        """A log line on stderr and, as foxglove.Log, in the MCAP."""
        {LogLevel.ERROR: log.error, LogLevel.WARNING: log.warning}.get(level, log.info)(
            "%s", text, extra=mcaplogging.SKIP_MCAP)
        if self.mcap is not None:
            self.mcap.log(level, SENDER, text, topic=LOG_TOPIC)

    def raw(self, key: str, payload: bytes, t_ns: int, schema: str | None = None) -> None:
        """A raw channel record on ``key`` (nothing without an MCAP)."""
        if self.mcap is not None:
            self.mcap.raw(key, payload, t_ns, schema=schema)

    def event(self, topic: str, data: Mapping[str, Any]) -> None:
        """A JSON event on ``topic``; a mesh key (and its /reply, /query) becomes the RCU's topic of it."""
        if self.mcap is not None:
            if not topic.startswith("/"):
                topic = mesh_topic(topic, SENDER)
            self.mcap.event(topic, data)

    def status(self) -> str:
        """One line for systemd's STATUS."""
        n = self.n
        return (f"photos {n.stored} stored, {n.duplicates} dup, {n.bad_photos} bad, {n.refused} refused, "
                f"{n.conflicts} conflicts; "
                f"{n.detected} detected, {n.defects} defects")

    def close(self) -> None:
        """Log the counters and flush the MCAP."""
        n = self.n
        self.log(LogLevel.INFO,
                 f"rcu stopped: plan queries {n.plan_queries}, photo queries {n.photo_queries}, "
                 f"stored {n.stored}, duplicates {n.duplicates}, bad {n.bad_photos}, refused {n.refused}, "
                 f"conflicts {n.conflicts}, "
                 f"store errors {n.store_errors}, detected {n.detected}, defects {n.defects}")
        if self.mcap is not None:
            self.mcap.event("/rcu/counters", dataclasses.asdict(n))
            self.mcap.close()
            self.mcap = None
