"""The simulation pacer: advances a vehicle in simulated time at ``speedup`` times the wall clock.

It runs the physics steps that are due in slices of at most ``SLICE_STEPS`` steps and calls
``on_slice`` after each slice, then sleeps until the next slice is due, or until the simulated time
``on_slice`` returned (the next telemetry message, camera capture or truth sample it has due), if
that comes first. So a vehicle wakes 50 times a second of simulated time (SLICE_STEPS at 400 Hz) plus
once per message due between two slices, not at a fixed fine tick: each wake costs an event-loop
turn, a timer and the slice's bookkeeping, which at 200 wakes a second was a fifth of a vehicle's CPU.
Messages still go out at their due times (to the wake), stamped with the state they carry.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from sitl.vehicle import Vehicle

#: Longest sleep, s of wall clock: a stop, or a slow speed-up, is seen at least this often
TICK_WALL_S = 0.05
#: Shortest sleep, s of wall clock (a wake due now still yields to the links' I/O)
MIN_SLEEP_WALL_S = 0.0005
#: Physics steps per slice between two ``on_slice`` calls (8 steps = 20 ms at 400 Hz)
SLICE_STEPS = 8
#: Starved of CPU for up to this much wall time (s), the simulation catches up (a burst of steps, ~50 us
#: each): the world does not pause for one vehicle while the others' go on, which in a loopback run would
#: show up as formation error and lost separation no flight has. Beyond it (a machine that cannot keep up
#: at all) simulated time falls behind instead of piling up.
MAX_BACKLOG_WALL_S = 1.0
NS_PER_S = 1e9


class Pacer:
    """Runs ``vehicle`` against the wall clock until ``stop`` is set. ``on_slice()`` may return the
    simulated time (s) of the next thing it has due, or None."""

    def __init__(self, vehicle: Vehicle, speedup: float, on_slice: Callable[[], float | None]):
        self.v = vehicle
        self.speedup = float(speedup)
        self.on_slice = on_slice
        self.steps_run = 0
        self._wall0_s = time.monotonic()
        self._sim0_s = vehicle.t_s
        self._wanted_s: float | None = None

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
            # +1e-6: a wake timed for a step boundary runs that step despite float rounding
            n = int((target - v.t_s) / dt + 1e-6)
            while n > 0:
                k = min(n, SLICE_STEPS)
                v.advance(k * dt)
                self.steps_run += k
                n -= k
                self._wanted_s = self.on_slice()
            wake_sim = v.t_s + SLICE_STEPS * dt
            wanted = self._wanted_s
            if wanted is not None and v.t_s < wanted < wake_sim:
                wake_sim = wanted
            wake_wall = self._wall0_s + (wake_sim - self._sim0_s) / self.speedup
            delay = wake_wall - time.monotonic()
            await asyncio.sleep(min(max(delay, MIN_SLEEP_WALL_S), TICK_WALL_S))
