"""The view node's configuration: ``view.toml`` and its CLI overrides.

``view.toml``::

    site = "bridge"                       # default: the mission's site
    mission = "/etc/skynet/mission.toml"  # optional: obstacles, surfaces, the plan's id
    listen = "127.0.0.1:8080"             # the web page; off loopback it requires the token
    foxglove = "127.0.0.1:8765"           # the Foxglove live connection (WebSocket)
    token = ""                            # "" = a fresh random token at every start
    rate_hz = 10.0                        # page and Foxglove updates per second
    log_dir = "/var/log/skynet"           # view.mcap (commands, log lines); "" = none

    [mesh]                                # skynet.mesh.MeshConfig; default a client
    connect = ["tls/192.168.50.1:7447"]   # the site gateway
    zenoh_config = "/etc/skynet/zenoh/zenoh-gcs.json5"   # the gcs role's secure config
"""

from __future__ import annotations

import dataclasses
import ipaddress
import pathlib
from typing import Any

from skynet import config
from skynet.config import ConfigError
from skynet.mesh import MeshConfig, Mode

DEFAULT_LISTEN = "127.0.0.1:8080"
DEFAULT_FOXGLOVE = "127.0.0.1:8765"
DEFAULT_HOST = "127.0.0.1"
#: Updates per second of the page and the Foxglove channels: above the 5 Hz an
#: operator needs to see a drone move smoothly, below the agents' 25 Hz state rate.
DEFAULT_RATE_HZ = 10.0
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 50.0


@dataclasses.dataclass(frozen=True, slots=True)
class HostPort:
    """A TCP bind address; ``port`` 0 lets the system choose."""

    host: str
    port: int

    @property
    def loopback(self) -> bool:
        """True when only this machine can reach it (127.0.0.0/8, ::1, localhost)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host.strip("[]")).is_loopback
        except ValueError:
            return False

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


def parse_host_port(text: str, what: str = "address") -> HostPort:
    """``[HOST:]PORT`` (HOST defaults to 127.0.0.1); ValueError naming ``what``."""
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{what} {text!r}: expected [HOST:]PORT with PORT an integer") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"{what} {text!r}: port {p} is not in 0..65535")
    return HostPort(host or DEFAULT_HOST, p)


@dataclasses.dataclass(frozen=True, slots=True)
class ViewConfig:
    site: str = ""
    mission: pathlib.Path | None = None
    listen: str = DEFAULT_LISTEN
    foxglove: str = DEFAULT_FOXGLOVE
    token: str = ""
    rate_hz: float = DEFAULT_RATE_HZ
    log_dir: str = ""
    mesh: MeshConfig = MeshConfig(mode=Mode.CLIENT)

    def __post_init__(self) -> None:
        parse_host_port(self.listen, "listen")
        parse_host_port(self.foxglove, "foxglove")
        if not MIN_RATE_HZ <= self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz {self.rate_hz} is not in {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g}")

    @property
    def listen_addr(self) -> HostPort:
        return parse_host_port(self.listen, "listen")

    @property
    def foxglove_addr(self) -> HostPort:
        return parse_host_port(self.foxglove, "foxglove")


def from_args(args: Any) -> ViewConfig:
    """The file of ``--config`` (if any) with the flags applied; ConfigError naming what is wrong."""
    cfg = config.load(ViewConfig, args.config) if args.config else ViewConfig()
    mesh = cfg.mesh
    if mesh.mode is None and mesh.zenoh_config is None and not args.zenoh_config:
        mesh = dataclasses.replace(mesh, mode=Mode.CLIENT)  # a view is a client of the gateway
    try:
        if args.connect:
            mesh = dataclasses.replace(mesh, connect=tuple(args.connect))
        if args.zenoh_config:
            mesh = dataclasses.replace(mesh, zenoh_config=pathlib.Path(args.zenoh_config))
        cfg = config.override(cfg, site=args.site, listen=args.listen, foxglove=args.foxglove,
                              log_dir=args.log_dir, rate_hz=args.rate,
                              mission=pathlib.Path(args.mission) if args.mission else None)
        cfg = dataclasses.replace(cfg, mesh=mesh)
    except ValueError as exc:
        raise ConfigError(args.config, "flags", str(exc)) from None
    if not cfg.site and cfg.mission is None:
        raise ConfigError(args.config, "site", "no site: give --site or --mission (or site / mission in the config)")
    if not cfg.mesh.connect and cfg.mesh.zenoh_config is None:
        raise ConfigError(args.config, "mesh.connect", "no endpoint: give --connect ENDPOINT (the site gateway)")
    return cfg
