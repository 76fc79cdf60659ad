"""The agent process: wiring of the autopilot link, the mesh, the plan, the
flight policy, commands, photos and the log, under one
:class:`skynet.lifecycle.Lifecycle`.

Critical tasks (their failure ends the process, and systemd restarts it):
telemetry, the control loop, the members' state/status/liveliness
subscriptions, the status publisher and the link monitor. Protected tasks
(a failure is logged, shown in UavStatus.health and retried under
:data:`PHOTO_RETRY`; it never cancels flight control): the camera's capture
loop ("photos") and the photo forwarder ("forwarder").

Shutdown (SIGTERM/SIGINT; a second signal forces the exit): the stop policy
brings an airborne vehicle to ``[failsafe] on_stop`` (hold or land), then
the tasks stop, the links close and the MCAP log is flushed.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import pathlib
import time

from skynet import eventloop, frames, keys, mcaplogging
from skynet.lifecycle import Lifecycle, install_shutdown
from skynet.linkmon import LinkMonitor
from skynet.mcaplog import LogLevel, McapLog
from skynet.mcaptopics import uav_ns, uav_topic
from skynet.mesh import Mesh, MeshConfig, MeshError, QoS
from skynet.messages import Phase
from skynet.plan import Plan
from skynet.sdnotify import Notifier
from skynet.supervision import Supervisor, backoff, never

from . import cpu
from .autopilot.base import AutopilotError, VehicleState
from .camera import flight_nonce
from .camera_companion import CompanionCamera, make_source
from .commands import Commands
from .config import AgentConfig, CameraBackend, OnStop, dial_shortfall
from .forwarder import Forwarder, PhotoQueue
from .neighbours import MIN_HORIZON_STATE_PERIODS, Neighbours, plan_spacing_speed, progress_horizon_s
from .phases import AIRBORNE
from .photos import Photos
from .policy import FlightPolicy
from .steps import Step
from .status import STARTING, health_text, uav_status
from .telemetry import Telemetry
from .ticks import TickClock
from .vehicle import GUIDED_MODE, enu_of, guided, make_autopilot, send_target, set_start_params

log = logging.getLogger("agent")

STALL_REPORT_S = 0.25      # a control tick this late is logged as /agent/stall
MAX_TICK_DT_S = 0.5        # a longer gap between ticks is advanced as this much (s)
#: After a stall (a tick STALL_REPORT_S late: the agent was not running) the telemetry and the members'
#: states that queued meanwhile are old, though they arrive now, so it decides again only on
#: telemetry received this long after (s): the queues drain in
#: milliseconds, and one telemetry period (40 ms at 25 Hz) later the position is the vehicle's own
RESYNC_S = 0.1
FIRST_FIX_TIMEOUT_S = 15.0
FIRST_FIX_POLL_S = 0.1
AIRBORNE_REL_ALT_M = 1.0   # an armed vehicle this high above home at start is flying: rejoin
PLAN_REQUEST_TIMEOUT_S = 30.0
PLAN_RETRY_S = 1.0
#: the photo path's supervised tasks: retried 1 s, 2 s, ... up to every 30 s, never given up
PHOTO_RETRY = backoff(first_s=1.0, factor=2.0, max_s=30.0)


def mono_s() -> float:
    return time.monotonic()


def run_agent(agent: Agent) -> int:
    """Run ``agent`` to its end (skynet.eventloop: on uvloop when it is installed)."""
    return eventloop.run(agent.run())


def plan_answers_authenticated(mesh: MeshConfig) -> bool:
    """Whether only the rcu role can answer ``plan/**``: the mesh's Zenoh config has
    mutual TLS and the ACL (``--secure``; skynet/acl.py grants "answer plan/**" to rcu alone)."""
    try:
        conf = mesh.to_zenoh()
        tls = json.loads(conf.get_json("transport/link/tls"))
        acl = json.loads(conf.get_json("access_control"))
    except Exception:  # a config that cannot even be read authenticates nothing
        return False
    return bool(acl.get("enabled") and tls.get("enable_mtls") and tls.get("root_ca_certificate"))


class Agent:
    def __init__(self, cfg: AgentConfig, *, plan: Plan | None = None) -> None:
        self.cfg = cfg
        self.id = cfg.uav_id
        self.site = cfg.site
        self.plan = plan
        self.stop = asyncio.Event()
        self.notifier = Notifier()
        self.seq = 0
        self.mcap: McapLog | None = None
        self.mesh: Mesh | None = None
        self.ap = None
        self.lc: Lifecycle | None = None
        self.queue: PhotoQueue | None = None
        self.forwarder: Forwarder | None = None
        self.policy: FlightPolicy | None = None
        self.progress_horizon_s: float | None = None
        self.photos: Photos | None = None
        self.commands: Commands | None = None
        self.telemetry: Telemetry | None = None
        self.neighbours = Neighbours(cfg.site, cfg.uav_id, clock=mono_s, event=self.event)
        self.origin: frames.Origin | None = None
        self.flight = flight_nonce()   # fixed for this process: part of every photo_id
        self.rejoined = False
        self._guiding: asyncio.Task | None = None
        self.tick_clock: TickClock | None = None
        self.ticks = 0                 # control ticks run
        self.tick_late_max_s = 0.0     # the latest a tick ran after its period (s), over the whole flight

    # ------------------------------------------------------------------ utils
    def _hdr(self) -> dict:
        self.seq += 1
        return dict(sender=f"uav{self.id}", seq=self.seq, t_ns=time.time_ns())

    def event(self, topic: str, **fields) -> None:
        if self.mcap is not None:
            self.mcap.event(uav_topic(self.id, "agent", topic), fields)

    def drops(self) -> int:
        """Mesh input dropped: malformed or forged member messages and malformed commands."""
        return self.neighbours.drops() + (self.commands.malformed if self.commands else 0)

    def _link_peers(self) -> list[str]:
        return [f"uav{m}" for m in self.policy.members if m != self.id] + ["rcu"]

    async def apply(self, step: Step) -> None:
        """Carry out a flight-policy step: log its transitions, refusals and
        events, then command the autopilot and the camera."""
        pol = self.policy
        for tr in step.transitions:
            log.info("phase %s -> %s (%s)", tr.old.value, tr.new.value, tr.reason)
            self.event("phase", old=tr.old.value, new=tr.new.value, reason=tr.reason, s=pol.s)
            if self.mcap is not None:
                self.mcap.log(LogLevel.INFO, f"agent/uav{self.id}",
                              f"phase {tr.old.value} -> {tr.new.value}: {tr.reason}", time.time_ns())
        for exc in step.refused:
            log.warning("phase change refused: %s", exc)
            self.event("phase_refused", phase=pol.phase.value, message=str(exc))
        for topic, fields in step.events:
            self.event(topic, **fields)
        if step.transitions:
            self._publish_status()
        if step.guided and (self._guiding is None or self._guiding.done()):
            self._guiding = asyncio.ensure_future(guided(self.ap))
        if step.land:
            await self.ap.land()
            pol.landing_sent = True
        if step.target is not None:
            await send_target(self.ap, self.telemetry.state, self.origin, step.target)
        if step.triggers:
            await self.photos.fire(step.triggers)

    # ------------------------------------------------------------ lifecycle
    async def run(self) -> int:
        cfg = self.cfg
        install_shutdown(self.stop)
        cfg.log.dir.mkdir(parents=True, exist_ok=True)
        self.mcap = McapLog(cfg.log.dir / f"agent-uav{self.id}-{time.strftime('%Y%m%dT%H%M%S')}.mcap",
                            recorder=uav_ns(self.id))
        self.neighbours.mcap = self.mcap
        to_log = mcaplogging.attach(self.mcap, f"agent/uav{self.id}")
        try:
            self.queue = PhotoQueue(cfg.photos.queue_dir, cfg.photos.budget_bytes)
            async with Mesh.open(cfg.mesh) as mesh:
                self.mesh = mesh
                token = mesh.token(keys.alive(self.site, "uav", self.id))
                self.ap = make_autopilot(cfg)
                try:
                    await self._start()
                    await self._serve(mesh)
                finally:
                    token.close()
                    await self.ap.close()
        finally:
            mcaplogging.detach(to_log)
            self.mcap.close()
        return 0

    async def _serve(self, mesh: Mesh) -> None:
        async with Lifecycle(f"agent uav{self.id}", notifier=self.notifier, stop=self.stop) as lc:
            self.lc = lc
            cpu.SECTIONS.start()
            lc.critical(self.telemetry.run(self.ap, mesh), "telemetry")
            lc.critical(self.neighbours.run_states(mesh), "state-sub")
            lc.critical(self.neighbours.run_status(mesh), "status-sub")
            lc.critical(self.neighbours.run_alive(mesh), "alive-sub")
            lc.critical(self._control_loop(), "control")
            lc.critical(self._status_loop(), "status")
            lc.protected(self.photos.run, "photos", PHOTO_RETRY, on_change=self._supervisor_changed)
            lc.protected(self.forwarder.run, "forwarder", PHOTO_RETRY, on_change=self._supervisor_changed)
            lc.critical(LinkMonitor(mesh, self.site, f"uav{self.id}", self._link_peers, mcap=self.mcap).run(),
                        "linkmon")
            if self.cfg.flight.autostart and not self.rejoined:
                lc.protected(self.commands.takeoff, "autostart", never(), on_change=self._supervisor_changed)
            mesh.queryable(keys.uav_cmd(self.site, self.id), self.commands.handle)
            lc.ready(f"uav{self.id} {self.policy.phase.value}")
            print(f"agent uav{self.id} ready", flush=True)
            await lc.wait_stop()
            self.notifier.stopping()
            await self._on_stop()
            log.info("control ticks: %d, worst lateness %.1f ms, %d in a telemetry sample's wake-up", self.ticks,
                     self.tick_late_max_s * 1e3, self.tick_clock.with_sample)
            self.event("ticks", ticks=self.ticks, late_max_s=round(self.tick_late_max_s, 4),
                       with_sample=self.tick_clock.with_sample)
            log.info("cpu by section: %s", cpu.SECTIONS.summary())
            self.event("cpu", **cpu.SECTIONS.table())

    def _companion_camera(self, plan: Plan) -> CompanionCamera | None:
        """The camera on this board (``[camera] backend = "companion"``), or None: the autopilot's."""
        cam = self.cfg.camera
        if cam.backend is not CameraBackend.COMPANION:
            return None
        source, lens = make_source(cam, self.id)
        log.info("camera: companion, %s source", cam.source.value)
        return CompanionCamera(cam, source, lens, triggers=plan.uav(self.id).triggers, origin=self.origin,
                               state=lambda: self.telemetry.state)

    async def _start(self) -> None:
        cfg = self.cfg
        if self.plan is None:
            self.plan = await self._fetch_plan()
        plan = self.plan
        # schema (from_json), numbers, times, our uav id and [site_limits]: PlanError -> exit 2
        plan.validate(cfg.site_limits, self.id)
        self.origin = frames.Origin.from_seq(plan.origin)
        self.policy = FlightPolicy(cfg, plan)
        shortfall = dial_shortfall(cfg, self.policy.members)
        if shortfall is not None:
            log.warning("%s", shortfall)
            self.event("mesh_config", warning=shortfall)
        # how long a silent member's progress is presumed (agent/neighbours), in wall s
        spacing_m, speed_mps = plan_spacing_speed(plan)
        horizon_plan_s = progress_horizon_s(spacing_m, plan.uav_radius_m, speed_mps, cfg.autopilot.guided_timeout_s,
                                            cfg.keeper.brake_slew_per_s)
        self.progress_horizon_s = max(horizon_plan_s / cfg.flight.time_scale,
                                      MIN_HORIZON_STATE_PERIODS / cfg.flight.state_rate_hz)
        log.info("a silent member's progress is presumed for %.2f s (closest spacing %.1f m at %.1f m/s)",
                 self.progress_horizon_s, spacing_m, speed_mps)
        self.tick_clock = TickClock(1.0 / cfg.autopilot.target_rate_hz, early=cfg.autopilot.tick_with_telemetry,
                                    clock=mono_s)
        self.telemetry = Telemetry(self.site, self.id, self.origin, rate_hz=cfg.flight.state_rate_hz,
                                   progress=self.policy.progress_out, header=self._hdr, mcap=self.mcap,
                                   on_sample=self.tick_clock.on_sample)
        if self.telemetry.drone_log is not None:
            self.telemetry.drone_log.set_plan(plan)
        self.photos = Photos(cfg.photos, self.queue, self.ap, uav_id=self.id, mission_id=plan.mission_id,
                             flight=self.flight, origin=self.origin, header=self._hdr, attitude=self.telemetry.attitude,
                             changed=self._publish_status, mcap=self.mcap, event=self.event,
                             companion=self._companion_camera(plan))
        self.forwarder = Forwarder(self.queue, self.mesh, self.site, self.id,
                                   timeout_s=cfg.photos.send_timeout_s, on_ack=self.photos.on_ack)
        self.commands = Commands(cfg, self.ap, self.policy, self.origin, apply=self.apply,
                                 own_pos=lambda: self.telemetry.pos_enu_m.copy(), header=self._hdr, clock=mono_s,
                                 event=self.event)
        self.event("plan", mission=plan.mission_id, duration_s=plan.duration_s, members=list(plan.uav_ids),
                   flight=self.flight)
        log.info("flight %s: photo ids %s/%d/%s/N", self.flight, plan.mission_id, self.id, self.flight)
        await self.ap.connect(cfg.autopilot.url, cfg.autopilot.connect_timeout_s)
        log.info("autopilot link up on %s", cfg.autopilot.url)
        await set_start_params(self.ap, cfg)
        st = await self._first_fix(FIRST_FIX_TIMEOUT_S)
        if st is not None and st.armed and st.alt_rel_m > AIRBORNE_REL_ALT_M:
            await self._rejoin(st)

    async def _first_fix(self, timeout_s: float) -> VehicleState | None:
        """The first telemetry with a position (the streams start after our request)."""
        deadline = mono_s() + timeout_s
        while mono_s() < deadline:
            st = self.ap.state
            if st is not None and math.isfinite(st.lat_deg) and math.isfinite(st.alt_rel_m):
                return st
            await asyncio.sleep(FIRST_FIX_POLL_S)
        return self.ap.state

    async def _rejoin(self, st: VehicleState) -> None:
        """Restarted in the air: hold where the vehicle is (GUIDED) until the
        mesh tells which phase and progress to resume (agent/policy)."""
        if st.mode != GUIDED_MODE:
            await guided(self.ap)
        self.rejoined = True
        await self.apply(self.policy.rejoin(mono_s(), enu_of(st, self.origin), st.alt_rel_m))

    async def _fetch_plan(self) -> Plan:
        if self.cfg.site_limits.origin is None:
            log.warning("no [site_limits] in the config: the plan's origin and bounds are not checked")
        if self.cfg.plan_file is not None:
            return Plan.from_json(pathlib.Path(self.cfg.plan_file).read_text())
        key = keys.plan(self.site, self.cfg.mission)
        # with --secure the ACL lets only the rcu role answer plan/**; without it anyone may
        if not plan_answers_authenticated(self.cfg.mesh):
            log.warning("plans on %s are unauthenticated (no mutual TLS + ACL, see docs/security.md): "
                        "any node on the mesh can answer; each plan is still checked against [site_limits]",
                        key)
        deadline = mono_s() + self.cfg.plan_timeout_s
        while True:
            try:
                data = await self.mesh.request(key, None, timeout=PLAN_REQUEST_TIMEOUT_S)
                plan = Plan.from_json(data.decode())
                log.info("plan %s fetched from the RCU (%.0f s)", key, plan.duration_s)
                return plan
            except MeshError as exc:
                if mono_s() > deadline:
                    raise RuntimeError(f"no plan on {key}: {exc}") from None
                log.info("waiting for the plan on %s (%s)", key, exc)
                await asyncio.sleep(PLAN_RETRY_S)

    async def _on_stop(self) -> None:
        """The stop policy: an airborne vehicle holds or lands before the agent exits."""
        st = self.telemetry.state
        pol = self.policy
        if st is None or not st.armed or pol.phase not in AIRBORNE:
            return
        try:
            if self.cfg.failsafe.on_stop is OnStop.LAND:
                await self.ap.land()
                await self.apply(pol.land(mono_s(), Phase.LAND, "agent stopping: land", sent=True))
            else:
                await self.ap.hold()
                await self.apply(pol.hold(mono_s(), self.telemetry.pos_enu_m, None, "agent stopping: hold"))
        except AutopilotError as exc:
            log.error("could not make the vehicle safe on stop: %s", exc)

    # ---------------------------------------------------------------- status
    def _supervisor_changed(self, sup: Supervisor) -> None:
        self._publish_status()

    def health(self) -> str:
        if self.lc is None:
            return STARTING
        return health_text(self.policy.failsafe_reasons, self.photos.note(), self.lc.problems())

    def _publish_status(self) -> None:
        if self.mesh is None:
            return
        msg = uav_status(self._hdr(), self.id, self.policy, health=self.health(), drops=self.drops(),
                         queue=self.queue, photos=self.photos, forwarder=self.forwarder)
        data = msg.encode()
        key = keys.uav_status(self.site, self.id)
        try:
            self.mesh.put(key, data, QoS.CONTROL)
        except MeshError:
            return
        if self.mcap is not None:
            self.mcap.raw(key, data, msg.t_ns)

    async def _status_loop(self) -> None:
        while True:
            self._publish_status()
            self.notifier.status(f"uav{self.id} {self.policy.phase.value} s={self.policy.s:.1f} "
                                 f"queue={len(self.queue)} tick_late_max={self.tick_late_max_s * 1e3:.0f}ms")
            await asyncio.sleep(1.0 / self.cfg.flight.status_rate_hz)

    # -------------------------------------------------------------- control
    async def _control_loop(self) -> None:
        # one tick per target period on a fixed grid (agent/ticks): the stream keeps target_rate_hz
        # whatever a tick's own work takes; a tick may come early, in a telemetry sample's wake-up
        resync_from = 0.0      # decide only on telemetry received after this (monotonic s)
        while True:
            now, dt, late, _ = await self.tick_clock.next()
            self.ticks += 1
            self.tick_late_max_s = max(self.tick_late_max_s, late)
            if late > STALL_REPORT_S:
                # the event loop did not run (CPU starvation, a blocking call): the
                # vehicle flew on its last target meanwhile; logged so that a
                # report's odd track can be traced
                self.event("stall", late_s=round(late, 3), phase=self.policy.phase.value)
                # what waited in the sockets and queues while we did not run is history: no decision
                # on it (a hold point taken from it would fly the vehicle back to where it was)
                resync_from = now + RESYNC_S
            t0 = cpu.now_ns()
            self.neighbours.poll_states()   # the members' states that arrived since the last tick
            cpu.SECTIONS.add("tick.poll", t0)
            own = self.telemetry.own()
            if own is None or own.t_meas_s < resync_from:
                continue
            t0 = cpu.now_ns()
            section = f"tick.policy.{self.policy.phase.value}"
            picture = self.neighbours.picture(now, self.cfg.failsafe.stale_s, self.progress_horizon_s)
            step = self.policy.tick(now, min(dt, MAX_TICK_DT_S), own, picture)
            cpu.SECTIONS.add(section, t0)
            t0 = cpu.now_ns()
            try:
                await self.apply(step)
            except AutopilotError as exc:
                log.warning("control tick: %s", exc)
            cpu.SECTIONS.add("tick.apply", t0)
