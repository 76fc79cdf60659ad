"""The SkyNet mesh: an asyncio wrapper around one ``zenoh.Session``.

Usage::

    cfg = config.build(MeshConfig, {"mode": "peer", "listen": ["tcp/127.0.0.1:7450"],
                                    "connect": ["tcp/127.0.0.1:7451"]})
    async with Mesh.open(cfg) as mesh:              # opens with cfg.open_timeout_s
        pub = mesh.publisher(keys.uav_state(site, 1), QoS.STATE)   # declare once ...
        pub.put(state.encode())                                    # ... reuse
        mesh.put(keys.uav_status(site, 1), status.encode(), QoS.CONTROL)

        async with mesh.subscribe(keys.uav_state_all(site), QoS.STATE) as sub:
            async for s in sub:                     # s: Sample(key, payload, t_ns)
                UavState.decode(s.payload)

        async def on_cmd(key: str, payload: bytes | None) -> bytes:
            return reply.encode()                   # raise -> the querier gets RemoteError
        mesh.queryable(keys.uav_cmd(site, 1), on_cmd)
        ack = await mesh.request(keys.uav_cmd(site, 1), cmd.encode(), timeout=5.0)
        replies = await mesh.query("skynet/x/**", timeout=1.0)   # list[Reply]

        tok = mesh.token(keys.alive(site, "uav", 1))             # liveliness token
        async for ev in mesh.liveliness(keys.alive_all(site)):   # LivelinessEvent
            print(ev.key, ev.alive)                 # present members first (history)

QoS classes (:class:`QoS`), after ARCHITECTURE.md:

* ``STATE``: best effort, drop on congestion, express, priority REAL_TIME.
* ``CONTROL``: reliable, block on congestion, priority INTERACTIVE_HIGH.
* ``BULK``: reliable, block on congestion, priority BACKGROUND (photos).

Subscriptions hand samples from Zenoh's threads to the event loop: the
Zenoh callback copies the payload, stores it in a bounded buffer under a
short lock and, if the loop has not been woken yet, wakes it with
``loop.call_soon_threadsafe``. It never blocks and never waits for the loop.
Two delivery policies (:class:`Policy`):

* ``LATEST`` (default for ``QoS.STATE``): keeps only the newest sample per
  key; a sample replaced before it was read counts in ``sub.dropped``. At
  most ``maxsize`` distinct keys are pending; samples of further keys are
  dropped and counted.
* ``QUEUE`` (default for ``CONTROL`` and ``BULK``): FIFO of at most
  ``maxsize`` samples; when full the *new* sample is dropped and counted.
  We do not apply backpressure: blocking a Zenoh thread would stall every
  other stream of the session (state included), and the reliable classes
  carry low-rate traffic (status at 1-2 Hz; commands and photos go over
  queries), so a full queue means a stuck consumer and shows up in
  ``dropped`` rather than freezing the node.

Requests: :meth:`Mesh.queryable` runs an async handler on the event loop for
each query (at most ``max_pending`` at once per queryable; more are refused
with an error reply). :meth:`Mesh.query` returns every reply, and raises
:class:`QueryTimeout` when nobody answered before the timeout;
:meth:`Mesh.request` returns the first OK payload and raises
:class:`RemoteError` for an error reply. A query may carry a large payload
(a 32 MiB photo with a small ack as the reply: reliable delivery with
acknowledgement); payloads over 64 KiB are sent from a worker thread because
a blocking congestion control may hold the sender while fragments drain.

Liveliness: :meth:`Mesh.token` declares a token that vanishes with the
session (or the process); :meth:`Mesh.liveliness` yields join/leave events,
starting with the members present at subscribe time. A killed peer is seen
leaving within about ``lease_ms`` (the default 1 s lease with 4 keep-alives
per lease detects a frozen peer in ~1 s; a killed process closes its TCP
socket and is seen at once).

Statistics: ``sub.received``, ``sub.delivered``, ``sub.dropped`` per
subscription, ``pub.published`` per publisher and :meth:`Mesh.stats` for the
whole session (to be copied into UavStatus).

Lifecycle: ``Mesh.open(cfg)`` is the async context manager; ``await
Mesh.connect(cfg)`` and ``await mesh.close()`` are the same in two steps.
Closing undeclares everything (subscription iterators end, tokens vanish)
and closes the session within ``cfg.close_timeout_s``. Reconnection is
Zenoh's: peers and routers retry their ``connect`` endpoints in the
background, so a peer opens even when nobody listens yet; a client fails to
open (MeshOpenError) when its router is unreachable, and the owning service
decides whether to retry.

Photos: ``await mesh.request(keys.uav_photo(site, uav, seq), photo.encode(),
qos=QoS.BULK, timeout=...)`` with a timeout sized for the link (32 MiB over
a few Mbit/s takes tens of seconds); the RCU replies with a PhotoAck once
stored.

Errors: :class:`MeshError` and subclasses (:class:`MeshOpenError`,
:class:`MeshClosed`, :class:`QueryTimeout`, :class:`RemoteError`).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import enum
import json
import pathlib
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import zenoh

__all__ = [
    "Mode", "QoS", "Policy", "MeshConfig", "Mesh", "Sample", "Reply", "LivelinessEvent",
    "Publisher", "Subscription", "Queryable", "Token", "MeshStats",
    "MeshError", "MeshOpenError", "MeshClosed", "QueryTimeout", "RemoteError",
]

#: Payloads larger than this are sent from a worker thread (bytes).
LARGE_PAYLOAD = 64 * 1024

#: Run subscription callbacks on Zenoh's own thread (False) or on a helper
#: thread that zenoh-python adds (True). Our callbacks are short and never
#: block, so the direct call saves a thread hop (see bench/mesh_latency.py).
_INDIRECT = False


# --------------------------------------------------------------------------- errors


class MeshError(RuntimeError):
    """Base class of mesh errors."""


class MeshOpenError(MeshError):
    """The session could not be opened (bad config, timeout, unreachable router)."""


class MeshClosed(MeshError):
    """The mesh (or the entity) is closed."""


class QueryTimeout(MeshError):
    """Nobody replied to a query before its timeout (or nobody serves the key)."""

    def __init__(self, key: str, timeout_s: float) -> None:
        self.key = key
        self.timeout_s = timeout_s
        super().__init__(f"no reply for {key!r} within {timeout_s:g} s")


class RemoteError(MeshError):
    """The queryable answered with an error reply; ``message`` is its text."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.message = message
        super().__init__(f"{key}: remote error: {message}")


