"""Photo intake: the photo queryable's handler -> the PhotoStore -> the PhotoAck.

A query on ``skynet/{site}/uav/*/photo/*`` carries a Photo. The payload is
decoded (a bad one gets an error reply naming the field, and is counted);
a photo whose claims disagree with its key or with the RCU's mission
(rcu.photo_identity) is refused: a PhotoAck with ``stored`` false naming
the mismatch, logged at WARNING and counted, nothing stored or detected.
Otherwise the photo is stored by rcu.intake.PhotoStore on the one intake thread
(blocking I/O and fsync stay off the event loop); the PhotoAck is the reply,
sent only after the store returned, i.e. after fsync. A newly stored photo
is handed to ``on_stored`` (the detection queue). A conflict (the photo id
is stored with other bytes) is not stored: ``stored`` false, so the drone
keeps its photo queued.

The request is logged without its JPEG unless ``log_photo_jpeg`` (the JPEG
is in the store, and in the agent's log as an image: the log's queue never
holds megabytes per record); a malformed one is logged cut to 64 KiB.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import pathlib
import time
from collections.abc import Callable
from typing import Any

from skynet import messages
from skynet.mcaplog import LogLevel

from .intake import PhotoStore
from .journal import Journal
from .photo_identity import PhotoRefused, check_identity, quote_key

#: a malformed photo request is logged cut to this many bytes
BAD_PAYLOAD_LOG_BYTES = 64 * 1024
#: the longest PhotoAck.message the wire format allows (characters)
ACK_MESSAGE_MAX_CHARS = 512


def decode_photo(payload: bytes | None) -> messages.Photo:
    """The Photo a query carries; ValueError("bad photo: ...") names what is wrong."""
    if not payload:
        raise ValueError("bad photo: the query carries no payload")
    try:
        return messages.Photo.decode(payload)
    except messages.WireError as exc:
        raise ValueError(f"bad photo: {exc}") from None


class PhotoIntake:
    """The store of ``store_dir``, its intake thread, and the queryable handler :meth:`on_query`."""

    def __init__(self, store_dir: pathlib.Path, journal: Journal, *, log_photo_jpeg: bool = False,
                 mission_id: str = "") -> None:
        self.store_dir = store_dir
        self.journal = journal
        #: photos of another mission are refused ("": any mission)
        self.mission_id = mission_id
        self.log_photo_jpeg = log_photo_jpeg
        self.store: PhotoStore | None = None
        #: called on the event loop with every photo stored for the first time
        self.on_stored: Callable[[messages.Photo], None] = lambda photo: None
        self._io = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="rcu-intake")

    async def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)`` on the intake thread (the store's blocking calls)."""
        return await asyncio.get_running_loop().run_in_executor(self._io, fn, *args)

    async def open(self) -> None:
        self.store = await self.call(PhotoStore, self.store_dir)

    async def photo_ids(self) -> list[str]:
        """Every stored photo id, in arrival order."""
        return await self.call(lambda: list(self.store.photo_ids()))

    async def load(self, photo_id: str) -> messages.Photo:
        return await self.call(self.store.get, photo_id)

    async def close(self) -> None:
        """Close the store (on its thread) and end the thread."""
        if self.store is not None:
            try:
                await self.call(self.store.close)
            except Exception as exc:  # closing at exit: report, carry on with the shutdown
                self.journal.log(LogLevel.WARNING, f"closing the photo store: {type(exc).__name__}: {exc}")
        self._io.shutdown(wait=True)

    async def on_query(self, key: str, payload: bytes | None) -> bytes:
        """Store the photo; the encoded PhotoAck (an error reply for a bad payload)."""
        n = self.journal.n
        n.photo_queries += 1
        t_ns = time.time_ns()
        try:
            photo = decode_photo(payload)
        except ValueError as exc:
            n.bad_photos += 1
            self.journal.log(LogLevel.WARNING, f"{quote_key(key)}: {exc}")
            if payload:
                self.journal.raw(key, payload[:BAD_PAYLOAD_LOG_BYTES], t_ns, schema="skynet.Photo")
            raise
        if self.journal.mcap is not None:
            logged = payload if self.log_photo_jpeg else dataclasses.replace(photo, jpeg=b"").encode()
            self.journal.raw(key, logged, t_ns, schema="skynet.Photo")
        try:
            check_identity(key, photo, self.mission_id)
        except PhotoRefused as exc:
            n.refused += 1
            self.journal.log(LogLevel.WARNING, f"{quote_key(key)}: photo {photo.photo_id!r} refused: {exc}")
            ack = self._ack(photo, False, message=f"refused: {exc}")
        else:
            ack = await self._store(photo)
        data = ack.encode()
        self.journal.raw(f"{key}/reply", data, time.time_ns(), schema="skynet.PhotoAck")
        return data

    def _ack(self, photo: messages.Photo, stored: bool, **kw: Any) -> messages.PhotoAck:
        msg = kw.pop("message", "")[:ACK_MESSAGE_MAX_CHARS]
        return messages.PhotoAck(**self.journal.header(), photo_id=photo.photo_id, stored=stored, message=msg, **kw)

    async def _store(self, photo: messages.Photo) -> messages.PhotoAck:
        """Put ``photo`` in the store; the ack (stored false on a store error or a conflict)."""
        n = self.journal.n
        try:
            res = await self.call(self.store.put, photo)
        except Exception as exc:  # the sender is told, and sends again later
            n.store_errors += 1
            self.journal.log(LogLevel.ERROR, f"{photo.photo_id}: not stored: {type(exc).__name__}: {exc}")
            return self._ack(photo, False, message=f"not stored: {type(exc).__name__}: {exc}")
        if res.conflict:
            n.conflicts += 1
            self.journal.log(LogLevel.WARNING, f"{photo.photo_id}: {res.message}")
        elif res.duplicate:
            n.duplicates += 1
        else:
            n.stored += 1
            self.on_stored(photo)   # a duplicate was queued when it first came (or is found pending at start)
        return self._ack(photo, res.stored, duplicate=res.duplicate, sha256=res.sha256, message=res.message)
