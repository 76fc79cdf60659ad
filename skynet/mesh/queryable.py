"""Queryables: each query runs an async handler on the event loop, at most
``max_pending`` at once; :class:`Reply` is one answer a querier receives."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import threading
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from .qos import LARGE_PAYLOAD_BYTES

if TYPE_CHECKING:  # for the annotation only: session imports this module
    from .session import Mesh

__all__ = ["Reply", "Handler", "Queryable"]


@dataclasses.dataclass(frozen=True, slots=True)
class Reply:
    """One reply to a query; ``ok`` is False for an error reply (then
    ``payload`` is the error text, UTF-8)."""

    key: str
    payload: bytes
    ok: bool


Handler = Callable[[str, bytes | None], Awaitable[bytes]]


class Queryable:
    """A declared queryable; each query runs ``handler`` as a task on the loop."""

    def __init__(self, mesh: Mesh, keyexpr: str, handler: Handler, max_pending: int) -> None:
        self.keyexpr = keyexpr
        self.served = 0
        self.failed = 0
        self.refused = 0
        self._mesh = mesh
        self._handler = handler
        self._max_pending = max_pending
        self._pending = 0
        self._lock = threading.Lock()
        self._closed = False
        self._tasks: set[asyncio.Task[None]] = set()
        self._zq: Any = None

    def _on_query(self, q: Any) -> None:  # Zenoh thread
        with self._lock:
            busy = self._closed or self._pending >= self._max_pending
            if not busy:
                self._pending += 1
        if busy:
            self.refused += 1
            with contextlib.suppress(Exception):
                q.reply_err(b"busy: too many pending queries")
                q.drop()
            return
        try:
            self._mesh._loop.call_soon_threadsafe(self._start, q)
        except RuntimeError:
            with contextlib.suppress(Exception):
                q.drop()

    def _start(self, q: Any) -> None:  # loop
        task = asyncio.ensure_future(self._serve(q))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _serve(self, q: Any) -> None:
        try:
            qkey = str(q.key_expr)
            key = qkey if not any(c in qkey for c in "*$") else self.keyexpr
            zp = q.payload
            payload = zp.to_bytes() if zp is not None else None
            try:
                out = await self._handler(key, payload)
                if not isinstance(out, (bytes, bytearray, memoryview)):
                    raise TypeError(f"handler returned {type(out).__name__}, expected bytes")
            except asyncio.CancelledError:
                q.reply_err(b"cancelled: the queryable is closing")
                raise
            except Exception as exc:  # any handler failure becomes an error reply
                self.failed += 1
                q.reply_err(f"{type(exc).__name__}: {exc}".encode())
            else:
                if len(out) > LARGE_PAYLOAD_BYTES:
                    await asyncio.to_thread(q.reply, key, bytes(out))
                else:
                    q.reply(key, bytes(out))
                self.served += 1
        except asyncio.CancelledError:
            raise
        except Exception:  # the querier is gone or the session closed
            self.failed += 1
        finally:
            with contextlib.suppress(Exception):
                q.drop()
            with self._lock:
                self._pending -= 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._zq is not None:
            with contextlib.suppress(Exception):
                self._zq.undeclare()
        for t in list(self._tasks):
            t.cancel()
