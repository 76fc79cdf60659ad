"""The pymavlink backend (ArduPilot GUIDED): :class:`MavlinkAutopilot`.

One concept per module: :mod:`.link` (connection, reconnection policy,
signing), :mod:`.telemetry` (decoding into VehicleState), :mod:`.commands`
(command/ack and param exchanges, position targets), :mod:`.autopilot`
(the flight verbs on top).
"""

from ..base import CommandRefused, CommandTimeout, LinkState, NotConnected
from .autopilot import MavlinkAutopilot, stream_policy
from .link import MavlinkLink, check_signature, default_reconnect, enable_signing, parse_url
from .telemetry import DEFAULT_RATES_HZ, TelemetryDecoder

__all__ = ["DEFAULT_RATES_HZ", "CommandRefused", "CommandTimeout", "LinkState", "MavlinkAutopilot", "MavlinkLink",
           "NotConnected", "TelemetryDecoder", "check_signature", "default_reconnect", "enable_signing",
           "parse_url", "stream_policy"]
