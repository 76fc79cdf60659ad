"""The MAVSDK 4.x backend (the PX4 path): :class:`MavsdkAutopilot`.

One concept per module: :mod:`.connection` (Mavsdk instance, system,
plugins, requests in flight), :mod:`.telemetry` (samples into VehicleState),
:mod:`.camera` (capture reports and command), :mod:`.streams` (rates and
origin asked of each new link), :mod:`.errors` (MAVSDK results
as typed errors), :mod:`.autopilot` (the flight verbs on top).
"""

from .autopilot import MavsdkAutopilot
from .connection import route_mavsdk_log, to_mavsdk_url
from .errors import MavsdkCommandRefused
from .streams import DEFAULT_RATES_HZ, LinkRequests, origin_policy, rates_policy

__all__ = ["DEFAULT_RATES_HZ", "LinkRequests", "MavsdkAutopilot", "MavsdkCommandRefused", "origin_policy", "rates_policy",
           "route_mavsdk_log", "to_mavsdk_url"]
