"""The loopback at 3, 6 and 10 drones: what each process costs and how the formation flies.

Each size is one real `skynet loopback` flight (LoopbackRun: gateway, RCU, N `skynet sitl`, N agents,
every one its own process) of deploy/missions/viaduct-10.toml with its first N members: the 2 x 5
grid, its single file through the viaduct's 3.6 m passage, photos of the passage's faces. Per size:

* CPU per agent and per SITL: each child's user + system time (/proc/PID/stat) from the take-off
  command to the end of the formation flight, over that wall time (% of one core);
* mesh state latency p50 / p99 (ms): each agent's receipt of the others' UavState against the stamp
  (the run's MCAPs), beside a UDP ping-pong floor measured on the same machine during the flight
  (bench/mesh_latency.py's), and its ratio to that floor;
* stalls: the agents' control ticks later than their period by more than 50 ms (count, worst s);
* the shape error: the plan's shape fitted to the simulators' true positions (RMS / max, m);
* the time to reach formation: from the take-off command until every member flies FORMATION (s);
* min separation (simulation truth) against 2 r_Q, photos captured / received, completed.

    .venv/bin/python bench/scale.py [--sizes 3,6,10] [--speedup 1] [--json]

The machine is shared: the load average over the run is printed with each row.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import pathlib
import sys
import tempfile
import threading
import time

import numpy as np

from loopback.report import summarise
from loopback.run import LoopbackRun
from mesh_latency import udp_floor
from skynet.messages import Phase

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "_procs"))
import benchlib as B  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "viaduct-10.toml"
#: The UDP floor: probes per second, probe size (bytes, about a UavState) and window (s)
FLOOR_HZ, FLOOR_SIZE_B, FLOOR_S = 50.0, 200, 20.0
#: Deadlines that end a hung run (not bounds on the system): start-up to formation, and the flight
FORMATION_DEADLINE_S = 600.0
FLIGHT_DEADLINE_S = 900.0


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` (None once it is gone)."""
    try:
        return B.proc_cpu_s(pid)
    except OSError:
        return None


def cpu_table(run: LoopbackRun) -> dict[str, float]:
    return {c.name: t for c in run.children if (t := cpu_s(c.popen.pid)) is not None}


def args_for(out: pathlib.Path, n: int, speedup: float, routers: int) -> argparse.Namespace:
    return argparse.Namespace(mission=str(MISSION), uavs=n, speedup=speedup, autopilot="builtin", out=str(out),
                              json=True, timeout=FLIGHT_DEADLINE_S + FORMATION_DEADLINE_S, seed=1, no_report=True,
                              emulate_4g=False, secure=False, routers=routers)


async def fly(n: int, out: pathlib.Path, speedup: float, routers: int) -> dict:
    """One flight of ``n`` drones; the row's figures."""
    row: dict = {"uavs": n, "speedup": speedup}
    floor: dict = {}
    async with LoopbackRun(args_for(out, n, speedup, routers), out) as run:
        await run.start()
        loads = [os.getloadavg()[0]]
        t_takeoff = time.monotonic()
        cpu0 = cpu_table(run)
        await run.takeoff()
        ok = await run.wait(lambda st: len(st) == n and all(m.phase is Phase.FORMATION for m in st.values()),
                            FORMATION_DEADLINE_S, "formation")
        row["to_formation_s"] = round(time.monotonic() - t_takeoff, 1) if ok else None
        # the UDP floor, measured while the formation flies (the same machine load)
        th = threading.Thread(target=lambda: floor.update(udp_floor(FLOOR_S, FLOOR_HZ, FLOOR_SIZE_B)), daemon=True)
        th.start()
        loads.append(os.getloadavg()[0])
        done = await run.wait_done(FLIGHT_DEADLINE_S)
        t_end = time.monotonic()
        cpu1 = cpu_table(run)
        loads.append(os.getloadavg()[0])
        th.join(FLOOR_S * 3)
    wall = t_end - t_takeoff
    per = {k: (cpu1[k] - cpu0[k]) / wall for k in cpu1 if k in cpu0}
    agents = [v for k, v in per.items() if k.startswith("agent-")]
    sitls = [v for k, v in per.items() if k.startswith("sitl-")]
    s = summarise(out)
    lat = s.get("mesh_latency_ms") or {}
    fl = floor.get("one_way") or []
    floor_p50 = float(np.percentile(fl, 50)) if fl else None
    floor_p99 = float(np.percentile(fl, 99)) if fl else None
    row.update(
        completed=bool(done and s.get("completed", done)),
        cpu_agent_pct=round(100 * float(np.mean(agents)), 1) if agents else None,
        cpu_agent_max_pct=round(100 * float(np.max(agents)), 1) if agents else None,
        cpu_sitl_pct=round(100 * float(np.mean(sitls)), 1) if sitls else None,
        cpu_gateway_pct=round(100 * per.get("gateway", float("nan")), 1),
        cpu_rcu_pct=round(100 * per.get("rcu", float("nan")), 1),
        mesh_p50_ms=lat.get("p50"), mesh_p99_ms=lat.get("p99"),
        udp_floor_p50_ms=round(floor_p50, 3) if floor_p50 is not None else None,
        udp_floor_p99_ms=round(floor_p99, 3) if floor_p99 is not None else None,
        p99_over_floor=round(lat["p99"] / floor_p99, 1) if lat.get("p99") and floor_p99 else None,
        stalls=(s.get("agent_stalls") or {}).get("count"), stall_worst_s=(s.get("agent_stalls") or {}).get("worst_s"),
        shape_rms_m=s.get("formation_rms_m"), shape_max_m=s.get("formation_max_m"),
        lag_s=s.get("lag_s"), min_separation_m=s.get("min_separation_m"), r_q_m=s.get("r_q_m"),
        separation_source=s.get("separation_source"),
        photos_captured=s.get("photos_captured"), photos_received=s.get("photos_received"),
        flight_wall_s=round(wall, 1), load_avg=round(float(np.mean(loads)), 1), run_dir=str(out))
    return row


