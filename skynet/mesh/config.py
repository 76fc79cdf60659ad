"""How to open the Zenoh session: :class:`Mode`, :class:`MeshConfig` (with
endpoint validation) and its translation into a ``zenoh.Config``.

Transport security: an endpoint that is reachable from another machine
(anything but a loopback address or a Unix socket) must be ``tls/`` or
``quic/`` with a CA certificate configured, or the session is refused with
:class:`InsecureEndpoint`, unless ``allow_insecure = true`` is set explicitly
(then the session logs a WARNING at start and every minute). The check reads
the final Zenoh configuration, so endpoints from a JSON5 file and Zenoh's
defaults are checked too; a peer given no ``listen`` endpoint listens on
loopback only (Zenoh's own default would be every interface).

Message size: every session caps a received message at
:data:`MAX_MESSAGE_BYTES`, just above the largest legal SkyNet message (a
32 MiB photo with its metadata); Zenoh's default would accept 1 GiB.
"""

from __future__ import annotations

import dataclasses
import enum
import ipaddress
import json
import pathlib
from typing import Any

import zenoh

from skynet.tlsfiles import CertError, check_node_files
from skynet.wire import PHOTO_LIMIT

from .errors import InsecureEndpoint, MeshOpenError

__all__ = ["Mode", "MeshConfig", "MAX_MESSAGE_BYTES", "insecure_endpoints"]

#: Received-message cap (bytes): the largest legal message (PHOTO_LIMIT) plus
#: 1 MiB for Zenoh's own framing of a query carrying it.
MAX_MESSAGE_BYTES = PHOTO_LIMIT + 1024 * 1024
#: Where a peer listens when its configuration names no endpoint.
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
#: Zenoh's connect retry (ms): the first retry of a dialled endpoint, and the longest wait between two
CONNECT_RETRY_INIT_MS = 250
CONNECT_RETRY_MAX_MS = 1000
#: Whom a node dials when gossip tells of it: routers only. A peer dials the peers its connect list
#: names and no other; Zenoh's default also dials every peer it hears of, so both sides of a pair
#: whose configs dial one way end up dialling each other, the mutual dialling of
#: eclipse-zenoh/zenoh#2806 (a freeze past the lease then left a pair deaf to each other for good,
#: tests/test_mesh_recovery.py). Peers that do not dial each other do not meet: Zenoh 1.10's router does not
#: carry data between two peers (tests/test_gateway.py wires its peers as the loopback does).
GOSSIP_AUTOCONNECT = {"router": [], "peer": ["router"]}
#: Protocols that authenticate and encrypt (with the TLS settings of transport/link/tls).
_SECURE_PROTOCOLS = ("tls", "quic")
#: Protocols that never leave the machine.
_LOCAL_PROTOCOLS = ("unixsock-stream", "vsock")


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
    allow_insecure: bool = False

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
        if self.zenoh_config is None and not self.allow_insecure:
            # without a JSON5 file there are no TLS settings: refuse a plain (or CA-less) endpoint
            # off loopback as soon as the config is read, naming it (to_zenoh checks the rest)
            plain = [f"{name} {ep}: " + ("TLS without a CA certificate (no zenoh_config)"
                                         if ep.partition("/")[0] in _SECURE_PROTOCOLS
                                         else f"plain {ep.partition('/')[0]} on a non-loopback address")
                     for name in ("listen", "connect") for ep in getattr(self, name) if not _is_local_endpoint(ep)]
            if plain:
                raise InsecureEndpoint(
                    "unauthenticated endpoints reachable from the network: " + ", ".join(plain)
                    + ". Use tls/ endpoints with a zenoh_config holding the certificates (skynet certs, "
                      "deploy/README.md), loopback addresses, or set allow_insecure = true to accept the risk")
        if self.open_timeout_s <= 0 or self.close_timeout_s <= 0:
            raise ValueError("open_timeout_s and close_timeout_s must be positive")

    def to_zenoh(self) -> zenoh.Config:
        """The ``zenoh.Config`` for this configuration. Raises MeshOpenError if
        a ``ca.key`` sits beside the TLS files (skynet.certs.check_node_files)."""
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
        elif not file:
            # Zenoh's default would listen on every interface; a peer not told
            # where to listen stays on loopback (a random port)
            conf.insert_json5("listen/endpoints", json.dumps({"peer": [LOOPBACK_ANY_PORT]}))
        if self.connect:
            ins("connect/endpoints", list(self.connect), None)
        ins("scouting/multicast/enabled", self.multicast_scouting, False)
        ins("scouting/gossip/enabled", self.gossip_scouting, True)
        ins("scouting/gossip/autoconnect", None, GOSSIP_AUTOCONNECT)
        ins("transport/link/tx/lease", self.lease_ms, 1000)
        ins("transport/link/tx/keep_alive", self.keep_alive, 4)
        # a dialler whose transport closed (the peer was silent past the lease) tries again every
        # CONNECT_RETRY_MS: Zenoh's default backs off to 4 s, longer than a whole 1 s lease and a
        # freeze put together, and a peer is deaf to the other meanwhile
        ins("connect/retry", None, {"period_init_ms": CONNECT_RETRY_INIT_MS,
                                    "period_max_ms": CONNECT_RETRY_MAX_MS, "period_increase_factor": 2})
        ins("transport/shared_memory/enabled", self.shared_memory, False)
        conf.insert_json5("transport/link/rx/max_message_size", json.dumps(MAX_MESSAGE_BYTES))
        try:
            # a node holding the site's CA key could mint any role's certificate
            check_node_files(json.loads(conf.get_json("transport/link/tls")))
        except CertError as exc:
            raise MeshOpenError(str(exc)) from None
        problems = insecure_endpoints(conf)
        if problems and not self.allow_insecure:
            raise InsecureEndpoint(
                "refusing unauthenticated endpoints reachable from the network: " + "; ".join(problems)
                + ". Use tls/ endpoints with certificates (skynet certs, deploy/README.md), loopback "
                  "addresses, or set allow_insecure = true in [mesh] to accept the risk")
        return conf

    @property
    def mode_name(self) -> str:
        """The mode for messages ("from file" when the JSON5 file decides)."""
        if self.mode is not None:
            return self.mode.value
        return "from file" if self.zenoh_config is not None else Mode.PEER.value


