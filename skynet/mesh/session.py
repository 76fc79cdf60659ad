"""The open Zenoh session bound to the event loop (:class:`Mesh`) and its
counters (:class:`MeshStats`)."""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import dataclasses
import threading
from collections.abc import AsyncIterator, Callable
from typing import Any

import zenoh

from skynet.wire import SMALL_LIMIT

from .config import MeshConfig, insecure_endpoints
from .errors import MeshClosed, MeshOpenError, QueryTimeout, RemoteError
from .liveliness import Token
from .publisher import Publisher
from .qos import LARGE_PAYLOAD_BYTES, ZENOH_QOS, Policy, QoS
from .queryable import Handler, Queryable, Reply
from .subscription import SubStats, Subscription

__all__ = ["Mesh", "MeshStats"]

#: Run subscription callbacks on Zenoh's own thread (False) or on a helper
#: thread that zenoh-python adds (True). Our callbacks are short and never
#: block, so the direct call saves a thread hop (see bench/mesh_latency.py).
_INDIRECT = False

#: Publishers ``Mesh.put`` keeps declared, least recently used evicted first.
PUBLISHER_CACHE_KEYS = 256

#: Extra wait (s) past a query's own timeout for Zenoh to report it finished.
_FINISH_GRACE_S = 5.0
#: how often a small query nobody serves yet is sent again, until its timeout (s)
NO_SERVER_RETRY_S = 0.05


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


log = logging.getLogger("skynet.mesh")

#: How often a session with allow_insecure repeats its warning (s).
INSECURE_WARNING_PERIOD_S = 60.0


async def _warn_insecure(problems: list[str]) -> None:
    while True:
        log.warning("allow_insecure: this node's mesh is reachable without authentication: %s",
                    "; ".join(problems))
        await asyncio.sleep(INSECURE_WARNING_PERIOD_S)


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
        self._insecure_task: asyncio.Task[None] | None = None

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
        mesh = cls(session, cfg, loop)
        insecure = insecure_endpoints(zconf)
        if insecure:  # to_zenoh refused them unless cfg.allow_insecure
            mesh._insecure_task = loop.create_task(_warn_insecure(insecure), name="mesh-insecure-warning")
        return mesh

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
        if self._insecure_task is not None:
            self._insecure_task.cancel()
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
        z = ZENOH_QOS[qos]
        zpub = self._s.declare_publisher(
            key, congestion_control=z.congestion, priority=z.priority, express=z.express,
            reliability=z.reliability)
        pub = Publisher(zpub, key, qos)
        self._all_pubs.append(pub)
        return pub

    def put(self, key: str, payload: bytes, qos: QoS = QoS.CONTROL) -> None:
        """Publish once. STATE and CONTROL reuse a cached publisher per key
        (up to ``PUBLISHER_CACHE_KEYS``); BULK keys (one per photo) are put directly."""
        self._check()
        if qos is QoS.BULK:
            z = ZENOH_QOS[qos]
            self._s.put(key, payload, congestion_control=z.congestion, priority=z.priority,
                        express=z.express)
            self._published_direct += 1
            return
        pub = self._pubs.get((key, qos))
        if pub is None:
            pub = self.publisher(key, qos)
            self._pubs[(key, qos)] = pub
            if len(self._pubs) > PUBLISHER_CACHE_KEYS:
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
                  prefilter: Callable[[str, bytes], bool] | None = None,
                  max_payload: int | None = None, wake: bool = True) -> Subscription:
        """Subscribe to ``keyexpr``; see the skynet.mesh package docstring for the policies.
        ``remote_only`` skips this session's own publications. ``prefilter``
        ((key, payload) -> bool, run on Zenoh's thread: keep it to a cheap look such as
        :meth:`skynet.messages.Message.plausible`) refuses payloads before they
        are buffered, counted in ``Subscription.rejected``. ``max_payload``
        (bytes; default SMALL_LIMIT for the STATE and CONTROL classes, whose
        messages are all small) refuses a larger payload before it is copied
        out of Zenoh's buffer, also counted in ``rejected``. ``wake=False``: samples
        never wake the event loop; read them with ``Subscription.drain``."""
        self._check()
        policy = (qos_or_policy if isinstance(qos_or_policy, Policy)
                  else ZENOH_QOS[qos_or_policy].policy)
        if max_payload is None and qos_or_policy in (QoS.STATE, QoS.CONTROL):
            max_payload = SMALL_LIMIT
        sub = Subscription(self._loop, keyexpr, policy, maxsize, prefilter=prefilter, max_payload=max_payload,
                           wake=wake)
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
            keyexpr, zenoh.handlers.Callback(sub._on_liveliness), history=history)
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
        await asyncio.wait_for(done, timeout + _FINISH_GRACE_S)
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
        or ``timeout`` s passed. Raises QueryTimeout when there is no reply.

        A small query that Zenoh finishes at once with no reply found no
        queryable on the key: its node may be up while its declaration is
        still on the way (a command sent just after the node said it was
        ready, a link being set up). It is sent again, every
        ``NO_SERVER_RETRY_S`` s, until the timeout. Not sent again after any
        reply, nor when a queryable was reached (every SkyNet queryable
        answers, ok or error), nor above ``LARGE_PAYLOAD_BYTES``: a photo
        is not re-sent through a router, the forwarder has its own backoff."""
        self._check()
        loop = self._loop
        deadline = loop.time() + timeout
        retry = payload is None or len(payload) <= LARGE_PAYLOAD_BYTES
        while True:
            remaining = max(deadline - loop.time(), 0.001)
            replies, finished = await self._query_once(key, payload, remaining, qos, all_targets)
            if replies:
                return replies
            if not (retry and finished and deadline - loop.time() > NO_SERVER_RETRY_S):
                raise QueryTimeout(key, timeout)
            await asyncio.sleep(NO_SERVER_RETRY_S)

    async def _query_once(self, key: str, payload: bytes | None, timeout: float, qos: QoS,
                          all_targets: bool) -> tuple[list[Reply], bool]:
        """One Zenoh get: its replies, and whether Zenoh finished it before ``timeout``."""
        z = ZENOH_QOS[qos]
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
        t0 = loop.time()
        if payload is not None and len(payload) > LARGE_PAYLOAD_BYTES:
            await asyncio.to_thread(self._s.get, key, handler, **kwargs)
        else:
            self._s.get(key, handler, **kwargs)
        try:
            await asyncio.wait_for(asyncio.shield(done), timeout + _FINISH_GRACE_S)
        except TimeoutError:
            pass  # Zenoh failed to finalise: report what arrived
        await asyncio.sleep(0)
        # finished early: Zenoh's own timeout was not what ended the query
        return list(replies), done.done() and loop.time() - t0 < 0.5 * timeout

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
