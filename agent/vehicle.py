"""The agent's side of the autopilot: building the configured backend, the
parameters set at start, and targets given in the site's ENU frame.

The backends themselves (pymavlink ArduPilot-GUIDED, MAVSDK) live in
agent/autopilot/.
"""

from __future__ import annotations

import contextlib
import enum
import logging

import numpy as np

from skynet import frames
from skynet.ardupilot import CopterMode
from skynet.config import ConfigError
from skynet.secrets import read_secret_file

from .autopilot.base import AutopilotError, NotConnected, VehicleState
from .autopilot.mavlink import MavlinkAutopilot
from .autopilot.mavsdk_backend import MavsdkAutopilot
from .config import AgentConfig, Backend, VehicleFailsafe
from .steps import Target

log = logging.getLogger("agent.vehicle")

GUIDED_MODE = CopterMode.GUIDED.name
SIGNING_KEY_BYTES = 32  # MAVLink 2 signing secret key length


class FsGcsEnable(enum.IntEnum):
    """ArduCopter FS_GCS_ENABLE: what the vehicle does when its ground station
    (here: the agent) falls silent for FS_GCS_TIMEOUT
    (https://ardupilot.org/copter/docs/parameters.html#fs-gcs-enable)."""

    DISABLED = 0
    RTL = 1
    LAND = 5
    BRAKE_OR_LAND = 7


FS_GCS_OF: dict[VehicleFailsafe, FsGcsEnable] = {
    VehicleFailsafe.BRAKE: FsGcsEnable.BRAKE_OR_LAND,
    VehicleFailsafe.LAND: FsGcsEnable.LAND,
    VehicleFailsafe.RTL: FsGcsEnable.RTL,
}


def make_autopilot(cfg: AgentConfig):
    """The configured autopilot backend (not yet connected)."""
    a = cfg.autopilot
    key = None if a.signing_key_file is None else read_secret_file(a.signing_key_file, size=SIGNING_KEY_BYTES)
    if a.backend is Backend.MAVSDK:
        if key is not None:
            # MAVSDK 4.1's Python binding exposes no MAVLink 2 signing: never fly unsigned by surprise
            raise ConfigError(None, "autopilot.signing_key_file",
                              "backend 'mavsdk' cannot sign MAVLink (MAVSDK 4.1's Python API has no signing); "
                              "use backend 'pymavlink' or remove the key")
        if a.peer is not None:
            raise ConfigError(None, "autopilot.peer", "backend 'mavsdk' cannot pin a UDP peer; use 'pymavlink'")
        return MavsdkAutopilot(system_id=a.source_system)
    return MavlinkAutopilot(source_system=a.source_system, target_system=None, signing_key=key, peer=a.peer)


async def set_start_params(ap, cfg: AgentConfig) -> None:
    """The companion-link failsafe and GUID_TIMEOUT, on a backend that can set parameters."""
    if not hasattr(ap, "set_param"):
        return
    a = cfg.autopilot
    if a.vehicle_failsafe is not VehicleFailsafe.KEEP:
        with contextlib.suppress(AutopilotError):
            await ap.set_param("FS_GCS_ENABLE", int(FS_GCS_OF[a.vehicle_failsafe]))
            await ap.set_param("FS_GCS_TIMEOUT", a.gcs_timeout_s)
    # a velocity target outlives a dead agent by GUID_TIMEOUT: at 3 m/s the
    # default 3 s is 9 m of coasting; we stream targets at 20 Hz
    with contextlib.suppress(AutopilotError):
        await ap.set_param("GUID_TIMEOUT", a.guided_timeout_s)


async def guided(ap) -> None:
    """Put the vehicle into GUIDED (a refusal is logged; the next tick tries again)."""
    try:
        await ap.set_mode(GUIDED_MODE)
    except AutopilotError as exc:
        log.warning("GUIDED refused: %s", exc)


def enu_of(st: VehicleState, origin: frames.Origin) -> np.ndarray:
    """The vehicle's position in the site's ENU frame (m)."""
    return frames.geodetic_to_enu(st.lat_deg, st.lon_deg, st.alt_amsl_m, origin)


async def send_target(ap, st: VehicleState | None, origin: frames.Origin, target: Target) -> None:
    """A GUIDED position (+ velocity, + yaw) target given in ENU; dropped without a home or a link."""
    if st is None or st.home is None:
        return
    lat, lon, alt = frames.enu_to_geodetic(target.pos_enu_m, origin)
    rel_alt = float(alt - st.home[2])
    vel = target.vel_enu_mps
    vel_ned = None if vel is None else tuple(float(x) for x in frames.enu_to_ned(vel))
    heading = None if target.yaw_enu_rad is None else float(frames.yaw_enu_to_heading(target.yaw_enu_rad))
    with contextlib.suppress(NotConnected):
        await ap.set_target(float(lat), float(lon), rel_alt, vel_ned, heading)
