"""``skynet loopback``: the whole system on one machine, as separate processes.

    skynet loopback [MISSION.toml] [--uavs N] [--speedup K]
                    [--autopilot builtin|external] [--out DIR] [--json]

Starts the gateway (a Zenoh router), the RCU (a Zenoh client of the router,
as over 4G), N ``skynet sitl`` vehicles (unless ``--autopilot external``:
then the agents connect to whatever listens on tcp:127.0.0.1:5760+10·I, e.g.
ArduPilot SITL instances) and N agents (Zenoh peers connected to the router
and to each other), each its own OS process. It commands take-off, follows
the phases, photos and defects on the terminal, and once every agent has
landed it shuts everything down cleanly and writes the report.

``--out`` holds: ``config/`` (every generated config), ``logs/`` (every
process's MCAP and stderr), ``rcu/`` (the RCU's store), ``plan/``,
``world/ground_truth.json``, ``photos/`` (what the SITL cameras wrote),
``queue/`` (the agents' photo queues), ``report/index.html`` and
``summary.json``.

Exit code 0 only when the mission completed, every captured photo was
received, and no separation or clearance limit was broken; 1 otherwise; 2
for bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

DEFAULT_MISSION = pathlib.Path(__file__).resolve().parents[1] / "deploy" / "missions" / "bridge-ch6.toml"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("loopback", help="fly the whole system on this machine (sitl + agents + gateway + rcu)",
                       description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mission", nargs="?", default=str(DEFAULT_MISSION), help="mission TOML (default: bridge-ch6)")
    p.add_argument("--uavs", type=int, default=None, help="number of UAVs (default: the mission's formation)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulation speed-up of the built-in SITL")
    p.add_argument("--autopilot", choices=["builtin", "external"], default="builtin",
                   help="builtin: start `skynet sitl` per UAV; external: connect to tcp:127.0.0.1:5760+10*I")
    p.add_argument("--out", default=None, help="run directory (default runs/<UTC timestamp>)")
    p.add_argument("--json", action="store_true", help="print one JSON summary object at the end")
    p.add_argument("--timeout", type=float, default=900.0, help="give up after this many seconds")
    p.add_argument("--seed", type=int, default=1, help="seed of the synthetic world's defects")
    p.add_argument("--no-report", action="store_true", help="skip the HTML report")
    p.add_argument("--emulate-4g", action="store_true",
                   help="put the RCU behind an emulated 4G link (tc netem where permitted, else a delaying relay)")
    p.set_defaults(func=run)


def free_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))


def toml_text(data: dict) -> str:
    """A small TOML writer for our own generated configs (flat tables)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


@dataclasses.dataclass
class Child:
    name: str
    popen: subprocess.Popen
    lines: list[str]

    def alive(self) -> bool:
        return self.popen.poll() is None


class Launcher:
    def __init__(self, args: argparse.Namespace, out: pathlib.Path) -> None:
        self.args = args
        self.out = out
        self.children: list[Child] = []
        self.quiet = args.json

    def say(self, text: str) -> None:
        if not self.quiet:
            print(text, flush=True)
        else:
            print(text, file=sys.stderr, flush=True)

    async def start(self, name: str, argv: list[str], ready: str, timeout: float = 60.0,
                    prefix: list[str] | None = None) -> Child:
        err = open(self.out / "logs" / f"{name}.stderr", "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        popen = subprocess.Popen([*(prefix or []), sys.executable, "-m", "skynet", *argv], stdout=subprocess.PIPE,
                                 stderr=err, stdin=subprocess.DEVNULL, env=env, text=True, bufsize=1)
        child = Child(name, popen, [])
        self.children.append(child)
        loop = asyncio.get_running_loop()
        fut = loop.create_future()

        def reader() -> None:
            for line in popen.stdout:
                child.lines.append(line.rstrip("\n"))
                if line.startswith(ready) and not fut.done():
                    loop.call_soon_threadsafe(lambda: fut.done() or fut.set_result(None))
            loop.call_soon_threadsafe(lambda: fut.done() or fut.set_exception(
                RuntimeError(f"{name} exited ({popen.poll()}) before '{ready}'; see logs/{name}.stderr")))

        import threading

        threading.Thread(target=reader, daemon=True).start()
        try:
            await asyncio.wait_for(fut, timeout)
        except TimeoutError:
            raise RuntimeError(f"{name} not ready within {timeout:.0f} s; see logs/{name}.stderr") from None
        return child

    async def stop(self, child: Child, timeout: float = 60.0) -> int | None:
        if child.alive():
            child.popen.send_signal(signal.SIGTERM)
        try:
            return await asyncio.to_thread(child.popen.wait, timeout)
        except subprocess.TimeoutExpired:
            child.popen.kill()
            return await asyncio.to_thread(child.popen.wait, 10)

    async def stop_all(self) -> dict[str, int | None]:
        codes = {}
        for c in reversed(self.children):
            codes[c.name] = await self.stop(c)
        return codes


