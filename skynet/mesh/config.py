"""How to open the Zenoh session: :class:`Mode`, :class:`MeshConfig` (with
endpoint validation) and its translation into a ``zenoh.Config``."""

from __future__ import annotations

import dataclasses
import enum
import json
import pathlib
from typing import Any

import zenoh

from .errors import MeshOpenError

__all__ = ["Mode", "MeshConfig"]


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
