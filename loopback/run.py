"""One loopback mission: start every process, take off, follow the phases,
photos and defects, stop everything; the run's summary.

The process order is the gateway (a Zenoh router), the RCU (a Zenoh client
of the router, as over 4G), per UAV a ``skynet sitl`` (unless the autopilot
is external) and then the agents (Zenoh peers connected to the router and
to each other); last this launcher's own GCS session.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import pathlib
import signal
import sys
import time
from collections.abc import Callable
from typing import Any

from sitl.world import World
from skynet import frames, keys, messages
from skynet.mesh import Mesh, QoS
from skynet.messages import Phase
from skynet.mission import load_mission
from skynet.ports import free_ports

from .configs import (
    ARDUPILOT_SITL_PORT,
    ARDUPILOT_SITL_PORT_STEP,
    DEFAULT_AUTOPILOT_URL,
    LOOPBACK_HOST,
    RunConfigs,
    camera_choice,
    external_autopilot_url,
    takeoff_positions,
)
from .processes import Child, Launcher
from .view_child import screenshot_in_flight, start_view

#: Scheduling priority of the SITL processes (root only; else they run at the default).
#: The simulated world must not slow down when the machine is busy: a starved
#: SITL lets its sim time fall behind the others' (physics does not pause),
#: which shows up as formation error and lost separation that no real flight
#: would have.
SIM_NICE = -5
#: The run directory's subdirectories.
RUN_DIRS = ("config", "logs", "rcu", "plan", "world", "photos", "queue", "report")
#: Seconds the RCU and each agent have to report ready (they load the mission, open their links).
RCU_READY_TIMEOUT_S = 120.0
AGENT_READY_TIMEOUT_S = 180.0
SITL_READY_TIMEOUT_S = 60.0
#: ... for this many processes started at once; N at once get N / this times as long
STARTS_PER_DEADLINE = 3
#: Take-off command: tries per UAV and seconds to wait for each reply
#: (the agent answers once its initialisation checks have run).
TAKEOFF_ATTEMPTS = 3
TAKEOFF_REPLY_TIMEOUT_S = 150.0
#: Seconds between two checks of a waited-for condition, and between progress lines.
WAIT_TICK_S = 0.25
PROGRESS_EVERY_S = 2.0
#: Seconds to let a child that is still running exit before it is started again.
RESTART_EXIT_WAIT_S = 30.0
#: Two found defects closer than this (m) are one defect seen in overlapping photos.
SAME_DEFECT_M = 0.2


def autopilot_choice(args: argparse.Namespace) -> tuple[str, str | None]:
    """The built-in SITL's dialect and the agents' backend (None: the agent's default, pymavlink).
    PX4 is flown through MAVSDK (the pymavlink backend flies ArduPilot GUIDED only)."""
    flavour = getattr(args, "autopilot_flavour", "ardupilot") or "ardupilot"
    backend = getattr(args, "backend", None)
    if flavour == "px4" and args.autopilot == "builtin":
        if backend == "pymavlink":
            raise ValueError("--autopilot-flavour px4 with --backend pymavlink: PX4 is flown with --backend mavsdk")
        backend = "mavsdk"
    return flavour, backend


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
    gateway is down; plain mesh only); ``full_mesh``: every agent dials
    every other one (default False: only those started before it, one
    dialler per pair, see RunConfigs.agent_mesh); ``on_tick(run)`` called every
    0.25 s while waiting. ``watch_dead`` (default True) ends a wait when a
    child exited; fault tests that kill children set it to False.
    """

    def __init__(self, args: argparse.Namespace, out: pathlib.Path, *, agent_extra: dict | None = None,
                 env: dict[str, dict[str, str]] | None = None, prefix: dict[str, list[str]] | None = None,
                 endpoints: dict[int, tuple[str, str]] | None = None, listen_host: str = "127.0.0.1",
                 gcs_direct: bool = False, full_mesh: bool = False,
                 on_tick: Callable[[LoopbackRun], None] | None = None) -> None:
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
        self.flavour, self.backend = autopilot_choice(args)
        self.routers = int(getattr(args, "routers", 1) or 1)
        if self.routers not in (1, 2):
            raise ValueError(f"--routers {self.routers}: 1 (the site's gateway) or 2 (and a cloud router for the RCU)")
        if self.routers == 2 and (self.secure or args.emulate_4g):
            raise ValueError("--routers 2 runs a plain mesh on loopback: not with --secure or --emulate-4g")
        if args.autopilot == "external":
            self.external_url(ids[0])  # a bad --autopilot-url template is bad input, before anything starts
        self.configs = RunConfigs(self.out, self.mission, pathlib.Path(args.mission).resolve(), ids,
                                  speedup=args.speedup, seed=args.seed, secure=self.secure,
                                  endpoints=endpoints or {}, listen_host=listen_host, full_mesh=full_mesh,
                                  agent_extra=agent_extra or {}, camera=camera_choice(args))
        self.env = env or {}
        self.prefix = prefix or {}
        self.gcs_direct = gcs_direct
        self.agent_eps: dict[int, str] = {}
        self.on_tick = on_tick
        self.watch_dead = True
        self.quiet = bool(args.json)
        self.launcher = Launcher(self.out / "logs")
        self.t_start = time.monotonic()
        self.statuses: dict[int, messages.UavStatus] = {}
        self.status_t: dict[int, float] = {}  # monotonic receive time of each UAV's newest status
        self.detections = 0
        self.defect_pos: list[tuple[float, float, float]] = []
        self.summary: dict[str, Any] = {"completed": False, "uavs": len(ids)}
        self.mesh: Mesh | None = None
        self._stack = contextlib.AsyncExitStack()
        self._watchers: list[asyncio.Task] = []
        self.view_url: str | None = None
        #: SIGTERM received: the flight stops at the next wait tick
        self.stopping = False
        self._last_say = 0.0

    # ---------------------------------------------------------------- plumbing
    @property
    def children(self) -> list[Child]:
        return self.launcher.children

    def child(self, name: str) -> Child:
        return self.launcher.child(name)

    def say(self, text: str) -> None:
        """A progress line: on stdout, or on stderr when stdout carries the JSON summary."""
        print(text, file=sys.stderr if self.quiet else sys.stdout, flush=True)

    def elapsed(self) -> float:
        return time.monotonic() - self.t_start

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` (SIGKILL) to child ``name``; see :meth:`restart`."""
        self.launcher.kill(name, sig)

    async def restart(self, name: str) -> Child:
        """Start child ``name`` again with its argv (waits for it to be ready)."""
        c = self.child(name)
        if c.alive():
            await asyncio.to_thread(c.popen.wait, RESTART_EXIT_WAIT_S)
        return await self.launcher.restart(name)

    async def stop(self, name: str, timeout: float = 60.0) -> int | None:
        """SIGTERM child ``name`` and wait; its exit code."""
        return await self.launcher.stop(self.child(name), timeout)

    async def _start(self, name: str, argv: list[str], ready: str, timeout: float = 60.0,
                     nice: int | None = None) -> Child:
        return await self.launcher.start(name, argv, ready, timeout, prefix=self.prefix.get(name),
                                         env=self.env.get(name), nice=nice)

    # ---------------------------------------------------------------- phases
    def external_url(self, uid: int) -> str:
        """Where ``--autopilot external`` finds UAV ``uid``'s autopilot (--autopilot-url, --port-base/-step)."""
        a = self.args
        return external_autopilot_url(uid, getattr(a, "autopilot_url", None) or DEFAULT_AUTOPILOT_URL,
                                      getattr(a, "port_base", ARDUPILOT_SITL_PORT),
                                      getattr(a, "port_step", ARDUPILOT_SITL_PORT_STEP))

    async def __aenter__(self) -> LoopbackRun:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def start(self) -> None:
        """Everything up (gateway, rcu, vehicles, agents) and the GCS session open."""
        args, out, ids, cfgs = self.args, self.out, self.ids, self.configs
        for d in RUN_DIRS:
            (out / d).mkdir(parents=True, exist_ok=True)
        if self.secure:
            cfgs.create_certs()
        # every port of the run chosen at once, so that none is chosen twice
        gw_port, uplink_port, cloud_port, *ports = free_ports(3 + 2 * len(ids))
        agent_ports, sitl_ports = ports[:len(ids)], ports[len(ids):]
        self.gw_port, self.agent_ports = gw_port, agent_ports
        self.gw_ep = cfgs.endpoint(cfgs.listen_host, gw_port)
        world = World.from_mission(self.mission, seed=args.seed)
        world.save_ground_truth(out / "world" / "ground_truth.json")

        site_toml, rcu_ep = cfgs.write_site(self.gw_ep, gw_port, args.emulate_4g, uplink_port)
        await self._start("gateway", ["gateway", "--config", str(site_toml)], "gateway ready")
        if self.routers == 2:
            # the RCU behind a second router that federates with the site's gateway
            rcu_ep = cfgs.endpoint(LOOPBACK_HOST, cloud_port)
            cloud_toml = cfgs.write_cloud_router(rcu_ep, cfgs.endpoint(LOOPBACK_HOST, gw_port))
            await self._start("cloud-router", ["gateway", "--config", str(cloud_toml)], "gateway ready")
        rcu_toml = cfgs.write_rcu(rcu_ep)
        await self._start("rcu", ["rcu", "--config", str(rcu_toml)], "rcu ready", timeout=RCU_READY_TIMEOUT_S)
        behind = f" behind a cloud router on {rcu_ep}" if self.routers == 2 else ""
        self.say(f"gateway on {self.gw_ep}; rcu up{behind}; starting {len(ids)} vehicles"
                 + ("; every link mutual TLS with the ACL" if self.secure else ""))

        takeoffs = takeoff_positions(self.mission, len(ids))
        agent_tomls = []
        flavour, backend = self.flavour, self.backend
        # the vehicles start together, then the agents together: N starts share the machine, so
        # each one's deadline grows with N (an interpreter start-up is CPU-bound)
        share = max(1.0, len(ids) / STARTS_PER_DEADLINE)
        sitls = []
        for k, uid in enumerate(ids):
            if args.autopilot == "builtin":
                lat, lon, alt = frames.enu_to_geodetic(takeoffs[k], self.origin)
                sitls.append(self._start(f"sitl-uav{uid}", cfgs.sitl_argv(uid, sitl_ports[k], (lat, lon, alt),
                                                                          flavour),
                                         "sitl", timeout=SITL_READY_TIMEOUT_S * share, nice=SIM_NICE))
                # px4: the SITL sends to the agent's MAVSDK, listening as on PX4 SITL's onboard link
                url = (f"udpin://{LOOPBACK_HOST}:{sitl_ports[k]}" if flavour == "px4"
                       else f"tcp:127.0.0.1:{sitl_ports[k]}")
            else:
                url = self.external_url(uid)
            listen, connect, self.agent_eps[uid] = cfgs.agent_mesh(k, agent_ports, gw_port)
            agent_tomls.append(cfgs.write_agent(uid, url, listen, connect, backend))
        await asyncio.gather(*sitls)
        await asyncio.gather(*(self._start(f"agent-uav{uid}", ["agent", "--config", str(toml)],
                                           f"agent uav{uid} ready", timeout=AGENT_READY_TIMEOUT_S * share)
                               for uid, toml in zip(ids, agent_tomls)))
        if getattr(args, "view", None):
            self.view_url = await start_view(self, args.view)
        self.say("all agents up; commanding take-off")
        gcs = cfgs.gcs_mesh(gw_port, list(self.agent_eps.values()), self.gcs_direct)
        self.mesh = await self._stack.enter_async_context(Mesh.open(gcs))
        self._watchers = [asyncio.create_task(self._watch_status()), asyncio.create_task(self._watch_detections())]
        if self.view_url:
            self._watchers.append(asyncio.create_task(screenshot_in_flight(self)))

    async def _watch_status(self) -> None:
        async with self.mesh.subscribe(keys.uav_status_all(self.site), QoS.CONTROL) as sub:
            async for s in sub:
                with contextlib.suppress(messages.WireError):
                    m = messages.UavStatus.decode(s.payload)
                    if m.uav_id in self.ids:
                        self.statuses[m.uav_id] = m
                        self.status_t[m.uav_id] = time.monotonic()

    async def _watch_detections(self) -> None:
        async with self.mesh.subscribe(keys.detection_all(self.site), QoS.CONTROL) as sub:
            async for s in sub:
                with contextlib.suppress(messages.WireError):
                    d = messages.Detection.decode(s.payload)
                    self.detections += len(d.defects)
                    for df in d.defects:  # one defect seen in overlapping photos counts once
                        p = df.pos_enu_m
                        if all(sum((a - b) ** 2 for a, b in zip(p, q)) > SAME_DEFECT_M ** 2 for q in self.defect_pos):
                            self.defect_pos.append(p)

    async def takeoff(self) -> None:
        """Command every UAV to take off (retried), all at once; RuntimeError if one refuses.

        The commands go out together: each agent answers only once its vehicle accepted the
        take-off, and one after another at 10 UAVs that is minutes of the first ones hovering."""
        replies = await asyncio.gather(*(self._takeoff_one(uid) for uid in self.ids))
        refused = [f"uav{uid} refused takeoff: {reply.message if reply else 'no reply'}"
                   for uid, reply in zip(self.ids, replies) if reply is None or not reply.accepted]
        if refused:
            raise RuntimeError("; ".join(refused))

    async def _takeoff_one(self, uid: int) -> messages.CommandReply | None:
        cmd = messages.Command(sender="gcs", seq=uid, t_ns=time.time_ns(), uav_id=uid,
                               action=messages.CommandAction.TAKEOFF, mission_id=self.mission.id)
        for _attempt in range(TAKEOFF_ATTEMPTS):
            if self.stopping:
                raise asyncio.CancelledError("stopped by a signal")
            try:
                reply = messages.CommandReply.decode(await self.mesh.request(
                    keys.uav_cmd(self.site, uid), cmd.encode(), timeout=TAKEOFF_REPLY_TIMEOUT_S))
            except Exception as exc:  # noqa: BLE001 - retried, then reported
                self.say(f"uav{uid}: takeoff command not acknowledged yet ({exc})")
                continue
            self.say(f"uav{uid}: {reply.message}")
            return reply
        return None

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
        st = self.statuses
        return (len(st) == len(self.ids) and all(m.phase is Phase.DONE for m in st.values())
                and all(m.photo_queue == 0 for m in st.values()))

    async def wait(self, pred: Callable[[dict[int, messages.UavStatus]], bool], timeout: float,
                   what: str = "condition") -> bool:
        """Until ``pred(statuses)`` holds (True), ``timeout`` s pass or (with
        ``watch_dead``) a child exits (False); progress every 2 s."""
        t0 = time.monotonic()
        while True:
            if self.stopping:
                raise asyncio.CancelledError("stopped by a signal")
            if pred(self.statuses):
                return True
            now = time.monotonic()
            if now - t0 > timeout:
                self.say(f"timeout: {what} not within {timeout:.0f} s")
                return False
            if now - self._last_say >= PROGRESS_EVERY_S:
                self._last_say = now
                self.say(self.progress_line())
            if self.watch_dead:
                dead = [c.name for c in self.children if not c.alive()]
                if dead:
                    self.say(f"process(es) exited early: {', '.join(dead)}")
                    return False
            if self.on_tick is not None:
                self.on_tick(self)
            await asyncio.sleep(WAIT_TICK_S)

    async def wait_phase(self, phase: Phase, timeout: float = 300.0, uids: list[int] | None = None) -> bool:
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

    async def close(self) -> dict[str, Any]:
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
            self.summary["exit_codes"] = await self.launcher.stop_all()
        self.summary["duration_s"] = round(self.elapsed(), 1)
        return self.summary


async def fly(args: argparse.Namespace, out: pathlib.Path) -> dict[str, Any]:
    """Start, take off, wait for the mission, stop; the run's summary."""
    run = LoopbackRun(args, out)
    # SIGTERM (systemd, a CI runner, kill) stops the flight as Ctrl-C does: every child stopped, the summary kept
    task = asyncio.current_task()

    def on_sigterm() -> None:
        run.stopping = True   # wait() ends at its next tick should the cancel be absorbed while a link opens
        task.cancel()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, on_sigterm)
    try:
        await run.start()
        await run.takeoff()
        await run.wait_done()
    except asyncio.CancelledError:  # SIGTERM or Ctrl-C: stop everything, keep what was flown
        run.say("stopped by a signal before the mission ended; stopping every process")
        run.summary["error"] = "stopped by a signal"
    finally:
        await run.close()
    return run.summary
