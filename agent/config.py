"""The agent's configuration (``skynet agent --config uavN.toml``).

Example (deploy/agent-uav1.toml)::

    uav_id = 1
    site = "bridge"
    mission = "bridge-ch6"

    [autopilot]
    url = "tcp:127.0.0.1:5760"
    backend = "pymavlink"          # or "mavsdk"
    # peer = "192.0.2.21:14550"    # udpin: only: answer only the vehicle's address

    [mesh]
    mode = "peer"
    listen = ["tcp/127.0.0.1:7461"]
    connect = ["tcp/127.0.0.1:7447"]

    [photos]
    queue_dir = "/var/lib/skynet/uav1/photos"
    budget_bytes = 2_000_000_000

    [log]
    dir = "/var/log/skynet"

    [camera]                       # the autopilot's camera (default), or one on this board
    backend = "companion"          # "autopilot": MAV_CMD_IMAGE_START_CAPTURE -> CAMERA_IMAGE_CAPTURED
    source = "v4l2"                # or "directory" (a GoPro, a mass-storage camera) or "simulated"
    device = "/dev/video0"
    mount_pitch_deg = -10.0        # gimbal pitch, 0 = horizontal (see CameraConfig)

    [failsafe]
    neighbour_lost = "hold"        # after hold_timeout_s: "continue" or "land"
    ...

    [site_limits]                  # what a plan from the RCU may be (skynet.plan.SiteLimits)
    origin = [-33.87601, 151.191182, 3.0]   # the site's ENU origin: lat deg, lon deg, alt m AMSL
    max_origin_offset_m = 50.0     # a plan whose origin lies farther from it (m, 3D) is refused
    bounds_min_enu_m = [0.0, 0.0, 0.0]      # the box (ENU m about origin) that the plan's site
    bounds_max_enu_m = [101.0, 141.0, 20.0] # bounds and every planned position must stay inside

Every plan (fetched from ``plan/{mission}`` or read from ``plan_file``) is
checked before the agent flies it (skynet.plan.Plan.validate): schema,
finite numbers, increasing timestamps, this uav's trajectory present, and
``[site_limits]``. A refused plan ends ``skynet agent`` with exit code 2 and
the refused field on stderr (no retry: the same RCU would serve it again).
Without ``[site_limits]`` the origin and bounds are not checked (logged at
start).
"""

from __future__ import annotations

import dataclasses
import enum
import pathlib

from skynet import config
from skynet.mesh import MeshConfig
from skynet.plan import SiteLimits

from .keeper import KeeperParams


class Backend(enum.Enum):
    PYMAVLINK = "pymavlink"
    MAVSDK = "mavsdk"


class AfterHold(enum.Enum):
    """What members do once a lost neighbour has not come back in time."""

    CONTINUE = "continue"  # refit the formation with the members left and fly on
    LAND = "land"
    HOLD = "hold"          # keep holding


class OnStop(enum.Enum):
    """What SIGTERM does to an airborne vehicle before the agent exits."""

    HOLD = "hold"
    LAND = "land"


class VehicleFailsafe(enum.Enum):
    """The autopilot's own companion-link failsafe set at start: ArduPilot FS_GCS_ENABLE
    (agent.vehicle.FsGcsEnable), PX4 NAV_DLL_ACT and COM_OBL_RC_ACT (agent.vehicle.PX4_LOSS_ACTIONS)."""

    KEEP = "keep"      # leave the vehicle's parameter alone
    BRAKE = "brake"    # FS_GCS_ENABLE 7: brake, or land if brake is not possible
    LAND = "land"      # FS_GCS_ENABLE 5
    RTL = "rtl"        # FS_GCS_ENABLE 1


