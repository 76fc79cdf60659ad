"""A simulated vehicle's configuration (identity, home, start-up) and the items of its outbox."""

from __future__ import annotations

import dataclasses
import enum

from skynet.ardupilot import Severity
from skynet.frames import Origin
from sitl.defaults import DEFAULT_GEOID_SEPARATION_M


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Identity and start-up behaviour (times in simulated seconds).

    ``home``: WGS84 latitude and longitude (deg) and altitude AMSL (m; ``home.alt_amsl_m``, and the
    local ENU frame is converted about this point); ``geoid_separation_m``: N, the height of the geoid
    above the WGS84 ellipsoid there (m), so ellipsoid height = AMSL + N."""

    sysid: int = 1
    home: Origin = Origin(-35.363261, 149.165230, 584.0)
    geoid_separation_m: float = DEFAULT_GEOID_SEPARATION_M
    heading_deg: float = 0.0
    ekf_delay_s: float = 5.0
    rc_mode_switch: bool = True
    rc_switch_at_s: float = 2.0
    params: tuple = ()              # (NAME, value) overrides of DEFAULT_PARAMS


class Dialect(enum.Enum):
    """Whose MAVLink the vehicle speaks: ArduCopter's (the default) or PX4's (sitl.px4_vehicle)."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


@dataclasses.dataclass(frozen=True, slots=True)
class StatusText:
    """A STATUSTEXT to send: severity and text (at most 50 characters on the wire)."""

    severity: Severity
    text: str


class Event(enum.Enum):
    """An event the MAVLink edge turns into messages (HOME_SET: GPS_GLOBAL_ORIGIN and HOME_POSITION)."""

    HOME_SET = "home_set"
