"""Every process's configuration for one loopback run, from the mission.

Writes ``OUT/config/site.toml`` (the gateway), ``rcu.toml``,
``agent-uavN.toml`` and, with ``secure``, each role's Zenoh JSON5 file
(skynet.secure) over the site CA in ``OUT/certs`` (skynet.certs); builds
each SITL's argv and this launcher's own GCS session config. Endpoints
are Zenoh locators ``tcp/HOST:PORT`` (``tls/`` when secure).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import numpy as np

from skynet import certs
from skynet.mesh import MeshConfig, Mode
from skynet.mission import Mission
from skynet.secure import secure_config

from .cli import ARDUPILOT_SITL_PORT, ARDUPILOT_SITL_PORT_STEP
from .toml_writer import toml_text

#: Seconds an agent waits for its autopilot's first heartbeat.
AUTOPILOT_CONNECT_TIMEOUT_S = 60.0
#: Without take-off points in the mission: the vehicles stand this far apart
#: in a row east-west, this far south of the leg's start (m).
LOOPBACK_HOST = "127.0.0.1"
ALL_INTERFACES = "0.0.0.0"


def takeoff_positions(mission: Mission, n: int) -> np.ndarray:
    """(n, 3) site ENU m: the mission's take-off points (given, or its default row; the planner
    uses the same ones, so each simulated vehicle starts where its plan does)."""
    return mission.takeoff[:n]


#: --camera: the autopilot's camera, or the agents' own (simulated) companion camera
AUTOPILOT_CAMERA, COMPANION = "autopilot", "companion"

#: Where --autopilot external looks by default: ArduPilot SITL instance I's TCP port
DEFAULT_AUTOPILOT_URL = f"tcp:{LOOPBACK_HOST}:{{port}}"


def external_autopilot_url(uid: int, template: str = DEFAULT_AUTOPILOT_URL, port_base: int = ARDUPILOT_SITL_PORT,
                           port_step: int = ARDUPILOT_SITL_PORT_STEP) -> str:
    """Where UAV ``uid``'s autopilot (instance I = uid - 1) is: ``template`` with {port} = port_base +
    port_step * I and {i} = I (default: where ArduPilot SITL instance I listens)."""
    i = uid - 1
    try:
        return template.format(port=port_base + port_step * i, i=i)
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(f"--autopilot-url {template!r}: only {{port}} and {{i}} may be replaced ({exc})") from None


def camera_choice(args) -> str:
    """Who takes the photos (``--camera``): the autopilot's camera by default with the built-in SITL,
    a simulated companion camera on each agent by default with ``--autopilot external``."""
    chosen = getattr(args, "camera", None)
    if chosen:
        return chosen
    return COMPANION if getattr(args, "autopilot", "builtin") == "external" else AUTOPILOT_CAMERA


def merge_tables(cfg: dict[str, Any], extra: dict[str, Any] | None) -> dict[str, Any]:
    """``extra``'s tables merged key by key into ``cfg``'s (other values replaced); ``cfg``."""
    for sec, vals in (extra or {}).items():
        if isinstance(vals, dict):
            cfg.setdefault(sec, {}).update(vals)
        else:
            cfg[sec] = vals
    return cfg


@dataclasses.dataclass
class RunConfigs:
    """The configs of one run. ``endpoints`` {uid: (listen host, connect
    host)} for an agent in another network namespace; ``listen_host`` of
    the others; ``full_mesh``: every agent dials every other one (default: only
    those started before it, so each pair is dialled from one side; see
    :meth:`agent_mesh`); ``agent_extra`` {uid: {section: {key: value}}}
    merged into an agent's config; ``camera`` (:func:`camera_choice`): "companion" gives each agent a
    simulated companion camera and the SITLs none."""

    out: pathlib.Path
    mission: Mission
    mission_file: pathlib.Path
    ids: list[int]
    speedup: float
    seed: int
    secure: bool = False
    endpoints: dict[int, tuple[str, str]] = dataclasses.field(default_factory=dict)
    listen_host: str = LOOPBACK_HOST
    full_mesh: bool = False
    agent_extra: dict[int, dict[str, Any]] = dataclasses.field(default_factory=dict)
    camera: str = AUTOPILOT_CAMERA

    @property
    def site(self) -> str:
        return self.mission.site.name

    @property
    def config_dir(self) -> pathlib.Path:
        return self.out / "config"

    def endpoint(self, host: str, port: int) -> str:
        return f"{'tls' if self.secure else 'tcp'}/{host}:{port}"

    @property
    def emulated_network(self) -> bool:
        """Some node sits in another network namespace of this machine (a fault
        test's partition): its plain tcp/ endpoints are off loopback by design."""
        return bool(self.endpoints) or self.listen_host != LOOPBACK_HOST

    def zenoh(self, role: str, mode: str, listen: list[str], connect: list[str]) -> dict[str, Any]:
        """The [mesh] table entries of a secure role (its JSON5 file); on an
        emulated network without TLS, the explicit acceptance of plain
        endpoints (each process then warns that it is reachable unauthenticated)."""
        if not self.secure:
            return {"allow_insecure": True} if self.emulated_network else {}
        path = secure_config(role, self.out / "certs", mode, listen, connect, self.site, self.config_dir,
                             uavs=max(self.ids))
        return {"zenoh_config": str(path)}

    def create_certs(self) -> None:
        """The site CA and every role's certificate in OUT/certs, the CA key in
        OUT/certs-ca-private (replacing a previous run's)."""
        certs.create_site(self.out / "certs", self.site, max(self.ids), overwrite=True)

    def write_site(self, gw_ep: str, gw_port: int, emulate_4g: bool, uplink_port: int) -> tuple[pathlib.Path, str]:
        """The gateway's config (a router listening on ``gw_ep``, port
        ``gw_port``); with ``emulate_4g`` the uplink port ``uplink_port`` the
        RCU reaches it through. The file and the RCU's endpoint."""
        mesh_gw = {"listen": [gw_ep], **self.zenoh("gateway", "router", [gw_ep], [])}
        site_cfg: dict[str, Any] = {"site": self.site, "mesh": mesh_gw, "log": {"dir": str(self.out / "logs")}}
        rcu_ep = self.endpoint(LOOPBACK_HOST, gw_port)
        if emulate_4g:
            site_cfg["netem"] = {"mode": "auto", "uplink": f"{LOOPBACK_HOST}:{uplink_port}"}
            rcu_ep = f"tcp/{LOOPBACK_HOST}:{uplink_port}"
        path = self.config_dir / "site.toml"
        path.write_text(toml_text(site_cfg))
        return path, rcu_ep

    def write_cloud_router(self, listen_ep: str, site_ep: str) -> pathlib.Path:
        """A second Zenoh router (``skynet gateway``), as a cloud router in front of the RCU: it
        listens on ``listen_ep`` and dials the site's gateway at ``site_ep``, so the two routers
        federate; its log goes to OUT/logs/cloud (its own gateway.mcap). Plain mesh only."""
        path = self.config_dir / "cloud-router.toml"
        path.write_text(toml_text({"site": self.site, "mesh": {"listen": [listen_ep], "connect": [site_ep]},
                                   "log": {"dir": str(self.out / "logs" / "cloud")}}))
        return path

    def write_rcu(self, rcu_ep: str) -> pathlib.Path:
        """The RCU's config: a Zenoh client of ``rcu_ep``, its store in OUT/rcu."""
        path = self.config_dir / "rcu.toml"
        path.write_text(toml_text({
            "site": self.site, "mission": self.mission.id, "mission_file": str(self.mission_file),
            "store": str(self.out / "rcu"), "log_dir": str(self.out / "logs"),
            "mesh": {"mode": "client", "connect": [rcu_ep], **self.zenoh("rcu", "client", [], [rcu_ep])}}))
        return path

    def sitl_argv(self, uid: int, port: int, home_lat_lon_alt: tuple[float, float, float],
                  flavour: str = "ardupilot") -> list[str]:
        """``skynet sitl`` for UAV ``uid``: MAVLink on ``port`` (px4: UDP toward the companion's
        ``port``, from any local port), at its home (deg, deg, m AMSL), its camera and truth log in
        the run directory; its GNSS reports the mission's geoid separation where the mission gives one."""
        lat, lon, alt = home_lat_lon_alt
        link = (["--autopilot", "px4", "--companion-port", str(port), "--udp-local-port", "0"] if flavour == "px4"
                else ["--port", str(port)])
        argv = ["sitl", "-I", str(uid - 1), *link, "--speedup", str(self.speedup),
                f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", str(self.seed + uid),
                "--truth-log", str(self.out / "logs" / f"sitl-uav{uid}.mcap")]
        if self.camera == AUTOPILOT_CAMERA:
            argv += ["--camera-mission", str(self.mission_file), "--world-seed", str(self.seed),
                     "--camera-dir", str(self.out / "photos" / f"uav{uid}")]
        if self.mission.site.geoid_separation_m is not None:
            argv += ["--geoid-separation-m", f"{self.mission.site.geoid_separation_m:g}"]
        return argv

    def agent_mesh(self, k: int, agent_ports: list[int], gw_port: int) -> tuple[list[str], list[str], str]:
        """The ``k``-th agent's listen and connect endpoints, and where this
        host reaches it: it dials the gateway and the agents started before
        it (with ``full_mesh`` every other one), each at its own listen
        address if it has one (another namespace).

        One dialler per pair: when both sides dial, a peer whose lease
        expired on one side only (an agent frozen longer than lease_ms) can
        have the other's reconnect merged into its stale transport, and the
        two then never hear each other again (eclipse-zenoh/zenoh#2806; seen
        here in 4 of 10 loaded freezes). Dialled from one side, every freeze
        and partition came back within the lease (tests/test_mesh_recovery.py,
        the fault suite's partition)."""
        uid = self.ids[k]
        listen_host, connect_host = self.endpoints.get(uid, (self.listen_host, LOOPBACK_HOST))
        others = [self.endpoint(self.endpoints.get(self.ids[j], (connect_host,))[0], p)
                  for j, p in enumerate(agent_ports) if j < k or (self.full_mesh and j > k)]
        listen = [self.endpoint(listen_host, agent_ports[k])]
        reach = self.endpoint(LOOPBACK_HOST if listen_host == ALL_INTERFACES else listen_host, agent_ports[k])
        return listen, [self.endpoint(connect_host, gw_port), *others], reach

    def write_agent(self, uid: int, autopilot_url: str, listen: list[str], connect: list[str],
                    backend: str | None = None) -> pathlib.Path:
        """``agent-uavN.toml``: its autopilot (and backend, when given), mesh, photo queue and log;
        ``agent_extra`` merged in."""
        autopilot: dict[str, Any] = {"url": autopilot_url, "connect_timeout_s": AUTOPILOT_CONNECT_TIMEOUT_S}
        if backend is not None:
            autopilot["backend"] = backend
        cfg = {"uav_id": uid, "site": self.site, "mission": self.mission.id, "members": self.ids,
               "autopilot": autopilot,
               "mesh": {"mode": "peer", "listen": listen, "connect": connect,
                        **self.zenoh(f"uav{uid}", "peer", listen, connect)},
               "photos": {"queue_dir": str(self.out / "queue" / f"uav{uid}")},
               "log": {"dir": str(self.out / "logs")},
               "flight": {"time_scale": self.speedup}}
        if self.camera == COMPANION:
            # the world of the SITL camera's arguments: the mission's site, the run's world seed
            cfg["camera"] = {"backend": COMPANION, "source": "simulated", "mission_file": str(self.mission_file),
                             "world_seed": self.seed}
        merge_tables(cfg, self.agent_extra.get(uid))
        path = self.config_dir / f"agent-uav{uid}.toml"
        path.write_text(toml_text(cfg))
        return path

    def gcs_mesh(self, gw_port: int, agent_eps: list[str], direct: bool) -> MeshConfig:
        """This launcher's session: a client of the gateway; with ``direct``
        a peer dialling every agent too (it sees them while the gateway is
        down; plain mesh only)."""
        gcs_ep = self.endpoint(LOOPBACK_HOST, gw_port)
        gcs_file = self.zenoh("gcs", "client", [], [gcs_ep]).get("zenoh_config")
        insecure = not self.secure and self.emulated_network
        if direct:
            return MeshConfig(mode=Mode.PEER, connect=(gcs_ep, *agent_eps), allow_insecure=insecure)
        return MeshConfig(mode=Mode.CLIENT, connect=(gcs_ep,),
                          zenoh_config=pathlib.Path(gcs_file) if gcs_file else None, allow_insecure=insecure)