@dataclasses.dataclass(frozen=True, slots=True)
class AutopilotConfig:
    url: str = "tcp:127.0.0.1:5760"
    backend: Backend = Backend.PYMAVLINK
    connect_timeout_s: float = 30.0
    ready_timeout_s: float = 180.0
    arm_timeout_s: float = 90.0
    source_system: int = 255
    target_rate_hz: float = 20.0
    #: a control tick may run early, in the wake-up of a telemetry sample (agent/ticks.EARLY_TICK_FRACTION)
    tick_with_telemetry: bool = True
    signing_key_file: pathlib.Path | None = None
    vehicle_failsafe: VehicleFailsafe = VehicleFailsafe.BRAKE
    gcs_timeout_s: float = 5.0
    guided_timeout_s: float = 1.0   # GUID_TIMEOUT (PX4: COM_OF_LOSS_T) set at start: how long a target outlives us
    #: the vehicle's horizontal speed limit set at start (m/s): ArduPilot WPNAV_SPEED (default
    #: 10 m/s on ArduCopter 4.6), PX4 MPC_XY_VEL_MAX; unset leaves the vehicle's
    max_speed_mps: float | None = None
    #: udpin: only: the vehicle's "HOST:PORT"; we answer only it and drop datagrams from elsewhere.
    #: Unset: the peer is the source of the latest authentic (parsed, signed if signing is on)
    #: packet of the vehicle, so pin it when the link is not signed.
    peer: str | None = None

    def __post_init__(self) -> None:
        if not 5.0 <= self.target_rate_hz <= 50.0:
            raise ValueError("autopilot.target_rate_hz must be within 5..50 Hz (GUIDED needs a stream)")
        if self.max_speed_mps is not None and not 0.5 <= self.max_speed_mps <= 20.0:
            raise ValueError(f"autopilot.max_speed_mps {self.max_speed_mps} must be within 0.5..20 m/s")
        if self.peer is not None:
            if not self.url.startswith("udpin:"):
                raise ValueError(f"autopilot.peer is for udpin: links only (url is {self.url!r})")
            host, sep, port = self.peer.rpartition(":")
            if not (sep and host and port.isdigit() and 0 < int(port) < 65536):
                raise ValueError(f"autopilot.peer {self.peer!r}: expected HOST:PORT")


@dataclasses.dataclass(frozen=True, slots=True)
class PhotoConfig:
    queue_dir: pathlib.Path = pathlib.Path("photos")
    budget_bytes: int = 1_000_000_000
    send_timeout_s: float = 30.0
    capture: bool = True


class CameraBackend(enum.Enum):
    """Who takes the photos: the autopilot's camera (MAV_CMD_IMAGE_START_CAPTURE ->
    CAMERA_IMAGE_CAPTURED) or a camera on the agent's own board, geotagged from its telemetry."""

    AUTOPILOT = "autopilot"
    COMPANION = "companion"


class CameraSource(enum.Enum):
    """Where a companion camera's frames come from (agent/camera_sources.py)."""

    V4L2 = "v4l2"              # /dev/videoN, MJPEG, through linuxpy (pip install 'skynet[camera]')
    DIRECTORY = "directory"    # JPEG files a camera writes (GoPro over Wi-Fi, USB mass storage)
    SIMULATED = "simulated"    # the mission's synthetic site rendered from the reported pose ([sim])


@dataclasses.dataclass(frozen=True, slots=True)
class CameraConfig:
    """``[camera]``. With ``backend = "companion"`` the agent captures a frame itself at each of the
    plan's triggers and geotags it from its own telemetry (position, attitude) and the mount below.

    ``device`` (v4l2) and ``width`` x ``height`` (px: v4l2's stream format, the simulated render);
    ``directory`` (directory source: where the camera's JPEGs appear) and ``timeout_s`` (how long a
    trigger waits for its frame before it is given up with a warning); ``mission_file`` and
    ``world_seed`` (simulated: the site and its defects, as the loopback's ground truth). Lens: the
    mission file's ``[camera]`` when given, else ``focal_length_mm`` and ``sensor_size_mm`` (a GoPro
    Hero 4 by default); the intrinsics are scaled to each frame's size. Mount: ``mount_pitch_deg``
    (optical axis above the horizon, negative down), ``mount_yaw_deg`` (right of the heading),
    ``mount_offset_m`` (forward, left, up from the vehicle's centre), ``stabilised`` (a gimbal: roll
    and pitch taken out; false: fixed to the frame), ``pitch_from_plan`` (the gimbal is pointed at each
    trigger's planned pitch instead of ``mount_pitch_deg``)."""

    backend: CameraBackend = CameraBackend.AUTOPILOT
    source: CameraSource = CameraSource.V4L2
    device: str = "/dev/video0"
    width: int = 640
    height: int = 480
    directory: pathlib.Path | None = None
    timeout_s: float = 10.0
    mission_file: pathlib.Path | None = None
    world_seed: int = 1
    focal_length_mm: float = 2.92
    sensor_size_mm: tuple[float, float] = (6.17, 4.55)
    mount_pitch_deg: float = 0.0
    mount_yaw_deg: float = 0.0
    mount_offset_m: tuple[float, float, float] = (0.05, 0.0, -0.1)
    stabilised: bool = True
    pitch_from_plan: bool = False
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        if self.backend is not CameraBackend.COMPANION:
            return
        if self.source is CameraSource.DIRECTORY and self.directory is None:
            raise ValueError("camera.directory is required with camera.source = 'directory'")
        if self.source is CameraSource.SIMULATED and self.mission_file is None:
            raise ValueError("camera.mission_file is required with camera.source = 'simulated' "
                             "(the mission whose synthetic site is rendered)")
        if not 0.0 < self.timeout_s <= 600.0:
            raise ValueError(f"camera.timeout_s {self.timeout_s} must be within (0, 600] s")
        if min(self.width, self.height) < 8:
            raise ValueError(f"camera.width x height {self.width}x{self.height}: at least 8 px a side")
        if not -90.0 <= self.mount_pitch_deg <= 90.0:
            raise ValueError(f"camera.mount_pitch_deg {self.mount_pitch_deg} must be within -90..90")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"camera.jpeg_quality {self.jpeg_quality} must be within 1..100")


