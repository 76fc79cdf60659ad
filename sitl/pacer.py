"""The simulation pacer: advances a vehicle in simulated time at ``speedup`` times the wall clock.

It wakes when ``on_slice`` has something due (it returns the simulated time of the next telemetry
message, camera capture or truth sample), and at least every ``SLICE_STEPS`` physics steps; at a wake
it runs the physics steps due (each 400 Hz step on its own, the control loops at their rates) and then
``on_slice``. The streams and the truth log are due on grids of simulated time (a 25 Hz message at
multiples of 40 ms, a 20 Hz one at multiples of 50 ms), so their due times coincide and a flying vehicle
wakes ~40 times a second, not once per message: each wake costs an event-loop turn, a timer and the
slice's bookkeeping, and the steps after a sleep run slower than in a tight loop (cold caches).

A burst of steps (catching up after a moment starved of CPU) is cut at each due time, so every message
and truth sample in it is still stamped with the state of its own moment.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable

from sitl.vehicle import Vehicle

#: Longest sleep, s of wall clock: a stop, or a slow speed-up, is seen at least this often
TICK_WALL_S = 0.05
#: Shortest sleep, s of wall clock (a wake due now still yields to the links' I/O)
MIN_SLEEP_WALL_S = 0.0005
#: Most physics steps between two ``on_slice`` calls (20 steps = 50 ms at 400 Hz): what ``on_slice``
#: drains without a due time (STATUSTEXT, mission-protocol timeouts) waits at most this long
SLICE_STEPS = 20
#: Steps past the next due time still run before its ``on_slice`` (a wake is up to a millisecond late:
#: the event loop's timers are whole milliseconds), rather than a second ``on_slice`` for them
LATE_STEPS = 2
#: A wake up to this much wall time (s) before the time it was set for runs the steps up to that time: the
#: timers of uvloop (libuv) are whole milliseconds and fire up to one early, and a wake one step short
#: of its due time would take a second wake a step later
TIMER_SLACK_WALL_S = 0.001
#: Starved of CPU for up to this much wall time (s), the simulation catches up (a burst of steps, ~50 us
#: each): the world does not pause for one vehicle while the others' go on, which in a loopback run would
#: show up as formation error and lost separation no flight has. Beyond it (a machine that cannot keep up
#: at all) simulated time falls behind instead of piling up.
MAX_BACKLOG_WALL_S = 1.0
NS_PER_S = 1e9


#: Slack on "is this time on the grid yet", s of simulated time (float rounding of the step sums)
GRID_EPSILON_S = 1e-9


def next_on_grid(period_s: float, now_s: float) -> float:
    """The first multiple of ``period_s`` after ``now_s`` (s of simulated time since boot): the streams
    and the truth log fall due on these grids, so that their due times coincide and one wake serves
    them; slots missed (a starved moment) are skipped instead of sent in a burst."""
    return (math.floor((now_s + GRID_EPSILON_S) / period_s) + 1) * period_s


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
        slack_sim_s = TIMER_SLACK_WALL_S * self.speedup
        wake_sim: float | None = None
        while not stop.is_set():
            target = self._sim0_s + (time.monotonic() - self._wall0_s) * self.speedup
            if target - v.t_s > max_backlog_sim_s:
                # starved for longer than we catch up: let simulated time fall behind
                self._sim0_s = v.t_s + max_backlog_sim_s
                self._wall0_s = time.monotonic()
                target = self._sim0_s
            elif wake_sim is not None and target < wake_sim <= target + slack_sim_s:
                target = wake_sim
            # +1e-6: a wake timed for a step boundary runs that step despite float rounding
            n = int((target - v.t_s) / dt + 1e-6)
            while n > 0:
                k = min(n, self._steps_to(self._wanted_s, dt))
                if n - k <= LATE_STEPS:
                    k = n
                v.advance(k * dt)
                self.steps_run += k
                n -= k
                self._wanted_s = self.on_slice()
            wake_sim = v.t_s + self._steps_to(self._wanted_s, dt) * dt
            wake_wall = self._wall0_s + (wake_sim - self._sim0_s) / self.speedup
            delay = wake_wall - time.monotonic()
            await asyncio.sleep(min(max(delay, MIN_SLEEP_WALL_S), TICK_WALL_S))

    def _steps_to(self, wanted_s: float | None, dt: float) -> int:
        """Physics steps (1..SLICE_STEPS) from now to the step at or after ``wanted_s``; SLICE_STEPS when
        nothing is due ahead (None, or a time ``on_slice`` has passed without acting on it, such as a
        capture pending on a vehicle without a camera)."""
        if wanted_s is None or wanted_s <= self.v.t_s:
            return SLICE_STEPS
        # -1e-6: a due time on a step boundary is reached at that step despite float rounding
        return max(1, min(SLICE_STEPS, math.ceil((wanted_s - self.v.t_s) / dt - 1e-6)))
