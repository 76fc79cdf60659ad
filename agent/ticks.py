"""The control loop's clock: one tick per period of [autopilot] target_rate_hz on a fixed grid,
run early in the event loop's wake-up for a telemetry sample when one comes close enough.

On a small board each wake-up of the event loop costs more than a tick's own work, for the caches
it finds cold: a tick that runs right after a telemetry sample shares that sample's wake-up and
finds the interpreter warm. It also decides on the newest fix (its delay after the fix is the
processing time, not up to a tick period of waiting).

:class:`TickGrid` is the pure schedule; :class:`TickClock` waits on it in asyncio.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import NamedTuple

#: A tick may run up to this fraction of its period before it is due, with a telemetry sample.
#: Every sample period up to 0.8 of the tick period (25 Hz telemetry against 20 Hz ticks, or
#: faster) then puts a sample in every tick's window, and two ticks are never closer than 0.2 of
#: a period (a period + 0.8 at most apart, when a tick is early and the next is not).
EARLY_TICK_FRACTION = 0.8


class Tick(NamedTuple):
    now_s: float      # when it runs (monotonic s)
    dt_s: float       # since the tick before (s)
    late_s: float     # after its due time (s); < 0: early, with a telemetry sample
    with_sample: bool = False   # run in a telemetry sample's wake-up, not by its own timer


class TickGrid:
    """Due times ``period_s`` apart from ``start_s``. A tick run up to ``early_fraction`` of a period
    before its due time keeps the grid; one a whole period late or more (a stall) starts a new grid
    at its own time, so that no burst of ticks catches up."""

    def __init__(self, period_s: float, start_s: float, early_fraction: float = EARLY_TICK_FRACTION) -> None:
        if period_s <= 0 or not 0.0 <= early_fraction < 1.0:
            raise ValueError(f"tick period {period_s} s and early fraction {early_fraction}: need > 0 and [0, 1)")
        self.period_s = period_s
        self.early_s = early_fraction * period_s
        self.due_s = start_s + period_s
        self.last_s = start_s

    @property
    def earliest_s(self) -> float:
        """From when a telemetry sample may run the next tick."""
        return self.due_s - self.early_s

    def take(self, now_s: float, with_sample: bool = False) -> Tick:
        """Run the next tick at ``now_s``, and move to the one after it."""
        late = now_s - self.due_s
        tick = Tick(now_s, now_s - self.last_s, late, with_sample)
        self.last_s = now_s
        self.due_s = self.due_s + self.period_s if late < self.period_s else now_s + self.period_s
        return tick


def _resolve(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(None)


class TickClock:
    """Waits for each tick of a :class:`TickGrid`: at its due time, or at the first telemetry sample
    (:meth:`on_sample`) from its earliest time on (never, with ``early=False``)."""

    def __init__(self, period_s: float, *, early: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.period_s = period_s
        self.early = early
        #: the schedule, from the first wait on (the loop starts after the link and the first fix)
        self.grid: TickGrid | None = None
        self._wait: asyncio.Future | None = None
        self.with_sample = 0    # ticks run in a telemetry sample's wake-up

    def on_sample(self) -> None:
        """A telemetry sample was taken: a waiting tick in its window runs now."""
        fut = self._wait
        if fut is not None and self.early and self.clock() >= self.grid.earliest_s and not fut.done():
            fut.set_result(True)

    async def next(self) -> Tick:
        """The next tick, when it is time for it."""
        if self.grid is None:
            self.grid = TickGrid(self.period_s, self.clock(), EARLY_TICK_FRACTION if self.early else 0.0)
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        timer = loop.call_later(max(self.grid.due_s - self.clock(), 0.0), _resolve, fut)
        self._wait = fut
        try:
            with_sample = await fut is True
        finally:
            timer.cancel()
            self._wait = None
        self.with_sample += with_sample
        return self.grid.take(self.clock(), with_sample)
