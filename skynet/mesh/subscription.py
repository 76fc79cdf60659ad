"""Subscriptions: samples handed from Zenoh's threads to the event loop
through a bounded LATEST (newest per key) or QUEUE (FIFO) buffer, with an
optional prefilter run on Zenoh's thread."""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from .errors import MeshClosed
from .gilstate import pin as _pin
from .liveliness import LivelinessEvent
from .qos import Policy

__all__ = ["Sample", "SubStats", "Subscription"]

_time_ns = time.time_ns
_monotonic_ns = time.monotonic_ns
_PUT = zenoh.SampleKind.PUT


@dataclasses.dataclass(frozen=True, slots=True)
class Sample:
    """A received sample: concrete ``key``, ``payload`` bytes and the local
    UTC receive time ``t_ns`` (``time.time_ns()`` in the Zenoh callback), and
    the same moment on the monotonic clock, ``mono_ns``."""

    key: str
    payload: bytes
    t_ns: int
    mono_ns: int = 0


@dataclasses.dataclass(frozen=True, slots=True)
class SubStats:
    keyexpr: str
    received: int
    delivered: int
    dropped: int


class Subscription:
    """An async iterator of :class:`Sample` (or :class:`LivelinessEvent` for
    liveliness subscriptions). Ends when closed (or the mesh closes) and the
    buffer is drained. Use as ``async with`` (or ``with``) to close on exit.

    With ``wake=False`` a sample never wakes the event loop: the consumer takes
    what is pending with :meth:`drain` when it wants it (a control loop, at its
    tick; :attr:`closed` says when to stop). Each wake-up is a hop
    from Zenoh's thread into the loop, costlier than the sample itself
    (bench/zenoh_put.py)."""

    def __init__(self, loop: asyncio.AbstractEventLoop, keyexpr: str, policy: Policy,
                 maxsize: int, liveliness: bool = False,
                 prefilter: Callable[[str, bytes], bool] | None = None, max_payload: int | None = None,
                 wake: bool = True) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize {maxsize} must be at least 1")
        self.keyexpr = keyexpr
        self.policy = policy
        self.maxsize = maxsize
        self.prefilter = prefilter
        self.max_payload = max_payload
        self.received = 0
        self.delivered = 0
        self.dropped = 0
        self.rejected = 0  # payloads the prefilter refused (never buffered)
        self._loop = loop
        self._liveliness = liveliness
        self._keep_latest = policy is Policy.LATEST
        self._max_payload = max_payload if max_payload is not None else sys.maxsize
        self._lock = threading.Lock()
        self._latest: dict[str, Any] = {}
        self._fifo: collections.deque[Any] = collections.deque()
        self._wakes = wake
        self._wake_pending = False
        self._event = asyncio.Event()
        self._closed = False
        self._zsub: Any = None
        self._on_close: Callable[[Subscription], None] | None = None

    # -- Zenoh thread side: never blocks on the loop
    # These run once per sample on Zenoh's thread, holding the GIL, mostly with cold
    # caches (a few per 40 ms): each touch of the Zenoh sample is a call into the
    # extension, so each is made once and only when needed (bench/zenoh_put.py).
    def _on_sample(self, zs: Any) -> None:
        """A data sample: filtered, copied out once, then buffered."""
        _pin()
        t_ns = _time_ns()
        zpayload = zs.payload
        size = len(zpayload)
        if not size and zs.kind != _PUT:
            return  # a delete (its payload is empty): deletes carry no message in SkyNet
        if size > self._max_payload:
            # refused before the copy: a huge put costs the receiver no memory
            with self._lock:
                self.received += 1
                self.rejected += 1
            return
        payload = zpayload.to_bytes()   # the one copy, out of Zenoh's buffer
        key = str(zs.key_expr)
        if self.prefilter is not None and not self.prefilter(key, payload):
            # a flood of garbage on a key must not displace the real message
            # pending there (LATEST keeps one per key); counted, not buffered
            with self._lock:
                self.received += 1
                self.rejected += 1
            return
        self._buffer(key, Sample(key, payload, t_ns, _monotonic_ns()))

    def _on_liveliness(self, zs: Any) -> None:
        """A liveliness sample: a join (PUT) or a leave (DELETE)."""
        _pin()
        t_ns = _time_ns()
        key = str(zs.key_expr)
        self._buffer(key, LivelinessEvent(key, zs.kind == _PUT, t_ns))

    def _buffer(self, key: str, item: Any) -> None:
        with self._lock:
            if self._closed:
                return
            self.received += 1
            if self._keep_latest:
                latest = self._latest
                if key in latest:
                    self.dropped += 1  # the older pending sample is replaced
                elif len(latest) >= self.maxsize:
                    self.dropped += 1
                    return
                latest[key] = item
            else:
                if len(self._fifo) >= self.maxsize:
                    self.dropped += 1
                    return
                self._fifo.append(item)
            if self._wake_pending or not self._wakes:
                return  # the consumer has not drained since the last wake-up
            self._wake_pending = True
        try:
            self._loop.call_soon_threadsafe(self._event.set)
        except RuntimeError:  # the loop is closed: nobody will read
            pass

    def drain(self) -> list[Any]:
        """Everything pending, oldest first (with LATEST: the newest per key), without waiting."""
        with self._lock:
            items = [*self._latest.values(), *self._fifo]
            self._latest.clear()
            self._fifo.clear()
            self.delivered += len(items)
            return items

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called (or the mesh closed)."""
        return self._closed

    def _pop(self) -> Any | None:
        with self._lock:
            if self._latest:
                key = next(iter(self._latest))
                item = self._latest.pop(key)
            elif self._fifo:
                item = self._fifo.popleft()
            else:
                self._wake_pending = False
                self._event.clear()
                return None
            self.delivered += 1
            return item

    # -- loop side
    def __aiter__(self) -> Subscription:
        return self

    async def __anext__(self) -> Any:
        while True:
            item = self._pop()
            if item is not None:
                return item
            if self._closed:
                raise StopAsyncIteration
            await self._event.wait()

    async def recv(self, timeout: float | None = None) -> Any:
        """The next item; raises TimeoutError after ``timeout`` s, MeshClosed
        when the subscription is closed and drained."""
        try:
            return await asyncio.wait_for(self.__anext__(), timeout)
        except StopAsyncIteration:
            raise MeshClosed(f"subscription {self.keyexpr!r} is closed") from None

    def pending(self) -> int:
        """Number of samples waiting to be read."""
        with self._lock:
            return len(self._latest) + len(self._fifo)

    def stats(self) -> SubStats:
        return SubStats(self.keyexpr, self.received, self.delivered, self.dropped)

    def close(self) -> None:
        """Undeclare; the iterator ends once the buffer is drained."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self._zsub is not None:
            with contextlib.suppress(Exception):
                self._zsub.undeclare()
        self._event.set()
        if self._on_close is not None:
            self._on_close(self)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    async def __aenter__(self) -> Subscription:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()
