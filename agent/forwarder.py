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
exactly-once in the store. An ack deletes the photo only if it says stored
and names the photo sent: its ``photo_id`` and ``sha256`` (of the JPEG)
must match, so that a forged or misrouted ack cannot delete an undelivered
photo; a mismatch is logged at WARNING, counted in ``mismatched``, and the
photo stays queued, put back behind the others for :data:`MISMATCH_HOLD_S`.
A photo that reached nobody is offered again after ``retry_s``, or, while no
RCU's liveliness token is on the mesh, as soon as one appears (at the latest
after :data:`ABSENT_RETRY_S`).
While the RCU is unreachable the queue grows;
when the byte budget is full, :meth:`PhotoQueue.put` raises
:class:`QueueFull` and the agent stops capturing (nothing is dropped).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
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
#: a photo whose ack did not match waits this long (s) while the photos behind it are sent: a
#: forged ack (or an RCU storing other bytes under its id) must not hold up the whole queue
MISMATCH_HOLD_S = 30.0
#: While no RCU is on the mesh (no liveliness token on ``alive/rcu/*``), a photo that found nobody
#: is offered again when an RCU joins, and at the latest after this long (s): reading and offering
#: a 4.5 MB photo every retry_s to nobody costs a board CPU and memory for an outage's whole length,
#: and a token that never reaches us (a broken route) must still not hold the photos for ever
ABSENT_RETRY_S = 30.0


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
                 timeout_s: float = 30.0, retry_s: float = 1.0, on_ack=None,
                 mismatch_hold_s: float = MISMATCH_HOLD_S, absent_retry_s: float = ABSENT_RETRY_S) -> None:
        self.queue = queue
        self.mesh = mesh
        self.site = site
        self.uav_id = uav_id
        self.timeout_s = timeout_s
        self.retry_s = retry_s
        self.mismatch_hold_s = mismatch_hold_s
        self.absent_retry_s = absent_retry_s
        self.rcus_alive: set[str] = set()   # the RCUs' liveliness tokens on the mesh
        self._watching = False              # whether rcus_alive follows the mesh
        self._rcu_joined = asyncio.Event()
        self.on_ack = on_ack
        self.sent = 0
        self.acked = 0
        self.failures = 0
        self.mismatched = 0             # acks naming another photo or other bytes: refused
        self.rcu_reachable = True
        self.last_error = ""
        self._held: dict[int, float] = {}   # queue seq -> monotonic time it may be sent again

    def _next(self) -> tuple[Entry | None, float]:
        """The oldest photo not held back, else (None, seconds until the first hold ends)."""
        entries = self.queue.pending()
        now = time.monotonic()
        live = {e.seq for e in entries}
        self._held = {k: t for k, t in self._held.items() if k in live and t > now}
        for e in entries:
            if e.seq not in self._held:
                return e, 0.0
        return None, (min(self._held.values()) - now) if self._held else 0.0

    async def run(self) -> None:
        watcher = asyncio.create_task(self._watch_rcus(), name="forwarder-rcus")
        try:
            await self._forward()
        finally:
            watcher.cancel()

    async def _watch_rcus(self) -> None:
        """Follow the RCUs' liveliness tokens (``rcus_alive``) while the mesh is up."""
        if self.mesh is None:
            return
        try:
            with self.mesh.liveliness(keys.alive_all(self.site, "rcu")) as sub:
                self._watching = True
                async for ev in sub:
                    if ev.alive:
                        self.rcus_alive.add(ev.key)
                        self._rcu_joined.set()
                    else:
                        self.rcus_alive.discard(ev.key)
        except MeshError as exc:
            log.info("not following the RCU's liveliness (%s): photos are retried every %.1f s", exc, self.retry_s)
        finally:
            self._watching = False

    async def _wait_retry(self, delay_s: float) -> None:
        """The wait before a photo is offered again: ``delay_s``, or, when it reached nobody and no
        RCU is on the mesh, until one joins (at most ``absent_retry_s``)."""
        if self.rcu_reachable or self.rcus_alive or not self._watching:
            await asyncio.sleep(delay_s)
            return
        self._rcu_joined.clear()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._rcu_joined.wait(), self.absent_retry_s)

    async def _forward(self) -> None:
        while True:
            e, wait_s = self._next()
            if e is None:
                self.queue.changed.clear()
                if wait_s > 0:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self.queue.changed.wait(), wait_s)
                else:
                    await self.queue.changed.wait()
                continue
            # the photo's buffers live only in _offer: none is held through the wait before a retry
            delay_s = await self._offer(e)
            if delay_s > 0:
                await self._wait_retry(delay_s)

    def _read(self, e: Entry) -> tuple[bytes, int, str, str]:
        """A queued photo's payload and what the ack must name (photo_seq, photo_id, the JPEG's
        SHA-256), on a worker thread: the read, the decode and the hash of several MB stay off the
        control loop, and the decoded copy (the JPEG a second time) is gone before the request."""
        payload = self.queue.read(e)
        photo = messages.Photo.decode(payload)
        return payload, photo.photo_seq, photo.photo_id, hashlib.sha256(photo.jpeg).hexdigest()

    async def _offer(self, e: Entry) -> float:
        """Send one queued photo and take the RCU's answer; how long to wait before the next (s)."""
        try:
            payload, photo_seq, photo_id, sha = await asyncio.to_thread(self._read, e)
        except messages.WireError as exc:  # cannot happen for what we wrote; never lose it silently
            log.error("queued photo %s does not decode (%s); moved aside", e.path, exc)
            e.path.rename(e.path.with_suffix(".corrupt"))
            self.queue.ack(e)
            return 0.0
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
            return self.retry_s
        if not ack.stored:
            self.failures += 1
            self.last_error = ack.message
            log.warning("RCU did not store %s: %s", ack.photo_id, ack.message)
            return self.retry_s
        problem = ack_mismatch(ack, photo_id, sha)
        if problem:
            self.mismatched += 1
            self.failures += 1
            self.last_error = f"ack refused: {problem}"
            log.warning("ack for %s on %s refused (%s); the photo stays queued, retried in %.0f s",
                        photo_id, key, problem, self.mismatch_hold_s)
            self._held[e.seq] = time.monotonic() + self.mismatch_hold_s
            return 0.0
        self.rcu_reachable = True
        self.queue.ack(e)
        self.acked += 1
        if self.on_ack is not None:
            self.on_ack(ack, time.monotonic() - t0)
        return 0.0


def ack_mismatch(ack: messages.PhotoAck, photo_id: str, sha: str) -> str:
    """Why ``ack`` does not acknowledge the photo ``photo_id`` whose JPEG's SHA-256 is ``sha``
    ("" when it does): it must name both."""
    if ack.photo_id != photo_id:
        return f"photo_id {ack.photo_id!r} is not {photo_id!r}"
    if ack.sha256 != sha:
        return f"sha256 {ack.sha256 or '(none)'} is not the photo's {sha}"
    return ""
