"""`skynet agent` with faster position/attitude telemetry, for bench/agent_load.py.

    python bench/_procs/agent_rates.py HZ agent --config uav1.toml

The agent publishes one UavState per autopilot telemetry sample (rate-capped
at flight.state_rate_hz), and its pymavlink backend asks for
GLOBAL_POSITION_INT/ATTITUDE at agent.autopilot.mavlink.DEFAULT_RATES_HZ
(25 Hz, the default state rate) by MAV_CMD_SET_MESSAGE_INTERVAL. To fly
at other telemetry rates without editing the agent, this wrapper re-sends
MAV_CMD_SET_MESSAGE_INTERVAL for those two messages at HZ after every
stream request (what such a configuration of the backend would do), then
runs the ordinary CLI. Nothing else changes; at HZ = 25 it asks for what
the backend already asked for. The state loop skips a sample that comes
less than 0.8/state_rate_hz after the last one, so 50 Hz telemetry gives
about 30 Hz state (jitter makes every other sample early); 100 Hz
telemetry gives about 50 Hz.
"""

from __future__ import annotations

import contextlib
import sys

from pymavlink.dialects.v20 import common as mavlink

from agent.autopilot import mavlink as backend

HZ = float(sys.argv.pop(1))
FAST = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE)
_orig = backend.MavlinkAutopilot._request_streams


def _request_streams(self, legacy: bool = False) -> None:
    _orig(self, legacy)
    ts, tc = self.target_system, self.target_component
    with contextlib.suppress(backend.NotConnected):
        for msg_id in FAST:
            self._send(self._mav.command_long_encode(ts, tc, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                     msg_id, 1e6 / HZ, 0, 0, 0, 0, 0))


backend.MavlinkAutopilot._request_streams = _request_streams

if __name__ == "__main__":
    from skynet.cli import main

    sys.exit(main(sys.argv[1:]))
