"""The MAVLink byte link to one autopilot: a small state machine under a supervision policy.

Endpoints are ``tcp:HOST:PORT`` (we connect) or ``udpin:HOST:PORT`` (we listen).
Over UDP the link answers its *peer*: either pinned (``peer``, "HOST:PORT",
and then datagrams from anywhere else are dropped and counted in
``stats["foreign"]``) or adopted from the source of a datagram that held an
authentic packet of the vehicle, as ``on_data`` reports after parsing it
(from the autopilot's system id; correctly signed when signing is on). A
junk or wrongly signed datagram therefore cannot redirect our HEARTBEATs
and commands; without signing, a spoofed packet of the vehicle's system id
still could, which is what pinning the peer prevents. Each datagram is
parsed on its own (``on_datagram``), so a junk one's partial header cannot
swallow the vehicle's next packet. One task owns the socket and one method
(:meth:`MavlinkLink._set_state`) changes :attr:`MavlinkLink.state`. Each
connection is one run of :meth:`MavlinkLink._session`: a failed connect or a
lost connection is a failure that the policy (:mod:`skynet.supervision`)
answers with the delay before the next try, or by giving up; then the state
is GAVE_UP, the error is logged at ERROR and :meth:`MavlinkLink.problem`
says why. The default policy backs off to 5 s and never gives up: a vehicle
in flight keeps trying to reach its autopilot.

The link sends our HEARTBEAT at 1 Hz while connected. Bytes read go to the
``on_data`` callback (the pymavlink parser), which returns whether they held
an authentic packet of the vehicle; nothing here blocks the event loop.

MAVLink 2 signing (``signing_key``, docs/signing.md): every packet out is
signed; a packet in is dropped unless correctly signed and fresh. pymavlink's
own check records a stream's timestamp *before* it verifies the signature,
so one forged packet with a future timestamp would make every genuine one
after it look replayed; :func:`check_signature` verifies first, as the C
library's mavlink_signature_check does.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import logging
import socket
import types
from collections.abc import Callable
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from skynet.ardupilot import check_signed, packet_timestamp, signing_timestamp_now
from skynet.supervision import GaveUp, Policy, Supervisor, SupervisorState, backoff, supervise

from ..base import LinkState, NotConnected

log = logging.getLogger(__name__)

#: Time limit of one TCP connect (s).
OPEN_TIMEOUT_S = 5.0
#: Bytes asked of the TCP stream per read.
READ_CHUNK_BYTES = 65536
#: Our HEARTBEAT period (s); ArduPilot's GCS failsafe watches for it.
HEARTBEAT_PERIOD_S = 1.0
#: MAVLink 2 signing: key length (bytes) and the link id our packets carry.
SIGNING_KEY_BYTES = 32
SIGNING_LINK_ID = 0


def default_reconnect() -> Policy:
    """Reconnect after 0.25 s, doubling to 5 s; never give up."""
    return backoff(first_s=0.25, factor=2.0, max_s=5.0, max_attempts=None)


class Scheme(enum.Enum):
    TCP = "tcp"
    UDPIN = "udpin"


class Endpoint(NamedTuple):
    scheme: Scheme
    host: str
    port: int


def parse_peer(peer: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[autopilot] peer``) -> (host, port)."""
    host, sep, port = peer.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"autopilot peer {peer!r}: expected HOST:PORT")
    return host.strip("[]"), int(port)


def parse_url(url: str) -> Endpoint:
    """``tcp:HOST:PORT`` or ``udpin:HOST:PORT`` -> (scheme, host, port)."""
    try:
        scheme, host, port = url.split(":")
        return Endpoint(Scheme(scheme), host, int(port))
    except ValueError:
        raise ValueError(f"autopilot url {url!r}: expected tcp:HOST:PORT or udpin:HOST:PORT") from None


