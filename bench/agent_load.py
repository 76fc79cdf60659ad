"""Agent load benchmark: an agent's CPU and memory flying with 3
members, against a baseline doing the same I/O, and the state latency while
4 MB photos are in flight.

    .venv/bin/python bench/agent_load.py [--hz 25] [--telemetry-hz 25] [--target-hz HZ] [--timer-ticks]
                                         [--own-core UAV] [--phantoms 0] [--backlog 120] [--bulk-uavs 1] [--window 8]
                                         [--size 12mp|demo] [--keep] [--repeat 1]

The baseline (bench/_procs/baseline_io.py) runs in the same windows: bare
zenoh-python plus pymavlink on a fourth, idle SITL, asking for the agent's
streams, parsing every packet, sending HEARTBEAT and position targets,
publishing state and status payloads and hearing every member's, with no
logic, no validation and no log. The table gives each agent's CPU as a
ratio to it. ``--phantoms N`` adds N members that only publish UavState
(from this process, at ``--hz``, uav ids after the plan's): the agents hear
3 + N members' states, as in a larger formation (their flight policy still
flies the plan's 3). After the run each agent's log gives its control
ticks' worst lateness over the whole flight and how many ran in a telemetry sample's wake-up
(``control ticks: ...``; ``--timer-ticks`` gives every tick a wake-up of its own, agent/ticks.py) and its main thread's CPU
by section of the flight loop (agent/cpu.py, ``cpu by section: ...``). Window A's
CPU is also split by thread (/proc/PID/task: the main thread, Zenoh's runtime threads
``tx-0``, ``rx-0``, ..., and Python's own threads, ``python``, the MCAP writer among them),
with each thread's context switches per second.

Real processes on loopback: `skynet gateway`, three `skynet sitl` (camera
on, demo resolution: the agents take and queue their own photos too) and
three `skynet agent` with ``flight.state_rate_hz = --hz``, flying the
bridge-ch6 plan (from a plan file) in real time. The agent sends one
UavState per autopilot telemetry sample; its backend asks for position and
attitude at 25 Hz (agent.autopilot.mavlink.DEFAULT_RATES_HZ). The agents run
through bench/_procs/agent_rates.py, which asks for them at ``--telemetry-hz``
instead (the agent itself is unchanged; at 25 Hz that is the same request);
the msg/s column shows the state rate actually reached (about 30-37 Hz with
50 Hz state and telemetry: see that file). This process is the
observer: one Zenoh peer the agents connect to directly (as they connect to
each other) and one client session through the gateway; both timestamp
every UavState in the Zenoh callback. Latency = receive time - UavState.t_ns,
the same host clock.

The bulk traffic: before the agents start, each of ``--bulk-uavs`` gets a
store-and-forward backlog of ``--backlog`` 4.5 MB Photo messages (the 12 MP
frame of bench/photo_path.py) in its on-disk queue, as after an RCU outage.
The RCU is down at first (the flight goes on, photos queue): window A,
"flying, no bulk". Then `skynet rcu` starts and the agents forward their
backlogs through the gateway while flying: window B, "flying + bulk", until
the bulk agents' queues are empty (or the formation lands). Per agent and
window: CPU % of one core (utime+stime from /proc/PID/stat over the
window), RSS (VmRSS from /proc/PID/status, mean and max of 0.5 s samples, and
the mean of its anonymous part, RssAnon: the same agent's VmRSS here read 77-88 MB
by how much of its libraries' code the page cache kept mapped, its RssAnon 38-40 MB),
state messages received per second and the latency p50/p99, for the direct
peer and the via-gateway path. The agents without a backlog are the
control within window B.

The machine is shared (2 cores) and this run puts 8 processes on it: the
numbers are noisy, and CPU contention shows in the latency tails. On a site
each agent has its drone's board to itself: ``--own-core UAV`` runs that
agent and the baseline on core 1 and every other process of the run on core
0, so that the agent's caches are not the other processes' between two of its
wake-ups (core 0 then carries the SITLs, the other agents, the gateway and
the observer).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import pathlib
import shutil
import statistics
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve()
sys.path.insert(0, str(HERE.parent / "_procs"))

import benchlib as B  # noqa: E402

sys.path.insert(0, str(B.ROOT))
from agent.autopilot.mavlink import DEFAULT_RATES_HZ  # noqa: E402

#: takeoff commands per agent before the run gives up (the machine is shared and often starved)
TAKEOFF_ATTEMPTS = 3


def load_plan():
    from skynet.plan import Plan

    p = B.CACHE / "plan-bridge-ch6.json"
    if not p.exists():
        from skynet.mission import load_mission
        from rcu.planning.pipeline import plan_mission

        B.CACHE.mkdir(parents=True, exist_ok=True)
        p.write_text(plan_mission(load_mission(B.MISSION)).to_json())
    return Plan.from_json(p.read_text()), p


def prefill(queue_dir: pathlib.Path, uav: int, n: int, jpeg: bytes, meta: dict, mission: str) -> int:
    """Write ``n`` Photo messages into an agent's PhotoQueue directory (the
    queue's own file format: ``{seq:010d}.photo``); returns bytes written."""
    queue_dir.mkdir(parents=True, exist_ok=True)
    total = 0
    for i in range(1, n + 1):
        data = B.make_photo(jpeg, meta, uav, 1_000_000 + i, mission).encode()
        (queue_dir / f"{i:010d}.photo").write_bytes(data)
        total += len(data)
    return total