def fmt(v, spec: str = "{:.1f}") -> str:
    return "-" if v is None else spec.format(v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="3,6,10", help="formation sizes to fly, comma-separated (<= 10)")
    ap.add_argument("--speedup", type=float, default=1.0, help="simulation speed-up of every flight")
    ap.add_argument("--routers", type=int, choices=[1, 2], default=1, help="as skynet loopback --routers")
    ap.add_argument("--out", default=None, help="keep the run directories here (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="also print the rows as one JSON list")
    a = ap.parse_args()
    sizes = [int(x) for x in a.sizes.split(",")]
    base = pathlib.Path(a.out) if a.out else pathlib.Path(tempfile.mkdtemp(prefix="skynet-scale-"))
    rows = []
    for n in sizes:
        rows.append(asyncio.run(fly(n, base / f"uavs{n}", a.speedup, a.routers)))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(f"viaduct-10 loopback at --speedup {a.speedup:g}, {os.cpu_count()} cores (shared: load average shown)")
    head = (f"{'N':>3} {'done':>5} {'agent %':>8} {'sitl %':>7} {'gw %':>5} {'rcu %':>6} {'state p50/p99 ms':>17} "
            f"{'UDP p50/p99':>12} {'x floor':>8} {'stalls':>7} {'worst s':>8} {'shape rms/max m':>16} "
            f"{'to form. s':>10} {'min sep m':>9} {'photos':>8} {'load':>5}")
    print(head)
    for r in rows:
        print(f"{r['uavs']:>3} {'yes' if r['completed'] else 'NO':>5} {fmt(r['cpu_agent_pct']):>8} "
              f"{fmt(r['cpu_sitl_pct']):>7} {fmt(r['cpu_gateway_pct']):>5} {fmt(r['cpu_rcu_pct']):>6} "
              f"{fmt(r['mesh_p50_ms']) + '/' + fmt(r['mesh_p99_ms']):>17} "
              f"{fmt(r['udp_floor_p50_ms'], '{:.2f}') + '/' + fmt(r['udp_floor_p99_ms'], '{:.2f}'):>12} "
              f"{fmt(r['p99_over_floor']):>8} {fmt(r['stalls'], '{}'):>7} {fmt(r['stall_worst_s'], '{:.2f}'):>8} "
              f"{fmt(r['shape_rms_m'], '{:.2f}') + '/' + fmt(r['shape_max_m'], '{:.2f}'):>16} "
              f"{fmt(r['to_formation_s']):>10} {fmt(r['min_separation_m'], '{:.2f}'):>9} "
              f"{fmt(r['photos_received'], '{}') + '/' + fmt(r['photos_captured'], '{}'):>8} {fmt(r['load_avg']):>5}")
    if a.json:
        print(json.dumps(rows))
    return 0 if all(r["completed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
