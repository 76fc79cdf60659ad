"""The agent's side of the autopilot: building the configured backend, the
parameters set at start, and targets given in the site's ENU frame.

The backends themselves (pymavlink ArduPilot-GUIDED, MAVSDK) live in
agent/autopilot/.
"""

from __future__ import annotations

import contextlib
import enum
import importlib
import logging

import numpy as np

from skynet import frames
from skynet.ardupilot import CopterMode
from skynet.config import ConfigError
from skynet.px4 import Px4DataLinkLossAction, Px4OffboardLossAction
from skynet.secrets import read_secret_file

from .autopilot.base import AutopilotError, AutopilotKind, NotConnected, VehicleState
from .config import AgentConfig, Backend, VehicleFailsafe
from .steps import Target

log = logging.getLogger("agent.vehicle")
#: ArduPilot's speed parameters are in cm/s
CM_PER_M = 100.0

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


#: PX4's data-link-loss (NAV_DLL_ACT) and offboard-loss (COM_OBL_RC_ACT) actions for each failsafe
#: (BRAKE: PX4 has no brake; Hold stops and holds position)
PX4_LOSS_ACTIONS: dict[VehicleFailsafe, tuple[Px4DataLinkLossAction, Px4OffboardLossAction]] = {
    VehicleFailsafe.BRAKE: (Px4DataLinkLossAction.HOLD, Px4OffboardLossAction.HOLD),
    VehicleFailsafe.LAND: (Px4DataLinkLossAction.LAND, Px4OffboardLossAction.LAND),
    VehicleFailsafe.RTL: (Px4DataLinkLossAction.RETURN, Px4OffboardLossAction.RETURN),
}


#: Each backend's module and class, loaded when configured: a drone flying pymavlink never loads
#: MAVSDK's library and server binding (and the other way round), about 10 MB of a board's memory
BACKEND_CLASS: dict[Backend, tuple[str, str]] = {
    Backend.PYMAVLINK: ("agent.autopilot.mavlink", "MavlinkAutopilot"),
    Backend.MAVSDK: ("agent.autopilot.mavsdk_backend", "MavsdkAutopilot"),
}


def backend_class(backend: Backend) -> type:
    module, name = BACKEND_CLASS[backend]
    return getattr(importlib.import_module(module), name)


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
        return backend_class(Backend.MAVSDK)(system_id=a.source_system)
    return backend_class(Backend.PYMAVLINK)(source_system=a.source_system, target_system=None, signing_key=key, peer=a.peer)


async def set_start_params(ap, cfg: AgentConfig) -> None:
    """The companion-link failsafe and GUID_TIMEOUT (PX4: their PX4 names), on a backend that can
    set parameters. Only names the vehicle has: a missing one is never answered, so each costs a timeout."""
    if not hasattr(ap, "set_param"):
        return
    if getattr(ap, "autopilot_kind", AutopilotKind.UNKNOWN) is AutopilotKind.PX4:
        await set_px4_params(ap, cfg)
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
    if a.max_speed_mps is not None:  # ArduCopter's horizontal speed for GUIDED position targets, in cm/s
        try:
            await ap.set_param("WPNAV_SPEED", round(a.max_speed_mps * CM_PER_M))
        except AutopilotError as exc:
            log.warning("ArduPilot parameter WPNAV_SPEED not set: %s", exc)


async def set_px4_params(ap, cfg: AgentConfig) -> None:
    """PX4: the data-link-loss and offboard-loss actions, the offboard-loss timeout (setpoints are
    streamed at 20 Hz) and the speed limit when configured."""
    a = cfg.autopilot
    params: list[tuple[str, float]] = []
    if a.vehicle_failsafe is not VehicleFailsafe.KEEP:
        dll, obl = PX4_LOSS_ACTIONS[a.vehicle_failsafe]
        params += [("NAV_DLL_ACT", int(dll)), ("COM_DL_LOSS_T", a.gcs_timeout_s), ("COM_OBL_RC_ACT", int(obl))]
    params.append(("COM_OF_LOSS_T", a.guided_timeout_s))
    if a.max_speed_mps is not None:
        params.append(("MPC_XY_VEL_MAX", a.max_speed_mps))
    for name, value in params:
        try:
            await ap.set_param(name, value)
        except AutopilotError as exc:
            log.warning("PX4 parameter %s=%s not set: %s", name, value, exc)


async def guided(ap) -> None:
    """Put the vehicle into GUIDED (a refusal is logged; the next tick tries again)."""
    try:
        await ap.set_mode(GUIDED_MODE)
    except AutopilotError as exc:
        log.warning("GUIDED refused: %s", exc)


def enu_of(st: VehicleState, origin: frames.Origin) -> np.ndarray:
    """The vehicle's position in the site's ENU frame (m)."""
    return frames.geodetic_point_to_enu(st.lat_deg, st.lon_deg, st.alt_amsl_m, origin)


async def send_target(ap, st: VehicleState | None, origin: frames.Origin, target: Target) -> None:
    """A GUIDED position (+ velocity, + yaw) target given in ENU; dropped without a home or a link."""
    if st is None or st.home is None:
        return
    lat, lon, alt = frames.enu_point_to_geodetic(target.pos_enu_m, origin)
    rel_alt = float(alt - st.home[2])
    vel = target.vel_enu_mps
    vel_ned = None if vel is None else tuple(float(x) for x in frames.enu_to_ned(vel))
    heading = None if target.yaw_enu_rad is None else float(frames.yaw_enu_to_heading(target.yaw_enu_rad))
    with contextlib.suppress(NotConnected):
        await ap.set_target(float(lat), float(lon), rel_alt, vel_ned, heading)