async def run(a: argparse.Namespace) -> dict:
    from skynet import keys, messages
    from skynet.mesh import Mesh, MeshConfig, Mode, Policy, QoS

    plan, plan_p = load_plan()
    site, ids = plan.site, list(plan.uav_ids)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="agentload-"))
    procs: list[B.Proc] = []

    if a.own_core:
        # this thread's children (every process of the run) and its later threads (the observers'
        # Zenoh runtimes) inherit core 0; the agent --own-core names and the baseline get core 1
        os.sched_setaffinity(0, {0})

    def start(name: str, argv: list[str], own_core: bool = False) -> B.Proc:
        if own_core:
            argv = ["taskset", "-c", "1", *argv]
        p = B.Proc(name, argv, tmp / f"{name}.log")
        procs.append(p)
        return p

    from skynet import frames

    origin = frames.Origin.from_seq(plan.origin)
    jpeg, meta = B.make_jpeg(a.size, 97)
    bulk = [int(x) for x in a.bulk_uavs.split(",") if x]
    backlog_b = {u: prefill(tmp / f"queue{u}", u, a.backlog, jpeg, meta, plan.mission_id) for u in bulk}
    gw_port, obs_port, base_sitl, base_port, *ports = B.free_ports(4 + 2 * len(ids))
    sitl_ports, agent_ports = ports[:len(ids)], ports[len(ids):]
    gw = f"tcp/127.0.0.1:{gw_port}"
    out: dict = {"tmp": str(tmp), "photo_mb": len(jpeg) / 1e6, "backlog_mb": {u: b / 1e6 for u, b in backlog_b.items()}}
    try:
        (tmp / "site.toml").write_text(B.toml_text({"site": site, "mesh": {"listen": [gw]},
                                                    "log": {"dir": str(tmp / "logs")}}))
        start("gateway", B.skynet("gateway", "--config", str(tmp / "site.toml"))).wait_line("gateway ready", 300)
        for k, uid in enumerate(ids):
            lat, lon, alt = frames.enu_to_geodetic(plan.uav(uid).takeoff, origin)
            start(f"sitl{uid}", B.skynet("sitl", "-I", str(80 + k), "--port", str(sitl_ports[k]),
                                         f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", str(k),
                                         "--camera-mission", str(B.MISSION),
                                         "--camera-dir", str(tmp / f"photos{uid}"))).wait_line("sitl", 300)
        lat, lon, alt = frames.enu_to_geodetic(plan.uav(ids[0]).takeoff, origin)
        start("sitl-baseline", B.skynet("sitl", "-I", "99", "--port", str(base_sitl),
                                        f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", "99")
              ).wait_line("sitl", 300)
        agents: dict[int, B.Proc] = {}
        for k, uid in enumerate(ids):
            eps = [f"tcp/127.0.0.1:{p}" for j, p in enumerate(agent_ports) if j != k]
            cfg = {"uav_id": uid, "site": site, "mission": plan.mission_id, "members": ids,
                   "plan_file": str(plan_p),
                   "autopilot": {"url": f"tcp:127.0.0.1:{sitl_ports[k]}"},
                   "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{agent_ports[k]}"],
                            "connect": [*eps, gw, f"tcp/127.0.0.1:{obs_port}"]},
                   "photos": {"queue_dir": str(tmp / f"queue{uid}"), "budget_bytes": 4_000_000_000},
                   "log": {"dir": str(tmp / "logs")},
                   "flight": {"state_rate_hz": a.hz}}
            if a.target_hz is not None:
                cfg["autopilot"]["target_rate_hz"] = a.target_hz
            if a.timer_ticks:
                cfg["autopilot"]["tick_with_telemetry"] = False
            (tmp / f"agent{uid}.toml").write_text(B.toml_text(cfg))
            argv = B.skynet("agent", "--config", str(tmp / f"agent{uid}.toml"))
            if a.telemetry_hz > 0:  # bench/_procs/agent_rates.py: telemetry, hence state, at --telemetry-hz
                argv = [sys.executable, str(HERE.parent / "_procs" / "agent_rates.py"), str(a.telemetry_hz),
                        *argv[3:]]
            agents[uid] = start(f"agent{uid}", argv, own_core=uid == a.own_core)
        for uid, p in agents.items():
            p.wait_line(f"agent uav{uid} ready", 400)
        base = start("baseline", [sys.executable, str(HERE.parent / "_procs" / "baseline_io.py"),
                                  "--sitl", f"tcp:127.0.0.1:{base_sitl}", "--site", site,
                                  "--listen", f"tcp/127.0.0.1:{base_port}",
                                  *[x for p in agent_ports + [obs_port] for x in ("--connect", f"tcp/127.0.0.1:{p}")],
                                  "--state-hz", str(a.hz), "--telemetry-hz", str(a.telemetry_hz or 25.0),
                                  *[x for m, hz in DEFAULT_RATES_HZ.items() for x in ("--rate", f"{m}={hz:g}")]],
                     own_core=bool(a.own_core))
        base.wait_line("baseline ready", 120)
        pids = {u: p.popen.pid for u, p in agents.items()}
        pids[0] = base.popen.pid   # row 0: the baseline

        # observers: samples (receive t_ns, uav, latency ms) per path
        got: dict[str, list[tuple[int, int, float]]] = {"direct": [], "gateway": []}

        async def phantoms(mesh) -> None:
            """--phantoms members that only publish their state (see the module docstring)."""
            pubs = [(u, mesh.publisher(keys.uav_state(site, u), QoS.STATE))
                    for u in range(max(ids) + 1, max(ids) + 1 + a.phantoms)]
            seq = 0
            while pubs:
                seq += 1
                for u, pub in pubs:
                    pub.put(messages.UavState(
                        sender=f"uav{u}", seq=seq, t_ns=time.time_ns(), uav_id=u, pos_enu_m=(0.0, 0.0, -50.0),
                        lat_deg=origin.lat_deg, lon_deg=origin.lon_deg, alt_amsl_m=origin.alt_amsl_m,
                        vel_enu_mps=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True,
                        battery_pct=90.0, battery_v=16.0, progress_s=-1.0).encode())
                await asyncio.sleep(1.0 / a.hz)

        async def observe(mesh, path: str) -> None:
            # a FIFO, not the agents' newest-only policy: every sample counts, however late it is read
            async with mesh.subscribe(keys.uav_state_all(site), Policy.QUEUE, maxsize=1 << 20) as sub:
                async for s in sub:
                    try:
                        m = messages.UavState.decode(s.payload)
                    except messages.WireError:
                        continue
                    got[path].append((s.t_ns, m.uav_id, (s.t_ns - m.t_ns) / 1e6))

        status: dict[int, messages.UavStatus] = {}

        async def watch(mesh) -> None:
            async with mesh.subscribe(keys.uav_status_all(site), QoS.CONTROL) as sub:
                async for s in sub:
                    try:
                        m = messages.UavStatus.decode(s.payload)
                    except messages.WireError:
                        continue
                    status[m.uav_id] = m

        async def until(pred, timeout: float, what: str) -> None:
            t_end = time.monotonic() + timeout
            while not pred():
                if time.monotonic() > t_end:
                    raise RuntimeError(f"{what} not within {timeout:g} s: "
                                       + str({u: m.phase.value for u, m in status.items()}))
                await asyncio.sleep(0.1)

        P = messages.Phase
        airborne = (P.INITIALISE, P.FORMATION, P.HOLD)
        direct = MeshConfig(mode=Mode.PEER, listen=(f"tcp/127.0.0.1:{obs_port}",),
                            connect=tuple(f"tcp/127.0.0.1:{p}" for p in agent_ports))
        via_gw = MeshConfig(mode=Mode.CLIENT, connect=(gw,))
        async with Mesh.open(direct) as dm, Mesh.open(via_gw) as gm:
            tasks = [asyncio.create_task(observe(dm, "direct")), asyncio.create_task(observe(gm, "gateway")),
                     asyncio.create_task(watch(dm)), asyncio.create_task(phantoms(dm))]
            base_sub = dm.subscribe(f"skynet/{site}/bench/baseline/**", QoS.STATE)  # its puts have a reader
            for uid in ids:
                for attempt in range(1, TAKEOFF_ATTEMPTS + 1):  # a starved SITL may disarm before NAV_TAKEOFF
                    cmd = messages.Command(sender="bench", seq=10 * uid + attempt, t_ns=time.time_ns(), uav_id=uid,
                                           action=messages.CommandAction.TAKEOFF, mission_id=plan.mission_id)
                    reply = messages.CommandReply.decode(await dm.request(keys.uav_cmd(site, uid), cmd.encode(),
                                                                         timeout=120.0))
                    if reply.accepted:
                        break
                    if attempt == TAKEOFF_ATTEMPTS:
                        raise RuntimeError(f"uav{uid} refused takeoff: {reply.message}")
            await until(lambda: len(status) == len(ids) and all(m.phase in airborne for m in status.values()),
                        240, "all airborne")
            phases_a = {u: m.phase.value for u, m in status.items()}
            s = B.Sampler(pids)
            t_a = time.monotonic() + a.window
            while time.monotonic() < t_a:
                s.sample()
                await asyncio.sleep(0.5)
            out["A"] = s.finish()
            out["A_phases"] = [phases_a, {u: m.phase.value for u, m in status.items()}]
            out["A_ns"] = (time.time_ns() - int(a.window * 1e9), time.time_ns())

            # the RCU comes up: the backlogs drain while the formation flies on
            (tmp / "rcu.toml").write_text(B.toml_text({
                "site": site, "mission": plan.mission_id, "plan_file": str(plan_p), "store": str(tmp / "rcu"),
                "log_dir": str(tmp / "logs"), "mesh": {"mode": "client", "connect": [gw]},
                "detect": {"enabled": False}}))
            start("rcu", B.skynet("rcu", "--config", str(tmp / "rcu.toml"))).wait_line("rcu ready", 300)
            q0 = {u: status[u].photo_queue for u in bulk}
            if bulk:
                await until(lambda: any(status[u].photo_queue < q0[u] for u in bulk), 60, "forwarding started")
            s = B.Sampler(pids)
            b0 = time.time_ns()
            phases_b = {u: m.phase.value for u, m in status.items()}
            t_max = time.monotonic() + (a.max_bulk_s if bulk else a.window)  # no bulk: a control window
            while time.monotonic() < t_max:
                s.sample()
                if bulk and all(status[u].photo_queue <= max(0, q0[u] - a.backlog) for u in bulk):
                    break  # the backlog is through (the agents' own photos may remain)
                if any(m.phase in (P.LAND, P.DONE) for m in status.values()):
                    break
                await asyncio.sleep(0.5)
            out["B"] = s.finish()
            out["B_ns"] = (b0, time.time_ns())
            out["B_phases"] = [phases_b, {u: m.phase.value for u, m in status.items()}]
            out["B_sent"] = {u: q0[u] - status[u].photo_queue for u in bulk}
            for t in tasks:
                t.cancel()
            base_sub.close()
        out["got"] = got
    finally:
        for p in reversed(procs):
            p.stop(40)
        out["ticks"] = {u: tick_line(p.log) for u, p in agents.items()} if "agents" in locals() else {}
        out["cpu"] = {u: logged(p.log, "cpu by section:") for u, p in agents.items()} if "agents" in locals() else {}
        if a.keep:
            print(f"run directory: {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def tick_line(log: pathlib.Path) -> str:
    """The agent's own account of its control ticks over the flight (logged when it stops)."""
    return logged(log, "control ticks:")


def logged(log: pathlib.Path, tag: str) -> str:
    """What the agent logged after ``tag`` when it stopped (its last such line)."""
    lines = [x for x in log.read_text(errors="replace").splitlines() if tag in x]
    return lines[-1].split(tag, 1)[1].strip() if lines else "(not logged)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hz", type=float, default=25.0, help="flight.state_rate_hz of every agent")
    ap.add_argument("--target-hz", type=float, default=None,
                    help="autopilot.target_rate_hz of every agent: its control ticks (default: the agent's own)")
    ap.add_argument("--timer-ticks", action="store_true",
                    help="autopilot.tick_with_telemetry = false: every control tick in a wake-up of its own")
    ap.add_argument("--own-core", type=int, default=0, metavar="UAV",
                    help="that agent and the baseline on core 1, every other process on core 0: "
                         "the agent with a core of its own, as on its board (0: no pinning)")
    ap.add_argument("--phantoms", type=int, default=0, help="members that only publish state (see above)")
    ap.add_argument("--telemetry-hz", type=float, default=25.0,
                    help="position/attitude telemetry the agents ask their SITL for (0: the backend's own "
                         "request, 25 Hz; see bench/_procs/agent_rates.py)")
    ap.add_argument("--backlog", type=int, default=120, help="4.5 MB photos queued in each bulk agent")
    ap.add_argument("--bulk-uavs", default="1",
                    help="agents with a backlog, comma separated ('': none, window B is a control with the RCU up)")
    ap.add_argument("--window", type=float, default=8.0, help="window A length (s)")
    ap.add_argument("--max-bulk-s", type=float, default=30.0, help="window B at most (s)")
    ap.add_argument("--keep", action="store_true", help="keep the run directory (logs, MCAPs, store)")
    ap.add_argument("--size", choices=sorted(B.SIZES), default="12mp", help="backlog photo size")
    ap.add_argument("--repeat", type=int, default=1,
                    help="fly this many times, each its own table, then window A's CPU over the runs "
                         "(median and range: on a shared machine one run's figure moves by a fifth)")
    a = ap.parse_args()
    if a.repeat < 1:
        ap.error("--repeat must be at least 1")
    runs = []
    for k in range(a.repeat):
        if a.repeat > 1:
            print(f"=== run {k + 1} of {a.repeat}")
        load0 = os.getloadavg()[0]
        t0 = time.monotonic()
        r = asyncio.run(run(a))
        report(a, r, t0, load0)
        runs.append(r)
    if a.repeat > 1:
        print(spread(runs))
    return 0