# --------------------------------------------------------------------------- config


class Mode(enum.Enum):
    PEER = "peer"
    CLIENT = "client"
    ROUTER = "router"


_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "serial", "vsock")


@dataclasses.dataclass(frozen=True, slots=True)
class MeshConfig:
    """How to open the Zenoh session.

    Endpoints are Zenoh locators ``proto/address:port`` (``tcp/127.0.0.1:7447``,
    ``tls/gw.site:7447``). An empty ``listen`` keeps Zenoh's default for the
    mode (peer: a random TCP port on all interfaces; router: ``tcp/[::]:7447``).
    ``zenoh_config`` is an optional JSON5 file (see deploy/zenoh/) loaded
    first, e.g. for TLS and access control. Fields left at ``None`` keep the
    file's value, or without a file take the default in brackets: ``mode``
    [peer], ``lease_ms`` [1000] (transport lease, ms: a silent peer is
    declared gone after it), ``keep_alive`` [4] (keep-alives per lease),
    ``gossip_scouting`` [true], ``shared_memory`` [false]. Non-empty
    ``listen``/``connect`` replace the file's endpoints. Multicast scouting
    is always set from ``multicast_scouting`` (off unless asked for).
    """

    mode: Mode | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip_scouting: bool | None = None
    lease_ms: int | None = None
    keep_alive: int | None = None
    shared_memory: bool | None = None
    open_timeout_s: float = 10.0
    close_timeout_s: float = 5.0
    zenoh_config: pathlib.Path | None = None

    def __post_init__(self) -> None:
        for name in ("listen", "connect"):
            for ep in getattr(self, name):
                proto, sep, addr = ep.partition("/")
                if not sep or not addr or proto not in _PROTOCOLS:
                    raise ValueError(
                        f"{name}: endpoint {ep!r} is not 'proto/address' with proto one of "
                        + ", ".join(_PROTOCOLS))
        if self.lease_ms is not None and self.lease_ms < 100:
            raise ValueError(f"lease_ms: {self.lease_ms} is below 100 ms")
        if self.keep_alive is not None and not 1 <= self.keep_alive <= 100:
            raise ValueError(f"keep_alive: {self.keep_alive} is not in 1..100")
        if self.open_timeout_s <= 0 or self.close_timeout_s <= 0:
            raise ValueError("open_timeout_s and close_timeout_s must be positive")

    def to_zenoh(self) -> zenoh.Config:
        """The ``zenoh.Config`` for this configuration."""
        file = self.zenoh_config is not None
        if file:
            try:
                conf = zenoh.Config.from_file(str(self.zenoh_config))
            except Exception as exc:  # zenoh raises ZError for parse errors
                raise MeshOpenError(f"{self.zenoh_config}: {exc}") from None
        else:
            conf = zenoh.Config()

        def ins(key: str, value: Any, default: Any) -> None:
            if value is None and file:
                return  # keep the file's value
            conf.insert_json5(key, json.dumps(default if value is None else value))

        ins("mode", self.mode.value if self.mode else None, Mode.PEER.value)
        if self.listen:
            ins("listen/endpoints", list(self.listen), None)
        if self.connect:
            ins("connect/endpoints", list(self.connect), None)
        ins("scouting/multicast/enabled", self.multicast_scouting, False)
        ins("scouting/gossip/enabled", self.gossip_scouting, True)
        ins("transport/link/tx/lease", self.lease_ms, 1000)
        ins("transport/link/tx/keep_alive", self.keep_alive, 4)
        ins("transport/shared_memory/enabled", self.shared_memory, False)
        return conf

    @property
    def mode_name(self) -> str:
        """The mode for messages ("from file" when the JSON5 file decides)."""
        if self.mode is not None:
            return self.mode.value
        return "from file" if self.zenoh_config is not None else Mode.PEER.value


