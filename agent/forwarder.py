"""Store-and-forward of photos to the RCU.

:class:`PhotoQueue` is an on-disk queue bounded in bytes that survives a
restart: each photo is one file, written to a temporary name, fsynced, then
renamed (and the directory fsynced), so a crash leaves either the whole
photo or nothing. A photo leaves the queue only when the RCU has
acknowledged that it stored it durably.

:class:`Forwarder` sends the queued photos, oldest first, as Zenoh queries
carrying the Photo on ``skynet/{site}/uav/{id}/photo/{seq}``; the RCU's reply
(a PhotoAck) is the acknowledgement. The RCU is idempotent by ``photo_id``,
so a photo whose ack was lost is sent again and stored once: delivery is
exactly-once in the store. While the RCU is unreachable the queue grows;
when the byte budget is full, :meth:`PhotoQueue.put` raises
:class:`QueueFull` and the agent stops capturing (nothing is dropped).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import os
import pathlib
import re
import time

from skynet import keys, messages
from skynet.fsio import TMP_SUFFIX, atomic_write, fsync_dir
from skynet.mesh import MeshError, QoS

log = logging.getLogger(__name__)

_NAME = re.compile(r"^(\d{10})\.photo$")


class QueueFull(RuntimeError):
    """The photo queue's byte budget (or the disk) is full."""


@dataclasses.dataclass(frozen=True, slots=True)
class Entry:
    seq: int
    path: pathlib.Path
    size: int


class PhotoQueue:
    """An on-disk FIFO of encoded Photo messages, bounded in bytes."""

    def __init__(self, directory: str | os.PathLike, budget_bytes: int) -> None:
        self.dir = pathlib.Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.budget_bytes = int(budget_bytes)
        for tmp in self.dir.glob(f"*{TMP_SUFFIX}"):  # a write interrupted by a crash: never acknowledged
            tmp.unlink(missing_ok=True)
        self._entries: dict[int, Entry] = {}
        for p in self.dir.iterdir():
            m = _NAME.match(p.name)
            if m:
                self._entries[int(m.group(1))] = Entry(int(m.group(1)), p, p.stat().st_size)
        self._next = max(self._entries, default=0) + 1
        self.changed = asyncio.Event()

    @property
    def bytes(self) -> int:
        return sum(e.size for e in self._entries.values())

    def __len__(self) -> int:
        return len(self._entries)

    def has_room(self, size: int) -> bool:
        return self.bytes + size <= self.budget_bytes

    def put(self, payload: bytes) -> Entry:
        """Persist one encoded Photo; raise QueueFull when it does not fit."""
        if not self.has_room(len(payload)):
            raise QueueFull(f"photo queue {self.dir} full: {self.bytes} + {len(payload)} bytes "
                            f"> budget {self.budget_bytes}")
        seq = self._next
        final = self.dir / f"{seq:010d}.photo"
        try:
            atomic_write(final, payload)
        except OSError as exc:  # ENOSPC, EDQUOT, EIO: atomic_write keeps nothing half-written
            raise QueueFull(f"photo queue {self.dir}: cannot write ({exc.strerror})") from exc
        self._next += 1
        e = Entry(seq, final, len(payload))
        self._entries[seq] = e
        self.changed.set()
        return e

    def pending(self) -> list[Entry]:
        return [self._entries[k] for k in sorted(self._entries)]

    def read(self, e: Entry) -> bytes:
        return e.path.read_bytes()

    def ack(self, e: Entry) -> None:
        """Remove an acknowledged photo."""
        self._entries.pop(e.seq, None)
        e.path.unlink(missing_ok=True)
        fsync_dir(self.dir)
        self.changed.set()


class Forwarder:
    """Sends queued photos to the RCU until each is acknowledged."""

    def __init__(self, queue: PhotoQueue, mesh, site: str, uav_id: int, *,
                 timeout_s: float = 30.0, retry_s: float = 1.0, on_ack=None) -> None:
        self.queue = queue
        self.mesh = mesh
        self.site = site
        self.uav_id = uav_id
        self.timeout_s = timeout_s
        self.retry_s = retry_s
        self.on_ack = on_ack
        self.sent = 0
        self.acked = 0
        self.failures = 0
        self.rcu_reachable = True
        self.last_error = ""

    async def run(self) -> None:
        while True:
            entries = self.queue.pending()
            if not entries:
                self.queue.changed.clear()
                await self.queue.changed.wait()
                continue
            e = entries[0]
            payload = await asyncio.to_thread(self.queue.read, e)
            try:
                photo_seq = messages.Photo.decode(payload).photo_seq
            except messages.WireError as exc:  # cannot happen for what we wrote; never lose it silently
                log.error("queued photo %s does not decode (%s); moved aside", e.path, exc)
                e.path.rename(e.path.with_suffix(".corrupt"))
                self.queue.ack(e)
                continue
            key = keys.uav_photo(self.site, self.uav_id, photo_seq)
            t0 = time.monotonic()
            try:
                self.sent += 1
                reply = await self.mesh.request(key, payload, timeout=self.timeout_s, qos=QoS.BULK)
                ack = messages.PhotoAck.decode(reply)
            except (MeshError, messages.WireError, TimeoutError) as exc:
                self.failures += 1
                self.rcu_reachable = False
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.info("photo %s not delivered (%s); retry in %.1f s", key, exc, self.retry_s)
                await asyncio.sleep(self.retry_s)
                continue
            if not ack.stored:
                self.failures += 1
                self.last_error = ack.message
                log.warning("RCU did not store %s: %s", ack.photo_id, ack.message)
                await asyncio.sleep(self.retry_s)
                continue
            self.rcu_reachable = True
            self.queue.ack(e)
            self.acked += 1
            if self.on_ack is not None:
                self.on_ack(ack, time.monotonic() - t0)
