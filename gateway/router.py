"""The site gateway's configuration and its Zenoh router session.

``site.toml`` (see deploy/etc/site.toml)::

    site = "bridge"

    [mesh]                      # skynet.mesh.MeshConfig; the mode is always "router"
    listen = ["tls/0.0.0.0:7447"]

    [log]
    dir = "/var/log/skynet"     # gateway.mcap goes here

    [linkmon]                   # skynet.linkmon.LinkMonitor of the gateway
    rate_hz = 2.0
    timeout_s = 1.0
    report_s = 2.0
    window_s = 10.0

    [netem]                     # optional emulation of the 4G path to the RCU
    mode = "off"                # off | relay | netns | auto (netns if available, else relay)
    delay_ms = 32.6             # one-way figures as the link report shows them
    jitter_ms = 20.2
    loss_pct = 0.5
    uplink = "127.0.0.1:7448"   # relay: where the RCU connects; netns: port on the host end
    name = "skynet4g"           # netns: namespace name
"""

from __future__ import annotations

import dataclasses
import enum
import pathlib

from skynet import config, keys
from skynet.mesh import MeshConfig, Mode

__all__ = ["GatewayConfig", "LinkmonSettings", "LogSettings", "NetemMode", "NetemSettings",
           "load", "router_config", "tcp_target"]


@dataclasses.dataclass(frozen=True, slots=True)
class LogSettings:
    dir: pathlib.Path = pathlib.Path("/var/log/skynet")


@dataclasses.dataclass(frozen=True, slots=True)
class LinkmonSettings:
    """Probe rate per link (Hz), probe timeout (s), report period (s) and
    statistics window (s)."""

    rate_hz: float = 2.0
    timeout_s: float = 1.0
    report_s: float = 2.0
    window_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ("rate_hz", "timeout_s", "report_s", "window_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


class NetemMode(enum.Enum):
    OFF = "off"
    RELAY = "relay"  # user-space delaying TCP relay (gateway/netem.DelayRelay)
    NETNS = "netns"  # network namespace + tc netem (gateway/netem.NetemLink)
    AUTO = "auto"  # netns where available, else relay


@dataclasses.dataclass(frozen=True, slots=True)
class NetemSettings:
    """Emulated 4G uplink: one-way ``delay_ms`` (mean RTT/2), ``jitter_ms``
    (its standard deviation), round-trip ``loss_pct``; ``uplink``
    ``host:port`` the RCU connects to (relay) or the port opened on the
    namespace's host address (netns); ``name`` of the namespace."""

    mode: NetemMode = NetemMode.OFF
    delay_ms: float = 32.6
    jitter_ms: float = 20.2
    loss_pct: float = 0.0
    uplink: str = "127.0.0.1:7448"
    name: str = "skynet4g"

    def __post_init__(self) -> None:
        if self.delay_ms < 0 or self.jitter_ms < 0:
            raise ValueError("delay_ms and jitter_ms must be >= 0")
        if not 0 <= self.loss_pct <= 100:
            raise ValueError(f"loss_pct {self.loss_pct} is not in [0, 100]")
        host, sep, port = self.uplink.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(f"uplink {self.uplink!r} is not 'host:port'")

    @property
    def uplink_host(self) -> str:
        return self.uplink.rpartition(":")[0]

    @property
    def uplink_port(self) -> int:
        return int(self.uplink.rpartition(":")[2])


@dataclasses.dataclass(frozen=True, slots=True)
class GatewayConfig:
    site: str
    mesh: MeshConfig = MeshConfig(mode=Mode.ROUTER, listen=("tcp/127.0.0.1:7447",))
    log: LogSettings = LogSettings()
    linkmon: LinkmonSettings = LinkmonSettings()
    netem: NetemSettings = NetemSettings()

    def __post_init__(self) -> None:
        keys.alive(self.site, "gateway", 0)  # the site must be a key chunk
        if self.mesh.mode not in (None, Mode.ROUTER):
            raise ValueError(f"mesh.mode: the gateway is a router, not {self.mesh.mode.value!r}")


def load(path: str | pathlib.Path) -> GatewayConfig:
    """``site.toml`` -> GatewayConfig; ConfigError names file and key."""
    return config.load(GatewayConfig, path)


def router_config(cfg: GatewayConfig, extra_listen: tuple[str, ...] = (), *,
                  emulation: bool = False) -> MeshConfig:
    """The MeshConfig of the router session: mode router, plus ``extra_listen``.
    ``emulation``: the extra endpoints are the emulated 4G uplink on a veth of
    this machine (netem netns), plain tcp by design; the session accepts them
    as insecure, and warns so."""
    listen = tuple(dict.fromkeys(cfg.mesh.listen + extra_listen))
    insecure = cfg.mesh.allow_insecure or (emulation and bool(extra_listen))
    return dataclasses.replace(cfg.mesh, mode=Mode.ROUTER, listen=listen, allow_insecure=insecure)


def tcp_target(listen: tuple[str, ...]) -> tuple[str, int]:
    """Where a local relay reaches the router: the first ``tcp/`` listen
    endpoint with a concrete port (a wildcard address becomes loopback)."""
    for ep in listen:
        proto, _, addr = ep.partition("/")
        if proto != "tcp":
            continue
        host, _, port = addr.rpartition(":")
        host = host.strip("[]")
        if not port.isdigit() or int(port) == 0:
            continue
        if host in ("0.0.0.0", "::", ""):
            host = "127.0.0.1"
        return host, int(port)
    raise ValueError("netem relay: the router needs a tcp/ listen endpoint with a fixed port")