# --------------------------------------------------------------------------- QoS


class QoS(enum.Enum):
    """Quality-of-service classes of ARCHITECTURE.md."""

    STATE = "state"
    CONTROL = "control"
    BULK = "bulk"


class Policy(enum.Enum):
    """How a subscription buffers samples the consumer has not read yet."""

    LATEST = "latest"  # newest sample per key only
    QUEUE = "queue"  # bounded FIFO, new samples dropped when full


@dataclasses.dataclass(frozen=True, slots=True)
class _ZQoS:
    reliability: Any
    congestion: Any
    priority: Any
    express: bool
    policy: Policy


_ZENOH_QOS: dict[QoS, _ZQoS] = {
    QoS.STATE: _ZQoS(zenoh.Reliability.BEST_EFFORT, zenoh.CongestionControl.DROP,
                     zenoh.Priority.REAL_TIME, True, Policy.LATEST),
    QoS.CONTROL: _ZQoS(zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK,
                       zenoh.Priority.INTERACTIVE_HIGH, False, Policy.QUEUE),
    QoS.BULK: _ZQoS(zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK,
                    zenoh.Priority.BACKGROUND, False, Policy.QUEUE),
}


# --------------------------------------------------------------------------- values


@dataclasses.dataclass(frozen=True, slots=True)
class Sample:
    """A received sample: concrete ``key``, ``payload`` bytes and the local
    UTC receive time ``t_ns`` (``time.time_ns()`` in the Zenoh callback)."""

    key: str
    payload: bytes
    t_ns: int


