"""This vehicle's telemetry: the newest autopilot state, its position in the
site's ENU frame, and the UavState published on ``skynet/{site}/uav/{id}/state``
at [flight] state_rate_hz (best effort, QoS.STATE).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from skynet import frames, keys, messages
from skynet.mcaplog import McapLog
from skynet.mesh import Mesh, QoS

from . import cpu
from .autopilot.base import VehicleState
from .drone_log import DroneLog
from .steps import OwnState
from .vehicle import enu_of

#: a state arriving this fraction of the period early is published: telemetry jitter must not halve the rate
RATE_JITTER_FRACTION = 0.8
#: UavState.battery_pct below this is "unknown"
BATTERY_UNKNOWN_PCT = -1.0


class Telemetry:
    """The newest vehicle state (``state``; None until the first) and its ENU position and velocity."""

    def __init__(self, site: str, uav_id: int, origin: frames.Origin, *, rate_hz: float,
                 progress: Callable[[], float], header: Callable[[], dict], mcap: McapLog | None = None,
                 on_sample: Callable[[], None] | None = None) -> None:
        self.site = site
        self.id = uav_id
        self.origin = origin
        self.period_s = 1.0 / rate_hz
        self.progress = progress
        self.header = header
        self.mcap = mcap
        #: called after each sample is taken (the agent's control loop may tick in the same wake-up)
        self.on_sample = on_sample
        #: this drone's fix, transforms, trail and scene in the MCAP (agent/drone_log)
        self.drone_log = DroneLog(mcap, uav_id) if mcap is not None else None
        self.state: VehicleState | None = None
        self.pos_enu_m: np.ndarray = np.full(3, np.nan)
        self.vel_enu_mps: np.ndarray = np.zeros(3)
        self._last_pub_s = 0.0           # monotonic time of the last UavState published

    def own(self) -> OwnState | None:
        """This vehicle for the flight policy (None before the first telemetry)."""
        st = self.state
        if st is None:
            return None
        return OwnState(pos_enu_m=self.pos_enu_m, t_meas_s=st.t_mono_ns / 1e9, alt_rel_m=st.alt_rel_m,
                        armed=st.armed, mode=st.mode, battery_pct=st.battery_pct, vel_enu_mps=self.vel_enu_mps)

    def attitude(self) -> tuple[float, float, float]:
        return self.state.att_rpy_rad if self.state is not None else (0.0, 0.0, 0.0)

    async def run(self, ap, mesh: Mesh) -> None:
        """Follow the autopilot's telemetry and publish UavState (runs until cancelled)."""
        key = keys.uav_state(self.site, self.id)
        pub = mesh.publisher(key, QoS.STATE)
        async for st in ap.telemetry():
            t0 = cpu.now_ns()
            self._sample(st, pub, key)
            cpu.SECTIONS.add("state", t0)
            if self.on_sample is not None:
                self.on_sample()

    def _sample(self, st: VehicleState, pub, key: str) -> None:
        """One telemetry sample: this vehicle's ENU position and velocity, and at the state
        rate its UavState, published and logged."""
        self.state = st
        if not math.isfinite(st.lat_deg):
            return
        self.pos_enu_m = enu_of(st, self.origin)
        vn, ve, vd = st.vel_ned_mps
        vel_enu = (float(ve), float(vn), -float(vd))    # frames.ned_to_enu of one vector, in scalars
        self.vel_enu_mps = np.array(vel_enu)
        now = time.monotonic()
        if now - self._last_pub_s < RATE_JITTER_FRACTION * self.period_s:
            return
        self._last_pub_s = now
        msg = messages.UavState(
            **self.header(), uav_id=self.id, pos_enu_m=tuple(self.pos_enu_m.tolist()),
            lat_deg=st.lat_deg, lon_deg=st.lon_deg, alt_amsl_m=st.alt_amsl_m,
            vel_enu_mps=vel_enu, att_rpy_rad=st.att_rpy_rad,
            mode=st.mode, armed=st.armed, battery_pct=max(st.battery_pct, BATTERY_UNKNOWN_PCT),
            battery_v=st.battery_v, progress_s=self.progress(), mono_ns=time.monotonic_ns())
        data = msg.encode()
        pub.put(data)
        if self.mcap is not None:
            self.mcap.raw(key, data, msg.t_ns)
            self.drone_log.state(msg.t_ns, self.pos_enu_m, st.att_rpy_rad, st.lat_deg, st.lon_deg,
                                 st.alt_amsl_m, st.position_ok)
