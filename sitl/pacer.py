"""The simulation pacer: advances a vehicle in simulated time at ``speedup`` times the wall clock.

Every ``TICK_WALL_S`` of wall time it runs the physics steps that are due, in slices of at most
``SLICE_STEPS`` steps, and calls ``on_slice`` after each slice so that telemetry rates, camera triggers
and events stay on time.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from sitl.vehicle import Vehicle

#: Pacer period, s of wall clock
TICK_WALL_S = 0.005
#: Physics steps per slice between two ``on_slice`` calls (8 steps = 20 ms at 400 Hz)
SLICE_STEPS = 8
#: Starved of CPU for up to this much wall time (s), the simulation catches up (a burst of steps, ~50 us
#: each): the world does not pause for one vehicle while the others' go on, which in a loopback run would
#: show up as formation error and lost separation no flight has. Beyond it (a machine that cannot keep up
#: at all) simulated time falls behind instead of piling up.
MAX_BACKLOG_WALL_S = 1.0
NS_PER_S = 1e9


class Pacer:
    """Runs ``vehicle`` against the wall clock until ``stop`` is set."""

    def __init__(self, vehicle: Vehicle, speedup: float, on_slice: Callable[[], None]):
        self.v = vehicle
        self.speedup = float(speedup)
        self.on_slice = on_slice
        self.steps_run = 0
        self._wall0_s = time.monotonic()
        self._sim0_s = vehicle.t_s

    def wall_time_ns(self, sim_t_s: float) -> int:
        """The UTC time (ns) that simulated time ``sim_t_s`` stands for: after a starved moment the steps
        run in a burst, not at their times, and this is when they were meant to happen."""
        mono_of_sim = self._wall0_s + (sim_t_s - self._sim0_s) / self.speedup
        return time.time_ns() - int((time.monotonic() - mono_of_sim) * NS_PER_S)

    def sim_now_s(self) -> float:
        """The simulated time the wall clock stands for now (ahead of the vehicle's while it catches up
        after a starved moment, by at most the backlog it catches up)."""
        ahead = self._sim0_s + (time.monotonic() - self._wall0_s) * self.speedup
        return min(max(ahead, self.v.t_s), self.v.t_s + MAX_BACKLOG_WALL_S * self.speedup)

    async def run(self, stop: asyncio.Event) -> None:
        v = self.v
        dt = v.sim.dt_s
        self._wall0_s = time.monotonic()
        self._sim0_s = v.t_s
        max_backlog_sim_s = MAX_BACKLOG_WALL_S * self.speedup
        while not stop.is_set():
            target = self._sim0_s + (time.monotonic() - self._wall0_s) * self.speedup
            if target - v.t_s > max_backlog_sim_s:
                # starved for longer than we catch up: let simulated time fall behind
                self._sim0_s = v.t_s + max_backlog_sim_s
                self._wall0_s = time.monotonic()
                target = self._sim0_s
            n = int((target - v.t_s) / dt)
            while n > 0:
                k = min(n, SLICE_STEPS)
                v.advance(k * dt)
                self.steps_run += k
                n -= k
                self.on_slice()
            await asyncio.sleep(TICK_WALL_S)