@dataclasses.dataclass(frozen=True, slots=True)
class Reply:
    """One reply to a query; ``ok`` is False for an error reply (then
    ``payload`` is the error text, UTF-8)."""

    key: str
    payload: bytes
    ok: bool


@dataclasses.dataclass(frozen=True, slots=True)
class LivelinessEvent:
    """A liveliness token appeared (``alive``) or vanished; ``t_ns`` local UTC."""

    key: str
    alive: bool
    t_ns: int


@dataclasses.dataclass(frozen=True, slots=True)
class SubStats:
    keyexpr: str
    received: int
    delivered: int
    dropped: int


@dataclasses.dataclass(frozen=True, slots=True)
class MeshStats:
    """Counters of the whole session: samples published, received, dropped
    (summed over publishers and all subscriptions, closed ones included) and
    each open subscription's."""

    published: int
    received: int
    dropped: int
    queries_served: int
    subscriptions: tuple[SubStats, ...]


# --------------------------------------------------------------------------- publisher


class Publisher:
    """A declared Zenoh publisher on one key with one QoS class."""

    def __init__(self, zpub: Any, key: str, qos: QoS) -> None:
        self._zpub = zpub
        self.key = key
        self.qos = qos
        self.published = 0
        self._closed = False

    def put(self, payload: bytes) -> None:
        """Publish ``payload``. STATE never blocks (drops on congestion);
        CONTROL/BULK may block briefly while the link drains."""
        if self._closed:
            raise MeshClosed(f"publisher {self.key!r} is closed")
        self._zpub.put(payload)
        self.published += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._zpub.undeclare()


# --------------------------------------------------------------------------- subscription


class Subscription:
    """An async iterator of :class:`Sample` (or :class:`LivelinessEvent` for
    liveliness subscriptions). Ends when closed (or the mesh closes) and the
    buffer is drained. Use as ``async with`` (or ``with``) to close on exit."""

    def __init__(self, loop: asyncio.AbstractEventLoop, keyexpr: str, policy: Policy,
                 maxsize: int, liveliness: bool = False,
                 prefilter: Callable[[bytes], bool] | None = None) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize {maxsize} must be at least 1")
        self.keyexpr = keyexpr
        self.policy = policy
        self.maxsize = maxsize
        self.prefilter = prefilter
        self.received = 0
        self.delivered = 0
        self.dropped = 0
        self.rejected = 0  # payloads the prefilter refused (never buffered)
        self._loop = loop
        self._liveliness = liveliness
        self._lock = threading.Lock()
        self._latest: dict[str, Any] = {}
        self._fifo: collections.deque[Any] = collections.deque()
        self._wake_pending = False
        self._event = asyncio.Event()
        self._closed = False
        self._zsub: Any = None
        self._on_close: Callable[[Subscription], None] | None = None

    # -- Zenoh thread side: never blocks on the loop
    def _on_sample(self, zs: Any) -> None:
        t_ns = time.time_ns()
        key = str(zs.key_expr)
        if self._liveliness:
            item: Any = LivelinessEvent(key, zs.kind == zenoh.SampleKind.PUT, t_ns)
        else:
            if zs.kind != zenoh.SampleKind.PUT:
                return  # deletes carry no message in SkyNet
            payload = zs.payload.to_bytes()
            if self.prefilter is not None and not self.prefilter(payload):
                # a flood of garbage on a key must not displace the real message
                # pending there (LATEST keeps one per key); counted, not buffered
                with self._lock:
                    self.received += 1
                    self.rejected += 1
                return
            item = Sample(key, payload, t_ns)
        with self._lock:
            if self._closed:
                return
            self.received += 1
            if self.policy is Policy.LATEST:
                if key in self._latest:
                    self.dropped += 1  # the older pending sample is replaced
                elif len(self._latest) >= self.maxsize:
                    self.dropped += 1
                    return
                self._latest[key] = item
            else:
                if len(self._fifo) >= self.maxsize:
                    self.dropped += 1
                    return
                self._fifo.append(item)
            if self._wake_pending:
                return
            self._wake_pending = True
        try:
            self._loop.call_soon_threadsafe(self._wake)
        except RuntimeError:  # the loop is closed: nobody will read
            pass

    def _wake(self) -> None:
        self._event.set()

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


