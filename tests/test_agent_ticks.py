"""The control loop's clock (agent/ticks): one tick per target period on a fixed grid, early in a
telemetry sample's wake-up when a sample comes within the tick's window."""

from __future__ import annotations

import asyncio
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.ticks import EARLY_TICK_FRACTION, TickClock, TickGrid

PERIOD_S = 0.05   # 20 Hz, [autopilot] target_rate_hz's default


def fly_grid(sample_period_s: float, phase_s: float, span_s: float, early: float = EARLY_TICK_FRACTION):
    """Ticks of a TickGrid over ``span_s`` with telemetry samples every ``sample_period_s`` from
    ``phase_s``: each tick runs at the first sample in its window, else at its due time."""
    grid = TickGrid(PERIOD_S, 0.0, early)
    samples = [phase_s + k * sample_period_s for k in range(int(span_s / sample_period_s) + 2)]
    ticks, i = [], 0
    while grid.due_s < span_s:
        while samples[i] < grid.earliest_s:
            i += 1
        if samples[i] <= grid.due_s:
            ticks.append(grid.take(samples[i], with_sample=True))
        else:
            ticks.append(grid.take(grid.due_s))
    return ticks


@settings(max_examples=200, deadline=None)
@given(sample_hz=st.floats(1.0, 200.0), phase=st.floats(0.0, 1.0))
def test_ticks_keep_the_target_rate_and_their_spacing_whatever_the_telemetry_rate(sample_hz, phase):
    span_s = 10.0
    ticks = fly_grid(1.0 / sample_hz, phase / sample_hz, span_s)
    # one tick per period of the grid, early or not: the target stream keeps target_rate_hz
    assert abs(len(ticks) - span_s / PERIOD_S) <= 1
    gaps = [t.dt_s for t in ticks[1:]]
    # an early tick comes at most EARLY_TICK_FRACTION of a period before its due time, and a tick
    # is never after it here (no stall): neighbours are within [1 - fraction, 1 + fraction] periods
    assert min(gaps) >= (1 - EARLY_TICK_FRACTION) * PERIOD_S - 1e-9
    assert max(gaps) <= (1 + EARLY_TICK_FRACTION) * PERIOD_S + 1e-9
    assert all(t.late_s <= 1e-9 for t in ticks)


@pytest.mark.parametrize("sample_hz", [25.0, 50.0, 100.0])
def test_telemetry_at_least_that_fast_puts_every_tick_in_a_samples_wake_up(sample_hz):
    # a sample period up to EARLY_TICK_FRACTION of the tick period (40 ms at 20 Hz) leaves a
    # sample in every tick's window
    ticks = fly_grid(1.0 / sample_hz, 0.013, 10.0)
    assert all(t.with_sample for t in ticks)


def test_slower_telemetry_leaves_the_other_ticks_to_the_timer():
    # 10 Hz telemetry against 20 Hz ticks: a sample in every other window at most
    ticks = fly_grid(0.1, 0.013, 10.0)
    shared = sum(t.with_sample for t in ticks) / len(ticks)
    assert 0.4 <= shared <= 0.6, shared


def test_a_stall_starts_a_new_grid_instead_of_a_burst():
    grid = TickGrid(PERIOD_S, 0.0)
    tick = grid.take(0.05 + 3.5 * PERIOD_S)       # the loop did not run for three and a half periods
    assert tick.late_s == pytest.approx(3.5 * PERIOD_S)
    assert grid.due_s == pytest.approx(tick.now_s + PERIOD_S)
    on_time = grid.take(grid.due_s)
    assert on_time.late_s == 0.0


async def run_clock(clock: TickClock, sample_period_s: float | None, span_s: float):
    """Ticks of ``clock`` over ``span_s`` on this event loop, with a task taking telemetry
    samples every ``sample_period_s`` (None: no telemetry)."""
    samples: list[float] = []

    async def telemetry():
        while True:
            await asyncio.sleep(sample_period_s)
            samples.append(time.monotonic())
            clock.on_sample()

    feeder = asyncio.create_task(telemetry()) if sample_period_s else None
    ticks = []
    t_end = time.monotonic() + span_s
    try:
        while time.monotonic() < t_end:
            ticks.append(await clock.next())
    finally:
        if feeder is not None:
            feeder.cancel()
    return ticks, samples


async def test_a_clock_ticks_in_the_wake_ups_of_30_hz_samples_at_20_hz():
    ticks, samples = await run_clock(TickClock(PERIOD_S), 1 / 30, 3.0)
    # 20 Hz whatever the samples: 60 ticks in 3 s (one short of it at the edge of the span)
    assert 59 <= len(ticks) <= 61, len(ticks)
    # a 33 ms sample period leaves 7 ms of spare in every 40 ms window; a loaded machine's timer
    # jitter can still push the odd sample past a window's end, so most ticks, not all
    shared = [t for t in ticks if t.with_sample]
    assert len(shared) >= 0.9 * len(ticks), (len(shared), len(ticks))
    # each such tick ran right after its sample, in the same pass of the loop: no tick period apart
    gaps = [t.now_s - max(s for s in samples if s <= t.now_s) for t in shared]
    assert max(gaps) < 0.2 * PERIOD_S, max(gaps)


async def test_without_samples_or_with_early_ticks_off_the_timer_keeps_20_hz():
    for clock, period in ((TickClock(PERIOD_S), None), (TickClock(PERIOD_S, early=False), 1 / 30)):
        ticks, _ = await run_clock(clock, period, 2.0)
        assert 39 <= len(ticks) <= 41, len(ticks)
        assert not any(t.with_sample for t in ticks)
        assert clock.with_sample == 0