def _is_local_endpoint(ep: str) -> bool:
    """A plain endpoint that stays on this machine (loopback, a Unix socket)."""
    proto, _, addr = ep.partition("/")
    return proto in _LOCAL_PROTOCOLS or (proto not in _SECURE_PROTOCOLS and _is_local_address(addr))


def _is_local_address(addr: str) -> bool:
    host = addr.rsplit(":", 1)[0] if ":" in addr else addr
    host = host.strip("[]").split("#")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False                       # a host name other than localhost: assume reachable


def insecure_endpoints(conf: zenoh.Config) -> list[str]:
    """Endpoints of ``conf`` that someone on the network could reach without
    TLS: plain protocols on a non-loopback address, or TLS without a CA."""
    mode = json.loads(conf.get_json("mode"))
    listen = json.loads(conf.get_json("listen/endpoints"))
    if isinstance(listen, dict):              # Zenoh's per-mode default
        listen = listen.get(mode, [])
    connect = json.loads(conf.get_json("connect/endpoints"))
    if isinstance(connect, dict):
        connect = connect.get(mode, [])
    tls = json.loads(conf.get_json("transport/link/tls"))
    out = []
    for role, eps in (("listen", [] if mode == "client" else listen), ("connect", connect)):
        for ep in eps:
            proto, _, addr = str(ep).partition("/")
            if proto in _LOCAL_PROTOCOLS or (proto not in _SECURE_PROTOCOLS and _is_local_address(addr)):
                continue
            if proto in _SECURE_PROTOCOLS:
                if tls.get("root_ca_certificate"):
                    continue
                out.append(f"{role} {ep}: TLS without a CA certificate (transport/link/tls)")
            else:
                out.append(f"{role} {ep}: plain {proto} on a non-loopback address")
    return out
