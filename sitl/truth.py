"""Ground truth of a simulated vehicle, to MCAP.

The loopback's safety figures (separation between UAVs, clearance to the
structure) should not depend on what the agents saw: an agent starved of CPU
for half a second publishes a stale state, and a report built from the
agents' own states then sees the formation "collide" where the vehicles
flew apart. ``skynet sitl --truth-log PATH`` writes the simulation's state
instead, on topic ``/uavN/sitl/truth`` (schema ``skynet.Event``, JSON; N the vehicle's id):

    {"t_sim_s", "pos_enu_m" (about home), "vel_enu_mps", "att_rpy_rad",
     "lat_deg", "lon_deg", "alt_m", "alt_amsl_m", "armed", "mode"}

where ``alt_amsl_m`` is the altitude above mean sea level (home AMSL + height, the datum of MAVLink's
GLOBAL_POSITION_INT.alt), and ``alt_m`` is the same AMSL value under the field name older readers use

at ``rate_hz`` of simulated time (at the multiples of its period since boot, where the 20 Hz
telemetry streams fall due too: the pacer wakes once for both), each stamped with the wall clock
(time.time_ns, the clock every process of a loopback run shares) at which
the pacer meant that simulated moment to happen: after a moment starved
of CPU the simulation catches up in a burst, and its states keep their
times; and a foxglove.LocationFix on ``/uavN/sitl/fix`` (altitude AMSL, as the agents' fixes).
Older logs have the same channels as ``/sitl/truth`` and ``/sitl/fix``.
"""

from __future__ import annotations

import pathlib
import time

from skynet.mcaplog import McapLog
from skynet.mcaptopics import uav_frame, uav_ns, uav_topic
from skynet.geodesy import EnuToGeodetic
from sitl.pacer import GRID_EPSILON_S, next_on_grid
from sitl.vehicle import Vehicle

#: The topics of vehicle N's truth: uav_topic(N, *TOPIC_PARTS).
TOPIC_PARTS = ("sitl", "truth")
FIX_TOPIC_PARTS = ("sitl", "fix")


class TruthLog:
    """Samples a :class:`sitl.vehicle.Vehicle` every 1/rate_hz s of sim time."""

    def __init__(self, path: str | pathlib.Path, uav_id: int, rate_hz: float = 20.0) -> None:
        if rate_hz <= 0:
            raise ValueError("truth log rate must be positive")
        self.period_s = 1.0 / rate_hz
        self._next_s = -1.0
        self.topic = uav_topic(uav_id, *TOPIC_PARTS)
        self.fix_topic = uav_topic(uav_id, *FIX_TOPIC_PARTS)
        self.frame = uav_frame(uav_id)
        self._to_geodetic: EnuToGeodetic | None = None
        self.log = McapLog(path, profile="skynet-sitl", recorder=f"{uav_ns(uav_id)}/sitl")

    @property
    def next_s(self) -> float:
        """The simulated time (s) of the next sample."""
        return self._next_s

    def sample(self, v: Vehicle, t_ns: int | None = None) -> None:
        """Log the vehicle's state if a period of sim time has passed since the
        last one, stamped ``t_ns`` (UTC ns; default now)."""
        # a sample due on the step it is taken at despite float rounding of the time
        if v.t_s + GRID_EPSILON_S < self._next_s:
            return
        self._next_s = next_on_grid(self.period_s, v.t_s)
        sim = v.sim
        pos = sim.pos_enu_m
        if self._to_geodetic is None:
            self._to_geodetic = EnuToGeodetic(v.home.lat_deg, v.home.lon_deg, v.home.alt_amsl_m)
        lat, lon, _ = self._to_geodetic(float(pos[0]), float(pos[1]), float(pos[2]))
        alt_amsl_m = v.home_alt_amsl_m + float(pos[2])
        t_ns = time.time_ns() if t_ns is None else int(t_ns)
        self.log.event(self.topic, {
            "t_sim_s": round(float(v.t_s), 4), "pos_enu_m": [float(x) for x in pos],
            "vel_enu_mps": [float(x) for x in sim.vel_enu_mps],
            "att_rpy_rad": [float(x) for x in sim.att_rpy_rad],
            "lat_deg": float(lat), "lon_deg": float(lon), "alt_m": alt_amsl_m, "alt_amsl_m": alt_amsl_m,
            "armed": bool(v.armed), "mode": v.mode.name}, t_ns)
        self.log.location_fix(self.fix_topic, t_ns, float(lat), float(lon), alt_amsl_m, frame_id=self.frame)

    def close(self) -> None:
        self.log.close()
