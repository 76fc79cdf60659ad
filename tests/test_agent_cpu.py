"""The agent's CPU accounting by section (agent/cpu): this thread's CPU time, not wall time."""

from __future__ import annotations

import threading
import time

from agent.cpu import CpuSections, now_ns

SPIN_NS = 30_000_000     # 30 ms of CPU: many scheduler ticks, so the thread clock cannot miss it
SLEEP_S = 0.05


def _spin(ns: int) -> None:
    t0 = now_ns()
    while now_ns() - t0 < ns:
        pass


def test_a_section_counts_the_threads_cpu_and_not_its_sleep():
    cpu = CpuSections()
    cpu.start()
    t0 = now_ns()
    _spin(SPIN_NS)
    cpu.add("busy", t0)
    for _ in range(3):
        t0 = now_ns()
        time.sleep(SLEEP_S)          # 150 ms of wall time, next to no CPU
        cpu.add("asleep", t0)
    rows = cpu.table()
    assert rows["busy"]["passes"] == 1 and rows["asleep"]["passes"] == 3
    assert rows["busy"]["ms"] >= SPIN_NS / 1e6
    # a sleeping thread uses no CPU; a few ms allow for the wake-ups on a loaded machine
    assert rows["asleep"]["ms"] < 10.0
    assert list(rows)[:2] == ["busy", "asleep"]          # costliest first
    assert rows["total"]["ms"] >= rows["busy"]["ms"] + rows["asleep"]["ms"]
    assert abs(rows["total"]["ms"] - rows["busy"]["ms"] - rows["asleep"]["ms"] - rows["other"]["ms"]) < 0.5
    line = cpu.summary()
    assert line.startswith("total ") and "busy " in line and "(1 x " in line and line.endswith(" ms")


def test_cpu_spent_in_another_thread_is_not_counted():
    cpu = CpuSections()
    t0 = now_ns()
    th = threading.Thread(target=_spin, args=(SPIN_NS,))
    th.start()
    th.join()
    cpu.add("waited", t0)
    # the 30 ms were the other thread's; this one only started and joined it
    assert cpu.table()["waited"]["ms"] < 10.0