# --------------------------------------------------------------------------- queryable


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
                if len(out) > LARGE_PAYLOAD:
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


class Token:
    """A liveliness token; ``close()`` (or the session's end) withdraws it."""

    def __init__(self, ztok: Any, key: str) -> None:
        self._ztok = ztok
        self.key = key
        self._closed = False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._ztok.undeclare()

    def __enter__(self) -> Token:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- mesh


_log_once = threading.Lock()
_log_done = False


def _init_zenoh_log() -> None:
    """Route Zenoh's own (Rust) log to stdout at level ``error`` unless
    RUST_LOG says otherwise: quiet by default."""
    global _log_done
    with _log_once:
        if not _log_done:
            _log_done = True
            with contextlib.suppress(Exception):
                zenoh.init_log_from_env_or("error")


class Mesh:
    """An open Zenoh session bound to the running event loop."""

    def __init__(self, session: Any, cfg: MeshConfig, loop: asyncio.AbstractEventLoop) -> None:
        self.cfg = cfg
        self._s = session
        self._loop = loop
        self._closed = False
        self._pubs: collections.OrderedDict[tuple[str, QoS], Publisher] = collections.OrderedDict()
        self._all_pubs: list[Publisher] = []
        self._subs: set[Subscription] = set()
        self._queryables: list[Queryable] = []
        self._tokens: list[Token] = []
        self._published_direct = 0
        self._closed_received = 0  # counters of subscriptions already closed
        self._closed_dropped = 0

    # -- lifecycle
    @classmethod
    async def connect(cls, cfg: MeshConfig) -> Mesh:
        """Open the session within ``cfg.open_timeout_s``; raise MeshOpenError."""
        _init_zenoh_log()
        loop = asyncio.get_running_loop()
        try:
            zconf = cfg.to_zenoh()
        except zenoh.ZError as exc:  # a value Zenoh's config schema rejects
            raise MeshOpenError(f"invalid Zenoh configuration: {exc}") from None
        fut = loop.run_in_executor(None, zenoh.open, zconf)
        try:
            session = await asyncio.wait_for(asyncio.shield(fut), cfg.open_timeout_s)
        except TimeoutError:
            # the thread may still open it later: close it then
            fut.add_done_callback(lambda f: f.exception() or f.result().close())
            raise MeshOpenError(f"opening the {cfg.mode_name} session took more than "
                                f"{cfg.open_timeout_s:g} s") from None
        except zenoh.ZError as exc:
            raise MeshOpenError(f"cannot open the {cfg.mode_name} session: {exc}") from None
        return cls(session, cfg, loop)

    @classmethod
    @contextlib.asynccontextmanager
    async def open(cls, cfg: MeshConfig) -> AsyncIterator[Mesh]:
        """``async with Mesh.open(cfg) as mesh``: connect, then close on exit."""
        mesh = await cls.connect(cfg)
        try:
            yield mesh
        finally:
            await mesh.close()

    async def __aenter__(self) -> Mesh:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def zid(self) -> str:
        return str(self._s.zid())

    def peers(self) -> list[str]:
        """Zenoh ids of the peers this session is connected to."""
        return [str(z) for z in self._s.info.peers_zid()]

    def routers(self) -> list[str]:
        return [str(z) for z in self._s.info.routers_zid()]

    async def close(self) -> None:
        """Undeclare everything and close the session within
        ``cfg.close_timeout_s``. Subscriptions' iterators end. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for q in self._queryables:
            q.close()
        for sub in list(self._subs):
            sub.close()
        for p in self._all_pubs:
            p.close()
        for t in self._tokens:
            t.close()
        fut = self._loop.run_in_executor(None, self._s.close)
        with contextlib.suppress(TimeoutError, zenoh.ZError):
            await asyncio.wait_for(asyncio.shield(fut), self.cfg.close_timeout_s)

    def _check(self) -> None:
        if self._closed:
            raise MeshClosed("the mesh is closed")

    # -- publish
    def publisher(self, key: str, qos: QoS = QoS.CONTROL) -> Publisher:
        """Declare a publisher on concrete ``key`` with ``qos``."""
        self._check()
        z = _ZENOH_QOS[qos]
        zpub = self._s.declare_publisher(
            key, congestion_control=z.congestion, priority=z.priority, express=z.express,
            reliability=z.reliability)
        pub = Publisher(zpub, key, qos)
        self._all_pubs.append(pub)
        return pub

    def put(self, key: str, payload: bytes, qos: QoS = QoS.CONTROL) -> None:
        """Publish once. STATE and CONTROL reuse a cached publisher per key
        (up to 256 keys); BULK keys (one per photo) are put directly."""
        self._check()
        if qos is QoS.BULK:
            z = _ZENOH_QOS[qos]
            self._s.put(key, payload, congestion_control=z.congestion, priority=z.priority,
                        express=z.express)
            self._published_direct += 1
            return
        pub = self._pubs.get((key, qos))
        if pub is None:
            pub = self.publisher(key, qos)
            self._pubs[(key, qos)] = pub
            if len(self._pubs) > 256:
                _, old = self._pubs.popitem(last=False)
                self._published_direct += old.published
                old.close()
                self._all_pubs.remove(old)
        else:
            self._pubs.move_to_end((key, qos))
        pub.put(payload)

    # -- subscribe
    def subscribe(self, keyexpr: str, qos_or_policy: QoS | Policy = QoS.CONTROL, *,
                  maxsize: int = 1024, remote_only: bool = False,
                  prefilter: Callable[[bytes], bool] | None = None) -> Subscription:
        """Subscribe to ``keyexpr``; see the module docstring for the policies.
        ``remote_only`` skips this session's own publications. ``prefilter``
        (payload -> bool, run on Zenoh's thread: keep it to a cheap look such as
        :meth:`skynet.messages.Message.plausible`) refuses payloads before they
        are buffered, counted in ``Subscription.rejected``."""
        self._check()
        policy = (qos_or_policy if isinstance(qos_or_policy, Policy)
                  else _ZENOH_QOS[qos_or_policy].policy)
        sub = Subscription(self._loop, keyexpr, policy, maxsize, prefilter=prefilter)
        sub._zsub = self._s.declare_subscriber(
            keyexpr, zenoh.handlers.Callback(sub._on_sample, indirect=_INDIRECT),
            allowed_origin=zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY)
        self._register(sub)
        return sub

    def liveliness(self, keyexpr: str, *, history: bool = True,
                   maxsize: int = 4096) -> Subscription:
        """Join/leave events (:class:`LivelinessEvent`) of tokens matching
        ``keyexpr``; with ``history`` the present ones come first as joins."""
        self._check()
        sub = Subscription(self._loop, keyexpr, Policy.QUEUE, maxsize, liveliness=True)
        sub._zsub = self._s.liveliness().declare_subscriber(
            keyexpr, zenoh.handlers.Callback(sub._on_sample), history=history)
        self._register(sub)
        return sub

    def _register(self, sub: Subscription) -> None:
        self._subs.add(sub)

        def gone(s: Subscription) -> None:
            if s in self._subs:
                self._subs.discard(s)
                self._closed_received += s.received
                self._closed_dropped += s.dropped
        sub._on_close = gone

    # -- liveliness
    def token(self, key: str) -> Token:
        """Declare a liveliness token on concrete ``key``."""
        self._check()
        tok = Token(self._s.liveliness().declare_token(key), key)
        self._tokens.append(tok)
        return tok

    async def members(self, keyexpr: str, timeout: float = 2.0) -> list[str]:
        """Keys of the liveliness tokens alive now that match ``keyexpr``."""
        self._check()
        done: asyncio.Future[None] = self._loop.create_future()
        keys: list[str] = []

        def on_reply(r: Any) -> None:
            if r.ok is not None:
                self._loop.call_soon_threadsafe(keys.append, str(r.ok.key_expr))

        def on_done() -> None:
            self._loop.call_soon_threadsafe(_set_done, done)

        self._s.liveliness().get(keyexpr, zenoh.handlers.Callback(on_reply, on_done),
                                 timeout=timeout)
        await asyncio.wait_for(done, timeout + 5.0)
        await asyncio.sleep(0)  # let queued appends run
        return sorted(set(keys))

    # -- queries
    def queryable(self, keyexpr: str, handler: Handler, *, complete: bool = True,
                  max_pending: int = 16) -> Queryable:
        """Serve queries on ``keyexpr`` with ``await handler(key, payload)``
        returning the reply bytes; an exception becomes an error reply."""
        self._check()
        q = Queryable(self, keyexpr, handler, max_pending)
        q._zq = self._s.declare_queryable(keyexpr, zenoh.handlers.Callback(q._on_query),
                                          complete=complete)
        self._queryables.append(q)
        return q

    async def query(self, key: str, payload: bytes | None = None, *, timeout: float = 5.0,
                    qos: QoS = QoS.CONTROL, all_targets: bool = False) -> list[Reply]:
        """Send a query and collect its replies until all repliers finished
        or ``timeout`` s passed. Raises QueryTimeout when there is no reply."""
        self._check()
        z = _ZENOH_QOS[qos]
        done: asyncio.Future[None] = self._loop.create_future()
        replies: list[Reply] = []
        loop = self._loop

        def on_reply(r: Any) -> None:  # Zenoh thread
            ok = r.ok
            if ok is not None:
                rep = Reply(str(ok.key_expr), ok.payload.to_bytes(), True)
            else:
                text = r.err.payload.to_bytes()
                if r.replier_id is None and text == b"Timeout":
                    return  # Zenoh's own timeout marker, not a replier's answer
                rep = Reply(key, text, False)
            loop.call_soon_threadsafe(replies.append, rep)

        def on_done() -> None:  # Zenoh thread: every reply was handed over before
            loop.call_soon_threadsafe(_set_done, done)

        kwargs: dict[str, Any] = dict(
            target=zenoh.QueryTarget.ALL if all_targets else zenoh.QueryTarget.BEST_MATCHING,
            # every reply as it comes: no merging of same-key replies, no waiting
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout, congestion_control=z.congestion, priority=z.priority,
            express=z.express)
        if payload is not None:
            kwargs["payload"] = payload
        handler = zenoh.handlers.Callback(on_reply, on_done)
        if payload is not None and len(payload) > LARGE_PAYLOAD:
            await asyncio.to_thread(self._s.get, key, handler, **kwargs)
        else:
            self._s.get(key, handler, **kwargs)
        try:
            await asyncio.wait_for(asyncio.shield(done), timeout + 5.0)
        except TimeoutError:
            pass  # Zenoh failed to finalise: report what arrived
        await asyncio.sleep(0)
        if not replies:
            raise QueryTimeout(key, timeout)
        return list(replies)

    async def request(self, key: str, payload: bytes | None = None, *, timeout: float = 5.0,
                      qos: QoS = QoS.CONTROL) -> bytes:
        """One query, one answer: the first OK reply's payload. Raises
        QueryTimeout (nobody answered) or RemoteError (an error reply)."""
        replies = await self.query(key, payload, timeout=timeout, qos=qos)
        for r in replies:
            if r.ok:
                return r.payload
        raise RemoteError(key, replies[0].payload.decode("utf-8", "replace"))

    # -- statistics
    def stats(self) -> MeshStats:
        subs = tuple(s.stats() for s in self._subs)
        return MeshStats(
            published=self._published_direct + sum(p.published for p in self._all_pubs),
            received=self._closed_received + sum(s.received for s in subs),
            dropped=self._closed_dropped + sum(s.dropped for s in subs),
            queries_served=sum(q.served for q in self._queryables),
            subscriptions=subs,
        )


def _set_done(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