@dataclasses.dataclass(frozen=True, slots=True)
class LogConfig:
    dir: pathlib.Path = pathlib.Path("logs")
    level: str = "info"


@dataclasses.dataclass(frozen=True, slots=True)
class FailsafeConfig:
    stale_s: float = 1.0             # a neighbour's state older than this counts as lost
    hold_timeout_s: float = 20.0     # how long to hold for a lost neighbour
    after_hold: AfterHold = AfterHold.CONTINUE
    low_battery_pct: float = 20.0    # land below this
    rcu_lost_s: float = 10.0         # report the RCU lost after this (flight goes on)
    on_stop: OnStop = OnStop.HOLD


@dataclasses.dataclass(frozen=True, slots=True)
class FlightConfig:
    takeoff_alt_m: float = 0.0       # 0: the plan's slot altitude
    transfer_speed_mps: float = 2.0
    slot_tolerance_m: float = 0.6
    state_rate_hz: float = 25.0
    status_rate_hz: float = 2.0
    autostart: bool = False          # start without a takeoff command (bench/tests)
    wait_all_at_slot: bool = True
    time_scale: float = 1.0          # plan seconds per wall second (= the SITL's --speedup)


@dataclasses.dataclass(frozen=True, slots=True)
class AgentConfig:
    uav_id: int
    site: str
    mission: str
    autopilot: AutopilotConfig = AutopilotConfig()
    mesh: MeshConfig = MeshConfig()
    photos: PhotoConfig = PhotoConfig()
    log: LogConfig = LogConfig()
    camera: CameraConfig = CameraConfig()
    failsafe: FailsafeConfig = FailsafeConfig()
    flight: FlightConfig = FlightConfig()
    keeper: KeeperParams = KeeperParams()
    members: tuple[int, ...] = ()    # the formation's uav ids; empty: taken from the plan
    plan_file: pathlib.Path | None = None  # fly this plan instead of asking the RCU
    plan_timeout_s: float = 120.0
    site_limits: SiteLimits = SiteLimits()  # what a received plan may be (see the module docstring)

    def __post_init__(self) -> None:
        if not 1 <= self.uav_id <= 255:
            raise ValueError(f"uav_id {self.uav_id} is not in 1..255")


def dial_shortfall(cfg: AgentConfig, members: tuple[int, ...]) -> str | None:
    """Why this drone's ``[mesh] connect`` is too short to reach the formation, or None.

    A drone dials the gateway and the members with a lower uav_id (deploy/README.md): peers
    hear each other only on a link one of them dials, never through the gateway, since gossip
    makes them dial routers alone (skynet/mesh/config.py GOSSIP_AUTOCONNECT). Counted, not
    matched: an endpoint does not say whose it is. A Zenoh config file may dial for itself."""
    if cfg.mesh.zenoh_config is not None and not cfg.mesh.connect:
        return None
    lower = [m for m in members if m < cfg.uav_id]
    if len(cfg.mesh.connect) >= 1 + len(lower):
        return None
    return (f"[mesh] connect names {len(cfg.mesh.connect)} endpoint(s), fewer than the gateway and the "
            f"{len(lower)} drone(s) with a lower uav_id ({', '.join(f'uav{m}' for m in lower)}): "
            f"peers hear each other only on links one of them dials, never through the gateway")


def load(path: str | pathlib.Path) -> AgentConfig:
    return config.load(AgentConfig, path)
