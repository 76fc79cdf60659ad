"""Photo intake: the photo queryable's handler -> the PhotoStore -> the PhotoAck.

A query on ``skynet/{site}/uav/*/photo/*`` carries a Photo. The payload is
decoded (a bad one gets an error reply naming the field, and is counted);
the photo is stored by rcu.intake.PhotoStore on the one intake thread
(blocking I/O and fsync stay off the event loop); the PhotoAck is the reply,
sent only after the store returned, i.e. after fsync. A newly stored photo
is handed to ``on_stored`` (the detection queue).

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

from skynet import keys, messages
from skynet.mcaplog import LogLevel

from .intake import PhotoStore
from .journal import Journal

#: a malformed photo request is logged cut to this many bytes
BAD_PAYLOAD_LOG_BYTES = 64 * 1024
#: the longest PhotoAck.message the wire format allows (characters)
ACK_MESSAGE_MAX_CHARS = 512


def decode_photo(key: str, payload: bytes | None) -> messages.Photo:
    """The Photo of a query on ``key``; ValueError("bad photo: ...") names what is wrong."""
    if not payload:
        raise ValueError("bad photo: the query carries no payload")
    try:
        photo = messages.Photo.decode(payload)
    except messages.WireError as exc:
        raise ValueError(f"bad photo: {exc}") from None
    try:
        k = keys.parse(key)
    except keys.KeyExprError:
        return photo
    if k.uav_id is not None and k.uav_id != photo.uav_id:
        raise ValueError(f"bad photo: uav_id {photo.uav_id} does not match the key's uav {k.uav_id}")
    return photo


class PhotoIntake:
    """The store of ``store_dir``, its intake thread, and the queryable handler :meth:`on_query`."""

    def __init__(self, store_dir: pathlib.Path, journal: Journal, *, log_photo_jpeg: bool = False) -> None:
        self.store_dir = store_dir
        self.journal = journal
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
            photo = decode_photo(key, payload)
        except ValueError as exc:
            n.bad_photos += 1
            self.journal.log(LogLevel.WARNING, f"{key}: {exc}")
            if payload:
                self.journal.raw(key, payload[:BAD_PAYLOAD_LOG_BYTES], t_ns, schema="skynet.Photo")
            raise
        if self.journal.mcap is not None:
            logged = payload if self.log_photo_jpeg else dataclasses.replace(photo, jpeg=b"").encode()
            self.journal.raw(key, logged, t_ns, schema="skynet.Photo")
        try:
            res = await self.call(self.store.put, photo)
        except Exception as exc:  # the sender is told, and sends again later
            n.store_errors += 1
            self.journal.log(LogLevel.ERROR, f"{photo.photo_id}: not stored: {type(exc).__name__}: {exc}")
            ack = messages.PhotoAck(**self.journal.header(), photo_id=photo.photo_id, stored=False,
                                    message=f"not stored: {type(exc).__name__}: {exc}"[:ACK_MESSAGE_MAX_CHARS])
        else:
            if res.conflict:
                n.conflicts += 1
                self.journal.log(LogLevel.WARNING, f"{photo.photo_id}: {res.message}")
            if res.duplicate:
                n.duplicates += 1
            else:
                n.stored += 1
            ack = messages.PhotoAck(**self.journal.header(), photo_id=photo.photo_id, stored=res.stored,
                                    duplicate=res.duplicate, sha256=res.sha256,
                                    message=res.message[:ACK_MESSAGE_MAX_CHARS])
            if not res.duplicate:  # a duplicate was queued when it first came (or is found pending at start)
                self.on_stored(photo)
        data = ack.encode()
        self.journal.raw(f"{key}/reply", data, time.time_ns(), schema="skynet.PhotoAck")
        return data