def check_signature(mav, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """pymavlink's ``MAVLink.check_signature`` replaced by the C library's check
    (skynet.ardupilot.check_signed: signature first, then the stream's
    timestamp), keeping pymavlink's signing state on ``mav.signing``."""
    sig = mav.signing
    buf = bytes(msgbuf)
    if check_signed(sig.secret_key, buf, src_system, src_component, sig.stream_timestamps,
                    sig.timestamp, max_streams=None) is not None:
        return False
    sig.timestamp = max(sig.timestamp, packet_timestamp(buf))
    return True


def enable_signing(mav, key: bytes, unix_s: float | None = None) -> None:
    """Sign every packet ``mav`` sends with ``key`` and reject every unsigned one it parses.

    Our first timestamp is ``unix_s`` (default: now) as a signing timestamp; a board clock
    before 2015 gives 0, never a negative one (skynet.ardupilot.signing_timestamp_now), and
    the first authentic packet of the vehicle moves it up to the vehicle's (check_signature)."""
    if len(key) != SIGNING_KEY_BYTES:
        raise ValueError(f"MAVLink signing key must be {SIGNING_KEY_BYTES} bytes")
    mav.check_signature = types.MethodType(check_signature, mav)
    mav.signing.secret_key = key
    # reject every unsigned packet, but count it (pymavlink only counts with a callback)
    mav.signing.allow_unsigned_callback = lambda _mav, _msgid: False
    mav.signing.link_id = SIGNING_LINK_ID
    mav.signing.timestamp = signing_timestamp_now(unix_s)
    mav.signing.sign_outgoing = True


class LinkLost(ConnectionError):
    """The autopilot's connection ended."""


class _UdpProtocol(asyncio.DatagramProtocol):
    """A listening UDP socket answering one peer: pinned, or adopted only from a
    datagram that ``on_data`` vouches for (see the module docstring)."""

    def __init__(self, on_data: Callable[[bytes], bool], on_lost: Callable[[], None],
                 pinned: tuple[str, int] | None, stats: dict[str, int]) -> None:
        self.on_data, self.on_lost = on_data, on_lost
        self.pinned = pinned
        self.peer = pinned
        self.stats = stats
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        src = (addr[0], addr[1])
        if self.pinned is not None and src != self.pinned:
            self.stats["foreign"] = self.stats.get("foreign", 0) + 1
            return
        if self.on_data(data) and src != self.peer:
            log.info("autopilot peer %s:%d (an authentic packet of the vehicle came from there)", *src)
            self.peer = src

    def connection_lost(self, exc):
        self.on_lost()


class MavlinkLink:
    """The connection to one autopilot, reconnected under ``reconnect``.

    ``mav`` packs what :meth:`send` sends (and signs it, see
    :func:`enable_signing`); ``on_data`` receives every chunk read;
    ``on_state`` hears every state change. ``stats`` counts "tx" and
    "reconnects" (connections lost after they were up)."""

    def __init__(self, mav, *, on_data: Callable[[bytes], bool | None],
                 on_state: Callable[[LinkState], None] = lambda state: None,
                 reconnect: Policy | None = None, stats: dict[str, int] | None = None,
                 peer: str | None = None, on_datagram: Callable[[bytes], bool] | None = None) -> None:
        self.mav = mav
        self.url = ""
        self.state = LinkState.DISCONNECTED
        self.stats = {"tx": 0, "reconnects": 0, "foreign": 0} if stats is None else stats
        self.peer = None if peer is None else parse_peer(peer)   # pinned UDP peer (host, port)
        self._on_datagram = on_data if on_datagram is None else on_datagram
        self.supervisor = Supervisor("autopilot link", default_reconnect() if reconnect is None else reconnect)
        self._on_data = on_data
        self._on_state = on_state
        self._endpoint: Endpoint | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._udp: _UdpProtocol | None = None
        self._tasks: list[asyncio.Task] = []
        self._closing = False

    def start(self, url: str) -> None:
        """Begin connecting to ``url`` (once; later calls keep the running link)."""
        endpoint = parse_url(url)
        if self._tasks:
            return
        self.url, self._endpoint = url, endpoint
        self.supervisor.name = f"autopilot link {url}"
        self._tasks = [asyncio.create_task(self._run(), name="mavlink-link"),
                       asyncio.create_task(self._heartbeat_loop(), name="mavlink-heartbeat")]

    def problem(self) -> str:
        """Why the link is not up (retrying or gave up), or "" when all is well."""
        return self.supervisor.describe()

    def _set_state(self, new: LinkState) -> None:
        if new is not self.state:
            log.info("autopilot link %s -> %s", self.state.value, new.value)
            self.state = new
            self._on_state(new)

    def send(self, msg) -> None:
        """Pack and send one message; NotConnected unless the link is up."""
        if self.state is not LinkState.CONNECTED:
            why = self.problem()
            raise NotConnected(f"autopilot link {self.url} is {self.state.value}" + (f": {why}" if why else ""))
        data = msg.pack(self.mav)
        self.stats["tx"] += 1
        if self._writer is not None:
            self._writer.write(data)
        elif self._udp is not None and self._udp.peer is not None and self._udp.transport is not None:
            self._udp.transport.sendto(data, self._udp.peer)

    async def _run(self) -> None:
        try:
            await supervise(self.supervisor, self._session, retry_on=(OSError, TimeoutError), log=log,
                            on_change=self._supervision_changed)
        except GaveUp:
            return  # logged at ERROR by supervise; the state is GAVE_UP
        except Exception as exc:  # not a link failure: a bug, never retried, but never silent either
            log.exception("autopilot link %s failed", self.url)
            self.supervisor.last_error = f"{type(exc).__name__}: {exc}"
            self.supervisor.state = SupervisorState.GAVE_UP
            self._set_state(LinkState.GAVE_UP)
            return
        self._set_state(LinkState.CLOSED)

    def _supervision_changed(self, sup: Supervisor) -> None:
        if sup.state is SupervisorState.GAVE_UP:
            self._set_state(LinkState.GAVE_UP)
        elif sup.state is SupervisorState.RETRYING:
            self._set_state(LinkState.DISCONNECTED)

    async def _session(self) -> None:
        """One connection, from connect to loss; returns only when the link is closed."""
        ep = self._endpoint
        self._set_state(LinkState.CONNECTING)
        if ep.scheme is Scheme.TCP:
            reader, self._writer = await asyncio.wait_for(asyncio.open_connection(ep.host, ep.port),
                                                          OPEN_TIMEOUT_S)
        else:
            lost = asyncio.Event()
            loop = asyncio.get_running_loop()
            pinned = None
            if self.peer is not None:  # resolved once per session: datagrams name their source by address
                infos = await loop.getaddrinfo(*self.peer, type=socket.SOCK_DGRAM)
                pinned = (infos[0][4][0], infos[0][4][1])
            _transport, self._udp = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self._on_datagram, lost.set, pinned, self.stats),
                local_addr=(ep.host, ep.port))
        self._set_state(LinkState.CONNECTED)
        try:
            if ep.scheme is Scheme.TCP:
                while data := await reader.read(READ_CHUNK_BYTES):
                    self._on_data(data)
            else:
                await lost.wait()
        except (OSError, asyncio.IncompleteReadError) as exc:
            if not self._closing:
                self.stats["reconnects"] += 1
            raise LinkLost(f"{self.url}: {exc}") from exc
        finally:
            self._drop_socket()
        if self._closing:
            return
        self.stats["reconnects"] += 1
        raise LinkLost(f"{self.url} closed by the autopilot")

    def _drop_socket(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._udp is not None and self._udp.transport is not None:
            self._udp.transport.close()
        self._udp = None

    async def _heartbeat_loop(self) -> None:
        """Our HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER, so that ArduPilot's GCS failsafe watches us."""
        while True:
            with contextlib.suppress(NotConnected):
                self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
            await asyncio.sleep(HEARTBEAT_PERIOD_S)

    async def close(self) -> None:
        """Stop reconnecting, close the socket; the state ends CLOSED."""
        self._closing = True
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._drop_socket()
        self._set_state(LinkState.CLOSED)