def spread(runs: list[dict]) -> str:
    """Window A's CPU of the baseline and of each agent over the runs: median [min-max], and the same of
    its ratio to the baseline of its own run."""
    lines = [f"window A over {len(runs)} runs: CPU % median [min-max]; x base median [min-max]"]
    for u in sorted(runs[0]["A"]):
        cpu = [r["A"][u]["cpu_pct"] for r in runs]
        ratio = [per(r["A"][u]["cpu_pct"], r["A"][0]["cpu_pct"]) for r in runs]
        name = "base" if u == 0 else f"uav{u}"
        lines.append(f"  {name:>5}  {statistics.median(cpu):5.1f} [{min(cpu):.1f}-{max(cpu):.1f}]   "
                     f"x {statistics.median(ratio):.2f} [{min(ratio):.2f}-{max(ratio):.2f}]")
    return "\n".join(lines)


def report(a: argparse.Namespace, r: dict, t0: float, load0: float) -> None:
    """One run's table."""
    bulk = [int(x) for x in a.bulk_uavs.split(",") if x]
    tel = f"telemetry requested at {a.telemetry_hz:g} Hz" if a.telemetry_hz > 0 else "backend's own telemetry rates"
    where = ("uav" + ",uav".join(map(str, bulk))) if bulk else "no agent (control run)"
    print(f"3 agents flying bridge-ch6 in real time, hearing {3 + a.phantoms} members' states, "
          f"state_rate_hz {a.hz:g} ({tel}); backlog {a.backlog} x "
          f"{r['photo_mb']:.2f} MB photos in {where}")
    print(f"wall time {time.monotonic() - t0:.0f} s; load average before {load0:.2f}, after "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (shared machine: noisy numbers)")
    if a.own_core:
        print(f"uav{a.own_core} and the baseline on core 1, every other process on core 0 (--own-core)")
    for w in ("A", "B"):
        print(f"window {w}: phases at start {r[w + '_phases'][0]}, at end {r[w + '_phases'][1]}")
    dur_b = (r["B_ns"][1] - r["B_ns"][0]) / 1e9
    for u, n in r["B_sent"].items():
        print(f"window B: uav{u} forwarded {n} photos in {dur_b:.1f} s "
              f"({per(n * r['photo_mb'], dur_b):.1f} MB/s, while flying)")
    if dur_b < 1.0:
        print("window B: too short to measure (the backlog was forwarded before it began): its rows read nan")
    print()
    hdr = (f"{'window':<16} {'uav':>4} {'bulk':>5} {'CPU %':>6} {'x base':>6} {'RSS MB':>7} {'max':>6} {'anon':>5} "
           f"{'path':>8} {'msg/s':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'p99/A':>6}")
    print(hdr)
    print("-" * len(hdr))
    base: dict = {}
    for w, label in (("A", "flying"), ("B", "flying + bulk" if bulk else "flying, RCU up")):
        lo, hi = r[w + "_ns"]
        base_cpu = r[w][0]["cpu_pct"]
        for u, c in sorted(r[w].items()):
            if u == 0:
                print(f"{label:<16} {'base':>4} {'no':>5} {c['cpu_pct']:>6.1f} {1.0:>6.2f} {c['rss_mean']:>7.1f} "
                      f"{c['rss_max']:>6.1f} {c['anon_mean']:>5.1f}")
                continue
            for path in ("direct", "gateway"):
                lat = [x[2] for x in r["got"][path] if x[1] == u and lo <= x[0] <= hi]
                p99 = B.pct(lat, 99)
                if w == "A":
                    base[(u, path)] = p99
                ratio = p99 / base.get((u, path), float("nan"))
                print(f"{label:<16} {u:>4} {'yes' if w == 'B' and u in bulk else 'no':>5} "
                      f"{c['cpu_pct']:>6.1f} {per(c['cpu_pct'], base_cpu):>6.2f} {c['rss_mean']:>7.1f} "
                      f"{c['rss_max']:>6.1f} {c['anon_mean']:>5.1f} {path:>8} "
                      f"{per(len(lat), (hi - lo) / 1e9):>6.1f} {B.pct(lat, 50):>7.2f} {p99:>7.2f} "
                      f"{(max(lat) if lat else float('nan')):>7.2f} {ratio:>6.2f}")
    lo, hi = r["A_ns"]
    n = len(r["ticks"])
    rate = sum(1 for x in r["got"]["direct"] if lo <= x[0] <= hi and x[1] in r["ticks"]) / n / ((hi - lo) / 1e9)
    if rate < 0.9 * a.hz:
        print(f"note: state_rate_hz {a.hz:g} but {rate:.0f} msg/s per agent measured: UavState goes out once per "
              f"telemetry sample, at most one per 1/state_rate_hz (see bench/_procs/agent_rates.py)")
    print("(CPU % of one core over the window; x base: against the baseline process (base) in the same window; "
          "anon: the RSS's anonymous (private) part, MB: the rest is file-backed library code, counted as far as "
          "touched and as the page cache holds it; "
          "msg/s: UavState received by the observer from that uav; p99/A: against the same uav and path in window A)")
    for u, c in sorted(r["A"].items()):
        th = c["threads"]
        print(f"{'base' if u == 0 else f'uav{u}'} threads in window A (CPU % / context switches per s): "
              f"all {sum(x[0] for x in th.values()):.1f} / {sum(x[1] for x in th.values()):.0f}; "
              + ", ".join(f"{n} {pct:.1f} / {sw:.0f}" for n, (pct, sw) in th.items()))
    for u, line in sorted(r["ticks"].items()):
        print(f"uav{u} control ticks over the flight: {line}")
    for u, line in sorted(r.get("cpu", {}).items()):
        print(f"uav{u} main thread CPU by section over the flight (agent/cpu.py): {line}")
    print("note: shared 2-core machine running gateway, 3 sitl, 3 agents, the RCU and this observer.")


def per(x: float, y: float) -> float:
    """x / y, NaN when y is not positive (a window too short to measure)."""
    return x / y if y > 0 else float("nan")


if __name__ == "__main__":
    sys.exit(main())
