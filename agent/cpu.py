"""Where the agent's main thread spends its CPU: per section of the flight loop, the CPU time
(``time.thread_time_ns``, this thread only, not wall time) and the number of passes.

It is measured in the flying process itself, because that is where the cost is: code that
runs in a few microseconds in a tight benchmark takes ten times as long in an agent that
wakes 50 times a second on a machine shared with other processes, its caches cold at every
wake-up. Reading the clock costs well under a microsecond, against passes of 20 µs and more.

The agent logs the table when it stops (``cpu by section: ...``) and writes it as an event
(``/uavN/agent/cpu``); bench/agent_load.py prints it per agent.
"""

from __future__ import annotations

import time

now_ns = time.thread_time_ns


class CpuSections:
    """CPU time (ns) and passes per section, and the thread's total since :meth:`start`."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = {}
        self.passes: dict[str, int] = {}
        self.start_ns = now_ns()

    def start(self) -> None:
        """Count the thread's total from now (after start-up: imports, plan, connections)."""
        self.start_ns = now_ns()

    def add(self, section: str, t0_ns: int) -> None:
        """One pass of ``section``, begun at ``t0_ns`` (:func:`now_ns`)."""
        dt = now_ns() - t0_ns
        self.ns[section] = self.ns.get(section, 0) + dt
        self.passes[section] = self.passes.get(section, 0) + 1

    def table(self) -> dict[str, dict[str, float]]:
        """{section: {"ms": total CPU, "passes": n, "us_per_pass": mean}}, costliest first, and
        "total" (the thread since :meth:`start`) and "other" (what no section counted)."""
        total = now_ns() - self.start_ns
        rows = {k: {"ms": round(v / 1e6, 1), "passes": self.passes[k],
                    "us_per_pass": round(v / 1e3 / self.passes[k], 1)}
                for k, v in sorted(self.ns.items(), key=lambda kv: -kv[1])}
        rows["other"] = {"ms": round((total - sum(self.ns.values())) / 1e6, 1), "passes": 0, "us_per_pass": 0.0}
        rows["total"] = {"ms": round(total / 1e6, 1), "passes": 0, "us_per_pass": 0.0}
        return rows

    def summary(self) -> str:
        """One line: ``total T ms; section a ms (n x b us); ...``."""
        rows = self.table()
        parts = [f"total {rows.pop('total')['ms']:.0f} ms"]
        other = rows.pop("other")
        parts += [f"{k} {r['ms']:.0f} ms ({r['passes']} x {r['us_per_pass']:.0f} us)" for k, r in rows.items()]
        parts.append(f"other {other['ms']:.0f} ms")
        return "; ".join(parts)


#: the agent process's sections (one agent per process; its tasks all run on the main thread)
SECTIONS = CpuSections()