async def fly(args: argparse.Namespace, out: pathlib.Path) -> dict:
    from rcu.planning.mission import load_mission
    from skynet import frames, keys, messages
    from skynet.mesh import Mesh, MeshConfig, Mode, QoS

    mission = load_mission(args.mission)
    spec = mission.formation
    ids = list(spec.uav_ids or range(1, len(spec.offsets) + 1))
    if args.uavs is not None:
        if not 1 <= args.uavs <= len(ids):
            raise ValueError(f"--uavs {args.uavs}: the mission's formation has {len(ids)} slots")
        ids = ids[:args.uavs]
    site = mission.site.name
    origin = frames.Origin.from_seq(mission.site.origin)
    for d in ("config", "logs", "rcu", "plan", "world", "photos", "queue", "report"):
        (out / d).mkdir(parents=True, exist_ok=True)
    L = Launcher(args, out)
    t_start = time.monotonic()
    gw_port, *agent_ports = free_ports(1 + len(ids))
    sitl_ports = free_ports(len(ids))
    gw_ep = f"tcp/127.0.0.1:{gw_port}"

    # the synthetic world: every SITL camera renders the same seeded world; its ground truth for the report
    from sitl.world import World

    world = World.from_mission(mission, seed=args.seed)
    world.save_ground_truth(out / "world" / "ground_truth.json")

    summary: dict = {"completed": False, "uavs": len(ids)}
    try:
        site_cfg = {"site": site, "mesh": {"listen": [gw_ep]}, "log": {"dir": str(out / "logs")}}
        rcu_ep = gw_ep
        if args.emulate_4g:
            uplink = free_ports(1)[0]
            site_cfg["netem"] = {"mode": "auto", "uplink": f"127.0.0.1:{uplink}"}
            rcu_ep = f"tcp/127.0.0.1:{uplink}"
        (out / "config" / "site.toml").write_text(toml_text(site_cfg))
        await L.start("gateway", ["gateway", "--config", str(out / "config" / "site.toml")], "gateway ready")
        (out / "config" / "rcu.toml").write_text(toml_text({
            "site": site, "mission": mission.id, "mission_file": str(pathlib.Path(args.mission).resolve()),
            "store": str(out / "rcu"), "log_dir": str(out / "logs"),
            "mesh": {"mode": "client", "connect": [rcu_ep]}}))
        await L.start("rcu", ["rcu", "--config", str(out / "config" / "rcu.toml")], "rcu ready", timeout=120)
        L.say(f"gateway on {gw_ep}; rcu up; starting {len(ids)} vehicles")

        takeoffs = _takeoffs(mission, ids)
        for k, uid in enumerate(ids):
            url = f"tcp:127.0.0.1:{5760 + 10 * (uid - 1)}"
            if args.autopilot == "builtin":
                lat, lon, alt = frames.enu_to_geodetic(takeoffs[k], origin)
                argv = ["sitl", "-I", str(uid - 1), "--port", str(sitl_ports[k]), "--speedup", str(args.speedup),
                        f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", str(args.seed + uid),
                        "--camera-mission", str(pathlib.Path(args.mission).resolve()),
                        "--camera-dir", str(out / "photos" / f"uav{uid}"), "--world-seed", str(args.seed)]
                await L.start(f"sitl-uav{uid}", argv, "sitl")
                url = f"tcp:127.0.0.1:{sitl_ports[k]}"
            others = [f"tcp/127.0.0.1:{p}" for j, p in enumerate(agent_ports) if j < k]
            (out / "config" / f"agent-uav{uid}.toml").write_text(toml_text({
                "uav_id": uid, "site": site, "mission": mission.id, "members": ids,
                "autopilot": {"url": url, "connect_timeout_s": 60.0},
                "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{agent_ports[k]}"], "connect": [gw_ep, *others]},
                "photos": {"queue_dir": str(out / "queue" / f"uav{uid}")},
                "log": {"dir": str(out / "logs")},
                "flight": {"time_scale": args.speedup}}))
        for uid in ids:
            await L.start(f"agent-uav{uid}", ["agent", "--config", str(out / "config" / f"agent-uav{uid}.toml")],
                          f"agent uav{uid} ready", timeout=180)
        L.say("all agents up; commanding take-off")

        gcs = MeshConfig(mode=Mode.CLIENT, connect=(gw_ep,))
        async with Mesh.open(gcs) as mesh:
            statuses: dict[int, messages.UavStatus] = {}
            detections = 0

            async def watch_status():
                async with mesh.subscribe(keys.uav_status_all(site), QoS.CONTROL) as sub:
                    async for s in sub:
                        with contextlib.suppress(messages.WireError):
                            m = messages.UavStatus.decode(s.payload)
                            statuses[m.uav_id] = m

            async def watch_detections():
                nonlocal detections
                async with mesh.subscribe(keys.detection_all(site), QoS.CONTROL) as sub:
                    async for s in sub:
                        with contextlib.suppress(messages.WireError):
                            d = messages.Detection.decode(s.payload)
                            detections += len(d.defects)

            watchers = [asyncio.create_task(watch_status()), asyncio.create_task(watch_detections())]
            for uid in ids:
                cmd = messages.Command(sender="gcs", seq=uid, t_ns=time.time_ns(), uav_id=uid,
                                       action=messages.Action.TAKEOFF, mission_id=mission.id)
                reply = None
                for _attempt in range(3):
                    try:
                        reply = messages.CommandReply.decode(
                            await mesh.request(keys.uav_cmd(site, uid), cmd.encode(), timeout=150.0))
                        break
                    except Exception as exc:  # noqa: BLE001 - retried, then reported
                        L.say(f"uav{uid}: takeoff command not acknowledged yet ({exc})")
                if reply is None or not reply.accepted:
                    raise RuntimeError(f"uav{uid} refused takeoff: {reply.message if reply else 'no reply'}")
                L.say(f"uav{uid}: {reply.message}")
            last = 0.0
            from skynet.messages import Phase

            while True:
                now = time.monotonic()
                if now - t_start > args.timeout:
                    L.say("timeout: the mission did not finish")
                    break
                if now - last >= 2.0:
                    last = now
                    counts: dict[str, int] = {}
                    for m in statuses.values():
                        counts[m.phase.value] = counts.get(m.phase.value, 0) + 1
                    queued = sum(m.photo_queue for m in statuses.values())
                    phases = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
                    L.say(f"t={now - t_start:5.0f}s  {phases or 'waiting'}  | photos queued {queued}"
                          f"  | defects found {detections}")
                dead = [c.name for c in L.children if not c.alive()]
                if dead:
                    L.say(f"process(es) exited early: {', '.join(dead)}")
                    break
                if len(statuses) == len(ids) and all(m.phase is Phase.DONE for m in statuses.values()) \
                        and all(m.photo_queue == 0 for m in statuses.values()):
                    summary["completed"] = True
                    break
                await asyncio.sleep(0.25)
            for w in watchers:
                w.cancel()
    finally:
        L.say("shutting down")
        codes = await L.stop_all()
        summary["exit_codes"] = codes
    summary["duration_s"] = round(time.monotonic() - t_start, 1)
    return summary


