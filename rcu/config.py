"""The RCU daemon's configuration (``skynet rcu --config rcu.toml``).

Example (deploy/etc/rcu.toml)::

    site = "bridge"
    mission = "bridge-ch6"
    mission_file = "/etc/skynet/missions/bridge-ch6.toml"   # plan it at start ...
    # plan_file = "/var/lib/skynet/rcu/plan.json"          # ... or serve this plan

    store = "/var/lib/skynet/rcu"    # photos, index, plan.json: survives restarts
    log_dir = "/var/log/skynet"      # rcu.mcap (default: the store)

    [mesh]
    mode = "client"                  # over 4G to the site gateway
    connect = ["tcp/192.0.2.10:7447"]

    [detect]
    enabled = true
    queue_max = 256                  # photos waiting for detection (in memory; the rest stay pending)
"""

from __future__ import annotations

import dataclasses
import pathlib

from skynet import config
from skynet.mesh import MeshConfig, Mode


@dataclasses.dataclass(frozen=True, slots=True)
class DetectConfig:
    """Defect detection after intake: ``queue_max`` photos wait in memory
    (beyond that they stay pending in the store and are picked up later);
    ``merge_link_m`` is rcu.findings.merge's link distance (m)."""

    enabled: bool = True
    queue_max: int = 256
    merge_link_m: float = 0.12

    def __post_init__(self) -> None:
        if self.queue_max < 1:
            raise ValueError("detect.queue_max must be at least 1")


@dataclasses.dataclass(frozen=True, slots=True)
class LinkmonConfig:
    """The RCU's skynet.linkmon.LinkMonitor ("rcu"): it answers the gateway's
    probes and probes every UAV that is alive (the UAV-RCU delays of Fig. 4.10)."""

    enabled: bool = True
    rate_hz: float = 2.0
    timeout_s: float = 1.0
    report_s: float = 2.0
    window_s: float = 10.0


@dataclasses.dataclass(frozen=True, slots=True)
class RcuConfig:
    """``site`` and ``mission`` name the plan key ``skynet/{site}/plan/{mission}``.
    ``mission_file`` is planned at start (in a worker thread), unless
    ``plan_file`` gives a finished plan to serve. ``drain_timeout_s`` bounds
    the detection backlog's processing on SIGTERM (the rest stays pending in
    the store and is detected at the next start). ``store`` is the state
    directory (photos, SQLite indexes, plan.json, defects.json); ``log_dir``
    where rcu.mcap goes (default: the store)."""

    site: str
    mission: str = ""
    mission_file: pathlib.Path | None = None
    plan_file: pathlib.Path | None = None
    store: pathlib.Path = pathlib.Path("rcu-store")
    log_dir: pathlib.Path | None = None
    log_level: str = "info"
    mcap: bool = True
    log_photo_jpeg: bool = False   # log photo requests with their JPEG (big logs)
    mesh: MeshConfig = MeshConfig(mode=Mode.CLIENT, connect=("tcp/127.0.0.1:7447",))
    detect: DetectConfig = DetectConfig()
    linkmon: LinkmonConfig = LinkmonConfig()
    drain_timeout_s: float = 30.0
    plan_wait_s: float = 25.0   # a plan query waits this long for planning, then errors
    mesh_retry_s: float = 2.0   # first retry of the client session (s); doubles up to 30 s

    def __post_init__(self) -> None:
        if min(self.drain_timeout_s, self.plan_wait_s, self.mesh_retry_s) <= 0:
            raise ValueError("drain_timeout_s, plan_wait_s and mesh_retry_s must be positive")


def load(path: str | pathlib.Path) -> RcuConfig:
    """Load the config; a ``[mesh]`` table without ``mode`` (and without a
    JSON5 file) means client mode: the RCU reaches the site through its gateway."""
    cfg = config.load(RcuConfig, path)
    if cfg.mesh.mode is None and cfg.mesh.zenoh_config is None:
        cfg = dataclasses.replace(cfg, mesh=dataclasses.replace(cfg.mesh, mode=Mode.CLIENT))
    return cfg
