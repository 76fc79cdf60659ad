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
background (at least every second, ``CONNECT_RETRY_MAX_MS``, so that a peer
frozen past the lease is heard again within a second of waking), so a peer
opens even when nobody listens yet; a client fails to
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

from .config import MAX_MESSAGE_BYTES, MeshConfig, Mode, insecure_endpoints
from .errors import InsecureEndpoint, MeshClosed, MeshError, MeshOpenError, QueryTimeout, RemoteError
from .liveliness import LivelinessEvent, Token
from .publisher import Publisher
from .qos import LARGE_PAYLOAD_BYTES, Policy, QoS
from .queryable import Handler, Queryable, Reply
from .session import Mesh, MeshStats
from .subscription import Sample, SubStats, Subscription

__all__ = [
    "Mode", "QoS", "Policy", "MeshConfig", "Mesh", "Sample", "Reply", "LivelinessEvent",
    "Publisher", "Subscription", "Queryable", "Token", "MeshStats",
    "MeshError", "MeshOpenError", "MeshClosed", "QueryTimeout", "RemoteError",
    "SubStats", "Handler", "LARGE_PAYLOAD_BYTES", "InsecureEndpoint", "MAX_MESSAGE_BYTES", "insecure_endpoints",
]
