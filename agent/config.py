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
    signing_key_file: pathlib.Path | None = None
    vehicle_failsafe: VehicleFailsafe = VehicleFailsafe.BRAKE
    gcs_timeout_s: float = 5.0
    guided_timeout_s: float = 1.0   # GUID_TIMEOUT (PX4: COM_OF_LOSS_T) set at start: how long a target outlives us
    #: PX4 only: MPC_XY_VEL_MAX set at start (m/s); unset leaves the vehicle's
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


def load(path: str | pathlib.Path) -> AgentConfig:
    return config.load(AgentConfig, path)