def _takeoffs(mission, ids):
    import numpy as np

    spec = mission.formation
    if spec.takeoff is not None:
        return np.asarray(spec.takeoff, float)[: len(ids)]
    start = np.asarray(mission.leg.start, float)
    return np.array([[start[0] + 4.0 * k, start[1] - 10.0, 0.0] for k in range(len(ids))])


def run(args: argparse.Namespace) -> int:
    from skynet.config import ConfigError

    out = pathlib.Path(args.out or f"runs/{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}")
    out.mkdir(parents=True, exist_ok=True)
    try:
        summary = asyncio.run(fly(args, out))
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"skynet loopback: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"skynet loopback: {exc}", file=sys.stderr)
        summary = {"completed": False, "error": str(exc)}
    from rcu.report import summarise, write_report

    with contextlib.suppress(Exception):
        summary.update(summarise(out))
    if not args.no_report:
        try:
            summary["report"] = str(write_report(out))
        except Exception as exc:  # noqa: BLE001 - the flight's data is safe; say what failed
            print(f"skynet loopback: report failed: {exc}", file=sys.stderr)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    ok = (summary.get("completed") and summary.get("photos_received") == summary.get("photos_captured")
          and summary.get("separation_ok", True) and summary.get("clearance_ok", True))
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(f"{'completed' if summary.get('completed') else 'NOT completed'}; report: "
              f"{summary.get('report', '-')}; summary: {out / 'summary.json'}")
    return 0 if ok else 1
