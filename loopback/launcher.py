"""``skynet loopback``: the whole system on one machine, as separate processes.

    skynet loopback [MISSION.toml] [--uavs N] [--speedup K]
                    [--autopilot builtin|external] [--out DIR] [--json] [--secure]

Starts the gateway (a Zenoh router), the RCU (a Zenoh client of the router,
as over 4G), N ``skynet sitl`` vehicles (unless ``--autopilot external``:
then the agents connect to whatever listens on tcp:127.0.0.1:5760+10·I, e.g.
ArduPilot SITL instances) and N agents (Zenoh peers connected to the router
and to each other), each its own OS process. It commands take-off, follows
the phases, photos and defects on the terminal, and once every agent has
landed it shuts everything down cleanly and writes the report.

``--secure`` creates a site CA and certificates in ``OUT/certs``
(skynet.certs), writes each role's secure Zenoh config (skynet.secure:
gateway, rcu, uavN, gcs for this launcher's session) and runs every link
over mutual TLS with the ACL of skynet/acl.py.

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
import subprocess
import sys
import time

from skynet.ports import free_ports

SIM_NICE = -5  # scheduling priority of the SITL processes (root only; see Launcher.start)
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
    p.add_argument("--secure", action="store_true",
                   help="site CA and certificates in OUT/certs; every mesh link mutual TLS with the ACL")
    p.set_defaults(func=run)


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
    """A running (or exited) service process and how to start it again."""

    name: str
    popen: subprocess.Popen
    lines: list[str]
    argv: list[str] = dataclasses.field(default_factory=list)
    ready: str = ""
    timeout: float = 60.0
    prefix: list[str] = dataclasses.field(default_factory=list)
    env: dict[str, str] = dataclasses.field(default_factory=dict)
    starts: int = 1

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

    def child(self, name: str) -> Child:
        for c in self.children:
            if c.name == name:
                return c
        raise KeyError(f"no child process {name!r} (have: {', '.join(c.name for c in self.children)})")

    async def start(self, name: str, argv: list[str], ready: str, timeout: float = 60.0,
                    prefix: list[str] | None = None, env: dict[str, str] | None = None) -> Child:
        """Start ``python -m skynet ARGV`` as ``name`` and wait for its ``ready``
        line; a name started before is started again (its stderr appended)."""
        old = next((c for c in self.children if c.name == name), None)
        if old is not None and old.alive():
            raise RuntimeError(f"{name} is still running")
        err = open(self.out / "logs" / f"{name}.stderr", "ab")
        full_env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
        popen = subprocess.Popen([*(prefix or []), sys.executable, "-m", "skynet", *argv], stdout=subprocess.PIPE,
                                 stderr=err, stdin=subprocess.DEVNULL, env=full_env, text=True, bufsize=1)
        err.close()
        if argv[:1] == ["sitl"]:
            # the simulated world must not slow down when the machine is busy: a
            # starved SITL lets its sim time fall behind the others' (physics does
            # not pause), which shows up as formation error and lost separation
            # that no real flight would have. Needs root (else it runs at 0).
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, popen.pid, SIM_NICE)
        if old is None:
            child = Child(name, popen, [], list(argv), ready, timeout, list(prefix or []), dict(env or {}))
            self.children.append(child)
        else:
            child = old
            child.popen, child.starts = popen, child.starts + 1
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

    async def restart(self, name: str) -> Child:
        c = self.child(name)
        return await self.start(name, c.argv, c.ready, c.timeout, c.prefix, c.env)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        c = self.child(name)
        if c.alive():
            c.popen.send_signal(sig)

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


def _merge(cfg: dict, extra: dict | None) -> dict:
    for sec, vals in (extra or {}).items():
        if isinstance(vals, dict):
            cfg.setdefault(sec, {}).update(vals)
        else:
            cfg[sec] = vals
    return cfg


class LoopbackRun:
    """One loopback mission driven from code (the CLI and the fault tests).

    ::

        async with LoopbackRun(args_namespace(out=run_dir, speedup=2)) as run:
            await run.start()          # gateway, rcu, sitl-uavN, agent-uavN; the GCS session
            await run.takeoff()
            await run.wait(lambda st: ..., 120, "formation under way")
            run.kill("gateway"); await run.restart("gateway")
            await run.wait_done()
        summary = run.summary        # completed, exit_codes, duration_s

    Children are named ``gateway``, ``rcu``, ``sitl-uavN``, ``agent-uavN``.
    Hooks (all optional): ``agent_extra`` {uid: {section: {key: value}}}
    merged into the agents' generated configs; ``env`` / ``prefix``
    {child name: ...} environment and argv prefix of a child (e.g. faketime,
    ``ip netns exec``); ``endpoints`` {uid: (listen host, connect host)} for
    an agent in another network namespace, ``listen_host`` of the gateway
    and the other agents (127.0.0.1); ``gcs_direct``: this launcher's
    session is a peer dialling every agent too (it sees them while the
    gateway is down; plain mesh only); ``full_mesh`` (default): every agent
    dials every other one (False: only those started before it, the rest by
    gossip, which does not bring a link back after a partition heals: the
    fault suite's finding); ``on_tick(run)`` called every
    0.25 s while waiting. ``watch_dead`` (default True) ends a wait when a
    child exited; fault tests that kill children set it to False.
    """

    def __init__(self, args: argparse.Namespace, out: pathlib.Path, *, agent_extra: dict | None = None,
                 env: dict[str, dict[str, str]] | None = None, prefix: dict[str, list[str]] | None = None,
                 endpoints: dict[int, tuple[str, str]] | None = None, listen_host: str = "127.0.0.1",
                 gcs_direct: bool = False, full_mesh: bool = True, on_tick=None) -> None:
        from skynet.mission import load_mission
        from skynet import frames

        self.args, self.out = args, pathlib.Path(out)
        self.mission = load_mission(args.mission)
        spec = self.mission.formation
        ids = list(spec.uav_ids or range(1, len(spec.offsets) + 1))
        if args.uavs is not None:
            if not 1 <= args.uavs <= len(ids):
                raise ValueError(f"--uavs {args.uavs}: the mission's formation has {len(ids)} slots")
            ids = ids[:args.uavs]
        self.ids = ids
        self.site = self.mission.site.name
        self.origin = frames.Origin.from_seq(self.mission.site.origin)
        self.secure = bool(getattr(args, "secure", False))
        if self.secure and args.emulate_4g:
            raise ValueError("--secure with --emulate-4g: the 4G relay needs a plain tcp/ router endpoint")
        self.agent_extra = agent_extra or {}
        self.env = env or {}
        self.prefix = prefix or {}
        self.endpoints = endpoints or {}
        self.listen_host = listen_host
        self.gcs_direct = gcs_direct
        self.full_mesh = full_mesh
        self.agent_eps: dict[int, str] = {}
        self.on_tick = on_tick
        self.watch_dead = True
        self.L = Launcher(args, self.out)
        self.t_start = time.monotonic()
        self.statuses: dict = {}
        self.status_t: dict[int, float] = {}  # monotonic receive time of each UAV's newest status
        self.detections = 0
        self.defect_pos: list[tuple[float, float, float]] = []
        self.summary: dict = {"completed": False, "uavs": len(ids)}
        self.mesh = None
        self._stack = contextlib.AsyncExitStack()
        self._watchers: list[asyncio.Task] = []
        self._last_say = 0.0

    # ---------------------------------------------------------------- plumbing
    @property
    def children(self) -> list[Child]:
        return self.L.children

    def child(self, name: str) -> Child:
        return self.L.child(name)

    def say(self, text: str) -> None:
        self.L.say(text)

    def elapsed(self) -> float:
        return time.monotonic() - self.t_start

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` (SIGKILL) to child ``name``; see :meth:`restart`."""
        self.L.kill(name, sig)

    async def restart(self, name: str) -> Child:
        """Start child ``name`` again with its argv (waits for it to be ready)."""
        c = self.child(name)
        if c.alive():
            await asyncio.to_thread(c.popen.wait, 30)
        return await self.L.restart(name)

    async def stop(self, name: str, timeout: float = 60.0) -> int | None:
        """SIGTERM child ``name`` and wait; its exit code."""
        return await self.L.stop(self.child(name), timeout)

    def _ep(self, host: str, port: int) -> str:
        return f"{'tls' if self.secure else 'tcp'}/{host}:{port}"

    def _zenoh(self, role: str, mode: str, listen: list[str], connect: list[str]) -> dict:
        """The [mesh] table entries of a secure role (its JSON5 file), else {}."""
        if not self.secure:
            return {}
        from skynet.secure import secure_config

        path = secure_config(role, self.out / "certs", mode, listen, connect, self.site, self.out / "config",
                             uavs=max(self.ids))
        return {"zenoh_config": str(path)}

    # ---------------------------------------------------------------- phases
    async def __aenter__(self) -> LoopbackRun:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def start(self) -> None:
        """Everything up (gateway, rcu, vehicles, agents) and the GCS session open."""
        from skynet import frames
        from skynet.mesh import Mesh, MeshConfig, Mode

        args, out, L, mission, ids, site = self.args, self.out, self.L, self.mission, self.ids, self.site
        for d in ("config", "logs", "rcu", "plan", "world", "photos", "queue", "report"):
            (out / d).mkdir(parents=True, exist_ok=True)
        if self.secure:
            from skynet import certs

            certs.create_site(out / "certs", site, max(ids), overwrite=True)
        gw_port, *agent_ports = free_ports(1 + len(ids))
        sitl_ports = free_ports(len(ids))
        self.gw_port, self.agent_ports = gw_port, agent_ports
        gw_ep = self._ep(self.listen_host, gw_port)
        self.gw_ep = gw_ep
        from sitl.world import World

        world = World.from_mission(mission, seed=args.seed)
        world.save_ground_truth(out / "world" / "ground_truth.json")

        mesh_gw = {"listen": [gw_ep], **self._zenoh("gateway", "router", [gw_ep], [])}
        site_cfg = {"site": site, "mesh": mesh_gw, "log": {"dir": str(out / "logs")}}
        rcu_ep = self._ep("127.0.0.1", gw_port)
        if args.emulate_4g:
            uplink = free_ports(1)[0]
            site_cfg["netem"] = {"mode": "auto", "uplink": f"127.0.0.1:{uplink}"}
            rcu_ep = f"tcp/127.0.0.1:{uplink}"
        (out / "config" / "site.toml").write_text(toml_text(site_cfg))
        await self._start("gateway", ["gateway", "--config", str(out / "config" / "site.toml")], "gateway ready")
        (out / "config" / "rcu.toml").write_text(toml_text({
            "site": site, "mission": mission.id, "mission_file": str(pathlib.Path(args.mission).resolve()),
            "store": str(out / "rcu"), "log_dir": str(out / "logs"),
            "mesh": {"mode": "client", "connect": [rcu_ep], **self._zenoh("rcu", "client", [], [rcu_ep])}}))
        await self._start("rcu", ["rcu", "--config", str(out / "config" / "rcu.toml")], "rcu ready", timeout=120)
        L.say(f"gateway on {gw_ep}; rcu up; starting {len(ids)} vehicles"
              + ("; every link mutual TLS with the ACL" if self.secure else ""))

        takeoffs = _takeoffs(mission, ids)
        for k, uid in enumerate(ids):
            url = f"tcp:127.0.0.1:{5760 + 10 * (uid - 1)}"
            if args.autopilot == "builtin":
                lat, lon, alt = frames.enu_to_geodetic(takeoffs[k], self.origin)
                argv = ["sitl", "-I", str(uid - 1), "--port", str(sitl_ports[k]), "--speedup", str(args.speedup),
                        f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", str(args.seed + uid),
                        "--camera-mission", str(pathlib.Path(args.mission).resolve()),
                        "--camera-dir", str(out / "photos" / f"uav{uid}"), "--world-seed", str(args.seed),
                        "--truth-log", str(out / "logs" / f"sitl-uav{uid}.mcap")]
                await self._start(f"sitl-uav{uid}", argv, "sitl")
                url = f"tcp:127.0.0.1:{sitl_ports[k]}"
            # an agent in another namespace listens / dials on its own host addresses
            listen_host, connect_host = self.endpoints.get(uid, (self.listen_host, "127.0.0.1"))
            # agent k dials the agents started before it (with ``full_mesh`` every other one),
            # each at its own listen address if it has one (another namespace)
            others = [self._ep(self.endpoints[ids[j]][0] if ids[j] in self.endpoints else connect_host, p)
                      for j, p in enumerate(agent_ports) if j < k or (self.full_mesh and j > k)]
            listen = [self._ep(listen_host, agent_ports[k])]
            self.agent_eps[uid] = self._ep("127.0.0.1" if listen_host == "0.0.0.0" else listen_host,
                                           agent_ports[k])
            connect = [self._ep(connect_host, gw_port), *others]
            cfg = {"uav_id": uid, "site": site, "mission": mission.id, "members": ids,
                   "autopilot": {"url": url, "connect_timeout_s": 60.0},
                   "mesh": {"mode": "peer", "listen": listen, "connect": connect,
                            **self._zenoh(f"uav{uid}", "peer", listen, connect)},
                   "photos": {"queue_dir": str(out / "queue" / f"uav{uid}")},
                   "log": {"dir": str(out / "logs")},
                   "flight": {"time_scale": args.speedup}}
            _merge(cfg, self.agent_extra.get(uid))
            (out / "config" / f"agent-uav{uid}.toml").write_text(toml_text(cfg))
        for uid in ids:
            await self._start(f"agent-uav{uid}", ["agent", "--config", str(out / "config" / f"agent-uav{uid}.toml")],
                              f"agent uav{uid} ready", timeout=180)
        L.say("all agents up; commanding take-off")
        gcs_ep = self._ep("127.0.0.1", gw_port)
        gcs_file = self._zenoh("gcs", "client", [], [gcs_ep]).get("zenoh_config")
        gcs = MeshConfig(mode=Mode.CLIENT, connect=(gcs_ep,),
                         zenoh_config=pathlib.Path(gcs_file) if gcs_file else None)
        if self.gcs_direct:  # a peer dialling the agents too: it sees them while the gateway is down
            gcs = MeshConfig(mode=Mode.PEER, connect=(gcs_ep, *self.agent_eps.values()))
        self.mesh = await self._stack.enter_async_context(Mesh.open(gcs))
        self._watchers = [asyncio.create_task(self._watch_status()), asyncio.create_task(self._watch_detections())]

    async def _start(self, name: str, argv: list[str], ready: str, timeout: float = 60.0) -> Child:
        return await self.L.start(name, argv, ready, timeout, prefix=self.prefix.get(name), env=self.env.get(name))

    async def _watch_status(self) -> None:
        from skynet import keys, messages
        from skynet.mesh import QoS

        async with self.mesh.subscribe(keys.uav_status_all(self.site), QoS.CONTROL) as sub:
            async for s in sub:
                with contextlib.suppress(messages.WireError):
                    m = messages.UavStatus.decode(s.payload)
                    if m.uav_id in self.ids:
                        self.statuses[m.uav_id] = m
                        self.status_t[m.uav_id] = time.monotonic()

    async def _watch_detections(self) -> None:
        from skynet import keys, messages
        from skynet.mesh import QoS

        async with self.mesh.subscribe(keys.detection_all(self.site), QoS.CONTROL) as sub:
            async for s in sub:
                with contextlib.suppress(messages.WireError):
                    d = messages.Detection.decode(s.payload)
                    self.detections += len(d.defects)
                    for df in d.defects:  # one defect seen in overlapping photos counts once
                        p = df.pos_enu_m
                        if all(sum((a - b) ** 2 for a, b in zip(p, q)) > 0.2 ** 2 for q in self.defect_pos):
                            self.defect_pos.append(p)

    async def takeoff(self) -> None:
        """Command every UAV to take off (retried); RuntimeError if one refuses."""
        from skynet import keys, messages

        for uid in self.ids:
            cmd = messages.Command(sender="gcs", seq=uid, t_ns=time.time_ns(), uav_id=uid,
                                   action=messages.CommandAction.TAKEOFF, mission_id=self.mission.id)
            reply = None
            for _attempt in range(3):
                try:
                    reply = messages.CommandReply.decode(
                        await self.mesh.request(keys.uav_cmd(self.site, uid), cmd.encode(), timeout=150.0))
                    break
                except Exception as exc:  # noqa: BLE001 - retried, then reported
                    self.say(f"uav{uid}: takeoff command not acknowledged yet ({exc})")
            if reply is None or not reply.accepted:
                raise RuntimeError(f"uav{uid} refused takeoff: {reply.message if reply else 'no reply'}")
            self.say(f"uav{uid}: {reply.message}")

    def progress_line(self) -> str:
        counts: dict[str, int] = {}
        for m in self.statuses.values():
            counts[m.phase.value] = counts.get(m.phase.value, 0) + 1
        queued = sum(m.photo_queue for m in self.statuses.values())
        phases = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        captured = sum(m.photos_captured for m in self.statuses.values())
        acked = sum(m.photos_acked for m in self.statuses.values())
        return (f"t={self.elapsed():5.0f}s  {phases or 'waiting'}  | photos captured {captured}, "
                f"received {acked}, queued {queued}  | defects found {len(self.defect_pos)}"
                f" ({self.detections} detections)")

    def done(self) -> bool:
        """Every UAV reports DONE with an empty photo queue."""
        from skynet.messages import Phase

        st = self.statuses
        return (len(st) == len(self.ids) and all(m.phase is Phase.DONE for m in st.values())
                and all(m.photo_queue == 0 for m in st.values()))

    async def wait(self, pred, timeout: float, what: str = "condition") -> bool:
        """Until ``pred(statuses)`` holds (True), ``timeout`` s pass or (with
        ``watch_dead``) a child exits (False); progress every 2 s."""
        t0 = time.monotonic()
        while True:
            if pred(self.statuses):
                return True
            now = time.monotonic()
            if now - t0 > timeout:
                self.say(f"timeout: {what} not within {timeout:.0f} s")
                return False
            if now - self._last_say >= 2.0:
                self._last_say = now
                self.say(self.progress_line())
            if self.watch_dead:
                dead = [c.name for c in self.children if not c.alive()]
                if dead:
                    self.say(f"process(es) exited early: {', '.join(dead)}")
                    return False
            if self.on_tick is not None:
                self.on_tick(self)
            await asyncio.sleep(0.25)

    async def wait_phase(self, phase, timeout: float = 300.0, uids=None) -> bool:
        """Until every UAV of ``uids`` (all) reports ``phase``."""
        uids = list(uids or self.ids)
        return await self.wait(lambda st: all(u in st and st[u].phase is phase for u in uids), timeout,
                               f"phase {phase.value}")

    async def wait_done(self, timeout: float | None = None) -> bool:
        """Until the mission completed (sets ``summary['completed']``), within the run's --timeout."""
        left = self.args.timeout - self.elapsed() if timeout is None else timeout
        ok = await self.wait(lambda _st: self.done(), max(left, 0.0), "the mission")
        self.summary["completed"] = ok
        return ok

    async def close(self) -> dict:
        """Stop the watchers, the GCS session and every child; the summary's
        ``exit_codes`` and ``duration_s``."""
        for w in self._watchers:
            w.cancel()
        for w in self._watchers:
            with contextlib.suppress(BaseException):
                await w
        self._watchers = []
        with contextlib.suppress(Exception):
            await self._stack.aclose()
        self.mesh = None
        if "exit_codes" not in self.summary:
            self.say("shutting down")
            self.summary["exit_codes"] = await self.L.stop_all()
        self.summary["duration_s"] = round(self.elapsed(), 1)
        return self.summary


async def fly(args: argparse.Namespace, out: pathlib.Path) -> dict:
    run = LoopbackRun(args, out)
    try:
        await run.start()
        await run.takeoff()
        await run.wait_done()
    finally:
        await run.close()
    return run.summary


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
    from loopback.report import summarise, write_report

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
