"""The agent process: thin wiring of the autopilot link, the mesh, the plan,
formation keeping, the initialisation checks, failsafes, photos and the log.

One ``asyncio.TaskGroup`` holds every component (STYLE 6). Shutdown is an
``asyncio.Event`` set by SIGTERM/SIGINT (STYLE 7): stop inputs, bring the
vehicle to the ``on_stop`` state (hold or land), flush the MCAP log, close
the links; a second signal forces exit. systemd is told READY, WATCHDOG and
STOPPING over $NOTIFY_SOCKET.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import logging
import math
import pathlib
import sys
import time

import numpy as np

from skynet import frames, keys, messages
from skynet.mcaplog import LogLevel, McapLog
from skynet.lifecycle import install_shutdown
from skynet.linkmon import LinkMonitor
from skynet.mesh import Mesh, MeshError, QoS
from skynet.messages import CommandAction, Phase
from skynet.sdnotify import Notifier

from . import failsafe, initcheck, keeper
from .autopilot.base import AutopilotError, CommandRefused, NotConnected, PhotoCaptured, VehicleState
from .camera import photo_from_capture
from .config import AgentConfig, Backend, OnStop, VehicleFailsafe
from .forwarder import Forwarder, PhotoQueue, QueueFull
from .mission import AIRBORNE, PhaseError, PhaseMachine

log = logging.getLogger("agent")

_FS_GCS = {VehicleFailsafe.BRAKE: 7, VehicleFailsafe.LAND: 5, VehicleFailsafe.RTL: 1}
STALL_REPORT_S = 0.25  # a control tick this late is logged as /agent/stall


def mono_s() -> float:
    return time.monotonic()


@dataclasses.dataclass(slots=True)
class Neighbour:
    state: messages.UavState | None = None
    seen_s: float | None = None
    status: messages.UavStatus | None = None
    status_seen_s: float | None = None
    alive: bool = False


class Agent:
    def __init__(self, cfg: AgentConfig, *, plan=None) -> None:
        self.cfg = cfg
        self.id = cfg.uav_id
        self.site = cfg.site
        self.plan = plan
        self.phases = PhaseMachine()
        self.hold_cause: str | None = None
        self.neighbours: dict[int, Neighbour] = {}
        self.lost_since: dict[int, float] = {}
        self.dropped_members: set[int] = set()
        self.s = 0.0
        self.rate = 0.0
        self.err_m = 0.0
        self.c_i = 1
        self.at_slot = False
        self.hold_point: np.ndarray | None = None
        self.pos_enu: np.ndarray = np.full(3, np.nan)
        self.vel_enu: np.ndarray = np.zeros(3)
        self.vstate: VehicleState | None = None
        self.seq = 0
        self.bad_input = 0
        self.forged = 0
        self._member_subs: list = []  # skynet.mesh.Subscription (their .rejected count as bad input)
        self.capture_enabled = cfg.photos.capture
        self.health = "starting"
        self.next_trigger = 0
        self.photo_index = 0
        self.photos_captured = 0
        self.pending_captures: dict[int, tuple[float, int]] = {}
        self.stop = asyncio.Event()
        self.notifier = Notifier()
        self.landing_sent = False
        self.takeoff_alt = 0.0
        self.mcap: McapLog | None = None
        self.ap = None
        self.mesh: Mesh | None = None
        self.queue: PhotoQueue | None = None
        self.forwarder: Forwarder | None = None
        self.origin: frames.Origin | None = None
        self._routes = None
        self.rejoin_since = 0.0
        self._guiding = False
        self.s_hist: collections.deque[tuple[float, float]] = collections.deque(maxlen=40)

    # ------------------------------------------------------------------ utils
    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def drops(self) -> int:
        """Mesh input dropped: malformed (refused before or at decoding) and forged."""
        return self.bad_input + self.forged + sum(sub.rejected for sub in self._member_subs)

    def _hdr(self) -> dict:
        return dict(sender=f"uav{self.id}", seq=self._next_seq(), t_ns=time.time_ns())

    def event(self, topic: str, **fields) -> None:
        if self.mcap is not None:
            self.mcap.event(f"/agent/{topic}", fields)

    def set_phase(self, new: Phase, reason: str) -> None:
        try:
            tr = self.phases.go(new, mono_s(), reason)
        except PhaseError as exc:
            log.warning("%s", exc)
            return
        if tr is not None:
            if tr.new not in (Phase.FORMATION, Phase.HOLD):
                self.rate = 0.0  # whatever comes next starts the reference from rest
            log.info("phase %s -> %s (%s)", tr.old.value, tr.new.value, reason)
            self.event("phase", old=tr.old.value, new=tr.new.value, reason=reason, s=self.s)
            if self.mcap is not None:
                self.mcap.log(LogLevel.INFO, "phase", f"{tr.old.value} -> {tr.new.value}: {reason}", time.time_ns())
            self._publish_status()

    @property
    def members(self) -> tuple[int, ...]:
        base = self.cfg.members or tuple(self.plan.uav_ids) if self.plan is not None else self.cfg.members
        return tuple(m for m in base if m not in self.dropped_members)

    def _link_peers(self) -> list[str]:
        return [f"uav{m}" for m in self.members if m != self.id] + ["rcu"]

    def fresh(self, now_s: float) -> dict[int, Neighbour]:
        return {m: n for m, n in self.neighbours.items()
                if m in self.members and n.seen_s is not None and now_s - n.seen_s <= self.cfg.failsafe.stale_s}

    def enu_of(self, st: VehicleState) -> np.ndarray:
        return frames.geodetic_to_enu(st.lat_deg, st.lon_deg, st.alt_m, self.origin)

    async def send_target(self, pos_enu: np.ndarray, vel_enu: np.ndarray | None, yaw_enu: float | None) -> None:
        st = self.vstate
        if st is None or st.home is None:
            return
        lat, lon, alt = frames.enu_to_geodetic(pos_enu, self.origin)
        rel_alt = float(alt - st.home[2])
        vel_ned = None if vel_enu is None else tuple(float(x) for x in frames.enu_to_ned(vel_enu))
        heading = None if yaw_enu is None else float(frames.yaw_enu_to_heading(yaw_enu))
        try:
            await self.ap.set_target(float(lat), float(lon), rel_alt, vel_ned, heading)
        except NotConnected:
            pass

    # ------------------------------------------------------------ lifecycle
    async def run(self) -> int:
        cfg = self.cfg
        install_shutdown(self.stop)
        cfg.log.dir.mkdir(parents=True, exist_ok=True)
        self.mcap = McapLog(cfg.log.dir / f"agent-uav{self.id}-{time.strftime('%Y%m%dT%H%M%S')}.mcap")
        try:
            self.queue = PhotoQueue(cfg.photos.queue_dir, cfg.photos.budget_bytes)
            async with Mesh.open(cfg.mesh) as mesh:
                self.mesh = mesh
                self.forwarder = Forwarder(self.queue, mesh, self.site, self.id,
                                           timeout_s=cfg.photos.send_timeout_s, on_ack=self._on_photo_ack)
                token = mesh.token(keys.alive(self.site, "uav", self.id))
                self.ap = make_autopilot(cfg)
                try:
                    await self._start()
                    async with asyncio.TaskGroup() as tg:
                        tasks = [
                            tg.create_task(self._telemetry_loop(), name="telemetry"),
                            tg.create_task(self._state_sub(), name="state-sub"),
                            tg.create_task(self._status_sub(), name="status-sub"),
                            tg.create_task(self._alive_sub(), name="alive-sub"),
                            tg.create_task(self._control_loop(), name="control"),
                            tg.create_task(self._status_loop(), name="status"),
                            tg.create_task(self._photo_loop(), name="photos"),
                            tg.create_task(self.forwarder.run(), name="forwarder"),
                            tg.create_task(self._watchdog_loop(), name="watchdog"),
                            tg.create_task(LinkMonitor(mesh, self.site, f"uav{self.id}", self._link_peers,
                                                       mcap=self.mcap).run(), name="linkmon"),
                        ]
                        mesh.queryable(keys.uav_cmd(self.site, self.id), self._on_command)
                        self.health = "ok"
                        self.notifier.ready(f"uav{self.id} {self.phases.phase.value}")
                        print(f"agent uav{self.id} ready", flush=True)
                        await self.stop.wait()
                        self.notifier.stopping()
                        await self._on_stop()
                        for t in tasks:
                            t.cancel()
                finally:
                    token.close()
                    await self.ap.close()
        finally:
            if self.mcap is not None:
                self.mcap.close()
        return 0

    async def _start(self) -> None:
        cfg = self.cfg
        if self.plan is None:
            self.plan = await self._fetch_plan()
        self.origin = frames.Origin.from_seq(self.plan.origin)
        inf = float("inf")
        self.bounds = (getattr(self.plan, "bounds_min", None) or (-inf, -inf, -inf),
                       getattr(self.plan, "bounds_max", None) or (inf, inf, inf))
        self.uav_radius_m = float(getattr(self.plan, "uav_radius_m", 0.5))
        if self.id not in self.plan.uav_ids:
            raise RuntimeError(f"uav{self.id} has no trajectory in plan {self.plan.mission_id}")
        self.event("plan", mission=self.plan.mission_id, duration_s=self.plan.duration_s,
                   members=list(self.plan.uav_ids))
        await self.ap.connect(cfg.autopilot.url, cfg.autopilot.connect_timeout_s)
        log.info("autopilot link up on %s", cfg.autopilot.url)
        if cfg.autopilot.vehicle_failsafe is not VehicleFailsafe.KEEP and hasattr(self.ap, "set_param"):
            with contextlib.suppress(AutopilotError):
                await self.ap.set_param("FS_GCS_ENABLE", _FS_GCS[cfg.autopilot.vehicle_failsafe])
                await self.ap.set_param("FS_GCS_TIMEOUT", cfg.autopilot.gcs_timeout_s)
        if hasattr(self.ap, "set_param"):
            # a velocity target outlives a dead agent by GUID_TIMEOUT: at 3 m/s the
            # default 3 s is 9 m of coasting; we stream targets at 20 Hz
            with contextlib.suppress(AutopilotError):
                await self.ap.set_param("GUID_TIMEOUT", cfg.autopilot.guided_timeout_s)
        st = await self._first_fix(15.0)
        if st is not None and st.armed and st.rel_alt_m > 1.0:
            await self._rejoin(st)
        elif cfg.flight.autostart:
            asyncio.get_running_loop().call_soon(lambda: asyncio.ensure_future(self._takeoff()))

    async def _first_fix(self, timeout_s: float) -> VehicleState | None:
        """The first telemetry with a position (the streams start after our request)."""
        deadline = mono_s() + timeout_s
        while mono_s() < deadline:
            st = self.ap.state
            if st is not None and math.isfinite(st.lat_deg) and math.isfinite(st.rel_alt_m):
                return st
            await asyncio.sleep(0.1)
        return self.ap.state

    async def _rejoin(self, st: VehicleState) -> None:
        """Restarted in the air: hold where the vehicle is (GUIDED), until the
        mesh tells which phase and progress to resume (:meth:`_rejoin_tick`)."""
        if st.mode != "GUIDED":
            with contextlib.suppress(AutopilotError):
                await self.ap.set_mode("GUIDED")
        self.takeoff_alt = st.rel_alt_m
        self.hold_point = self.enu_of(st)
        self.hold_cause = "rejoin"
        self.rejoin_since = mono_s()
        self.phases.phase = Phase.TAKEOFF  # airborne; HOLD needs a phase to interrupt
        self.set_phase(Phase.HOLD, "restarted in the air: holding until the mesh is heard")

    async def _guided_again(self) -> None:
        try:
            with contextlib.suppress(AutopilotError):
                await self.ap.set_mode("GUIDED")
        finally:
            self._guiding = False

    def _progress_out(self) -> float:
        # before take-off, and a restarted agent until it rejoins, has no progress: -1
        # ("unknown"), so that the others do not adopt its s = 0 (they read >= 0 only)
        unknown = self.hold_cause == "rejoin" or self.phases.phase is Phase.PREFLIGHT
        return -1.0 if unknown else float(self.s)

    def _rejoin_tick(self, now: float) -> None:
        st = self.ap.state
        if st is not None and st.mode == "BRAKE":
            # our own companion-link failsafe braked the vehicle while we were dead
            if not self._guiding:
                self._guiding = True
                asyncio.ensure_future(self._guided_again())
            return
        if now - self.rejoin_since < 1.5:
            return  # the failsafe may report BRAKE just after we reconnected
        others = {m: n for m, n in self.fresh(now).items()
                  if n.status is not None and n.state.progress_s >= 0.0}
        expected = [m for m in self.members if m != self.id]
        if len(others) < len(expected) and now - self.rejoin_since < 10.0:
            return  # give every member a chance to be heard
        if not others:
            return  # nobody to take the phase from: keep holding (safe)
        phases = {n.status.phase for n in others.values()}
        self.s = keeper.rejoin_progress([n.state.progress_s for n in others.values()], 0.0)
        new = Phase.INITIALISE if Phase.INITIALISE in phases and self.s == 0.0 else Phase.FORMATION
        self.hold_cause = None
        self.phases.resume_to = None
        self.phases.phase = Phase.HOLD
        self.hold_point = None
        # the photos before s were taken by our previous run (and wait in the disk queue)
        self.next_trigger = sum(1 for t in self.plan.uav(self.id).triggers if t.t_s <= self.s)
        self.set_phase(new, f"restarted in the air; resumed {new.value} at s={self.s:.1f} from the mesh")

    async def _fetch_plan(self):
        from skynet.plan import Plan

        if self.cfg.plan_file is not None:
            return Plan.from_json(pathlib.Path(self.cfg.plan_file).read_text())
        key = keys.plan(self.site, self.cfg.mission)
        deadline = mono_s() + self.cfg.plan_timeout_s
        while True:
            try:
                data = await self.mesh.request(key, None, timeout=30.0)
                plan = Plan.from_json(data.decode())
                log.info("plan %s fetched from the RCU (%.0f s)", key, plan.duration_s)
                return plan
            except MeshError as exc:
                if mono_s() > deadline:
                    raise RuntimeError(f"no plan on {key}: {exc}") from None
                log.info("waiting for the plan on %s (%s)", key, exc)
                await asyncio.sleep(1.0)

    async def _on_stop(self) -> None:
        st = self.vstate
        if st is None or not st.armed or self.phases.phase not in AIRBORNE:
            return
        try:
            if self.cfg.failsafe.on_stop is OnStop.LAND:
                await self.ap.land()
                self.set_phase(Phase.LAND, "agent stopping: land")
            else:
                await self.ap.hold()
                self.set_phase(Phase.HOLD, "agent stopping: hold")
        except AutopilotError as exc:
            log.error("could not make the vehicle safe on stop: %s", exc)

    async def _watchdog_loop(self) -> None:
        interval = Notifier.watchdog_interval_s() or 5.0
        while True:
            self.notifier.watchdog()
            await asyncio.sleep(interval)

    # ------------------------------------------------------------- telemetry
    async def _telemetry_loop(self) -> None:
        pub = self.mesh.publisher(keys.uav_state(self.site, self.id), QoS.STATE)
        period = 1.0 / self.cfg.flight.state_rate_hz
        last = 0.0
        async for st in self.ap.telemetry():
            self.vstate = st
            if not math.isfinite(st.lat_deg):
                continue
            self.pos_enu = self.enu_of(st)
            self.vel_enu = frames.ned_to_enu(st.vel_ned_mps)
            now = mono_s()
            if now - last < 0.8 * period:  # telemetry jitter must not halve the rate
                continue
            last = now
            msg = messages.UavState(
                **self._hdr(), uav_id=self.id, pos_enu_m=tuple(float(x) for x in self.pos_enu),
                lat_deg=st.lat_deg, lon_deg=st.lon_deg, alt_m=st.alt_m,
                vel_enu_mps=tuple(float(x) for x in self.vel_enu), att_rpy_rad=st.att_rpy_rad,
                mode=st.mode, armed=st.armed, battery_pct=max(st.battery_pct, -1.0),
                battery_v=st.battery_v, progress_s=self._progress_out(), mono_ns=time.monotonic_ns())
            data = msg.encode()
            pub.put(data)
            if self.mcap is not None:
                self.mcap.raw(keys.uav_state(self.site, self.id), data, msg.t_ns)
                self.mcap.location_fix(f"/uav{self.id}/fix", msg.t_ns, st.lat_deg, st.lon_deg, st.alt_m)

    async def _member_msgs(self, key: str, qos: QoS, cls):
        """The other members' messages of one kind, checked: malformed ones are
        refused unread (Message.plausible) or counted in bad_input, ones whose
        key, uav_id and sender disagree in forged (see drops()); every accepted
        one is logged raw."""
        # plausible(): garbage is refused on Zenoh's thread, so that a flood on a
        # member's key cannot displace its real state pending there (newest only)
        async with self.mesh.subscribe(key, qos, prefilter=cls.plausible) as sub:
            self._member_subs.append(sub)
            async for s in sub:
                try:
                    k = keys.parse(s.key)
                    msg = cls.decode(s.payload)
                except (messages.WireError, keys.KeyExprError):
                    self.bad_input += 1
                    continue
                if k.uav_id != msg.uav_id or msg.sender != f"uav{msg.uav_id}":
                    self.forged += 1
                    continue
                if msg.uav_id == self.id:
                    continue
                if self.mcap is not None:
                    self.mcap.raw(s.key, s.payload, s.t_ns)
                yield msg

    async def _state_sub(self) -> None:
        async for msg in self._member_msgs(keys.uav_state_all(self.site), QoS.STATE, messages.UavState):
            n = self.neighbours.setdefault(msg.uav_id, Neighbour())
            if n.state is not None and msg.seq <= n.state.seq and msg.t_ns <= n.state.t_ns:
                continue  # replayed or reordered
            n.state, n.seen_s = msg, mono_s()

    async def _status_sub(self) -> None:
        async for msg in self._member_msgs(keys.uav_status_all(self.site), QoS.CONTROL, messages.UavStatus):
            n = self.neighbours.setdefault(msg.uav_id, Neighbour())
            n.status, n.status_seen_s = msg, mono_s()

    async def _alive_sub(self) -> None:
        async for ev in self.mesh.liveliness(keys.alive_all(self.site, "uav")):
            try:
                uid = int(keys.parse(ev.key).ident)
            except (keys.KeyExprError, ValueError, TypeError):
                continue
            if uid == self.id:
                continue
            self.neighbours.setdefault(uid, Neighbour()).alive = ev.alive
            self.event("liveliness", uav=uid, alive=ev.alive)

    def _publish_status(self) -> None:
        if self.mesh is None:
            return
        q = self.queue
        msg = messages.UavStatus(
            **self._hdr(), uav_id=self.id, phase=self.phases.phase, formation_err_m=float(self.err_m),
            c_i=self.c_i, health=self.health[:256], photo_queue=len(q) if q else 0,
            photo_queue_bytes=q.bytes if q else 0, drops=self.drops(),
            capture_enabled=self.capture_enabled, mission_id=self.plan.mission_id if self.plan else "",
            at_slot=self.at_slot, progress_s=float(self.s), photos_captured=self.photos_captured,
            photos_acked=self.forwarder.acked if self.forwarder else 0)
        data = msg.encode()
        try:
            self.mesh.put(keys.uav_status(self.site, self.id), data, QoS.CONTROL)
        except MeshError:
            return
        if self.mcap is not None:
            self.mcap.raw(keys.uav_status(self.site, self.id), data, msg.t_ns)

    async def _status_loop(self) -> None:
        while True:
            self._publish_status()
            self.notifier.status(f"uav{self.id} {self.phases.phase.value} s={self.s:.1f} queue={len(self.queue)}")
            await asyncio.sleep(1.0 / self.cfg.flight.status_rate_hz)

    # ------------------------------------------------------------- commands
    async def _on_command(self, key: str, payload: bytes | None) -> bytes:
        def reply(action: CommandAction, ok: bool, result: int, text: str) -> bytes:
            self.event("command", action=action.value, accepted=ok, result=result, message=text)
            return messages.CommandReply(**self._hdr(), uav_id=self.id, action=action, accepted=ok,
                                         result=result, message=text[:512]).encode()

        try:
            cmd = messages.Command.decode(payload or b"")
        except messages.WireError as exc:
            self.bad_input += 1
            return messages.CommandReply(**self._hdr(), uav_id=self.id, action=CommandAction.HOLD, accepted=False,
                                         result=-1, message=f"malformed command: {exc}").encode()
        if cmd.uav_id != self.id:
            return reply(cmd.action, False, -1, f"command for uav{cmd.uav_id} sent to uav{self.id}")
        try:
            text = await self._execute(cmd)
        except CommandRefused as exc:
            return reply(cmd.action, False, exc.result, str(exc))
        except (AutopilotError, PhaseError, TimeoutError) as exc:
            return reply(cmd.action, False, -1, str(exc))
        return reply(cmd.action, True, 0, text)

    async def _execute(self, cmd: messages.Command) -> str:
        a, ph = cmd.action, self.phases.phase
        if a is CommandAction.TAKEOFF:
            if ph not in (Phase.PREFLIGHT, Phase.DONE):
                raise PhaseError(f"takeoff refused in phase {ph.value}")
            await self._takeoff(cmd.alt_m or None)
            return f"airborne to {self.takeoff_alt:.1f} m"
        if a is CommandAction.START:
            if ph is Phase.PREFLIGHT:
                await self._takeoff(cmd.alt_m or None)
                return "taking off; formation starts when all members are at their slots"
            if ph is Phase.INITIALISE:
                self._start_formation("start command")
                return "formation started"
            raise PhaseError(f"start refused in phase {ph.value}")
        if a is CommandAction.HOLD:
            if ph not in AIRBORNE:
                raise PhaseError(f"hold refused in phase {ph.value}")
            await self.ap.hold()
            self.hold_point = self.pos_enu.copy()
            self.hold_cause = "command"
            self.set_phase(Phase.HOLD, "hold command")
            return "holding"
        if a is CommandAction.RESUME:
            if ph is not Phase.HOLD:
                raise PhaseError(f"resume refused in phase {ph.value}")
            self.hold_cause = None
            self.phases.resume(mono_s(), "resume command")
            self.set_phase(self.phases.phase, "resume command")
            return f"resumed {self.phases.phase.value}"
        if a is CommandAction.LAND:
            await self.ap.land()
            self.landing_sent = True
            self.set_phase(Phase.LAND, "land command")
            return "landing"
        if a is CommandAction.ABORT:
            await self.ap.land()
            self.landing_sent = True
            self.set_phase(Phase.ABORT, "abort command")
            return "aborted: landing"
        raise PhaseError(f"unknown action {a}")

    async def _takeoff(self, alt_m: float | None = None) -> None:
        cfg = self.cfg
        ids, routes, *_ = self._transfer()
        layer = routes[ids.index(self.id)][0]  # transfer altitude layer (agent/initcheck)
        st = await self.ap.wait_ready(cfg.autopilot.ready_timeout_s)
        ground = self.enu_of(st)
        alt = alt_m or cfg.flight.takeoff_alt_m or float(layer[2] - ground[2])
        self.takeoff_alt = max(alt, 2.0)
        self.set_phase(Phase.TAKEOFF, "takeoff")
        try:
            await self.ap.arm(cfg.autopilot.arm_timeout_s)
            await self.ap.takeoff(self.takeoff_alt)  # within DISARM_DELAY of arming
        except AutopilotError:
            self.phases.phase = Phase.PREFLIGHT
            self.set_phase(Phase.PREFLIGHT, "takeoff refused")
            raise
        self.event("takeoff", alt_m=self.takeoff_alt)

    def _start_formation(self, reason: str) -> None:
        self.s = 0.0
        self.s_hist.clear()
        self.rate = 0.0  # the reference accelerates from rest (keeper rate slew)
        self.set_phase(Phase.FORMATION, reason)

    # -------------------------------------------------------------- control
    async def _control_loop(self) -> None:
        period = 1.0 / self.cfg.autopilot.target_rate_hz
        last = mono_s()
        while True:
            await asyncio.sleep(period)
            now = mono_s()
            dt, last = now - last, now
            if dt > period + STALL_REPORT_S:
                # the event loop did not run (CPU starvation, a blocking call): the
                # vehicle flew on its last target meanwhile; logged so that a
                # report's odd track can be traced
                self.event("stall", late_s=round(dt - period, 3), phase=self.phases.phase.value)
            if self.vstate is None or self.plan is None:
                continue
            try:
                await self._tick(now, min(dt, 0.5))
            except AutopilotError as exc:
                log.warning("control tick: %s", exc)

    def _check_failsafes(self, now: float) -> None:
        ph = self.phases.phase
        if ph not in (Phase.INITIALISE, Phase.FORMATION, Phase.HOLD):
            return
        ns = self.neighbours
        for m in self.members:
            if m == self.id:
                continue
            n = ns.get(m)
            bad = n is None or n.seen_s is None or now - n.seen_s > self.cfg.failsafe.stale_s or not n.alive
            if bad:
                self.lost_since.setdefault(m, now)
            else:
                self.lost_since.pop(m, None)
        v = failsafe.evaluate(
            now_s=now, members=self.members, self_id=self.id,
            last_seen_s={m: n.seen_s for m, n in ns.items() if n.seen_s is not None},
            alive={m: n.alive for m, n in ns.items()}, lost_since_s=self.lost_since,
            battery_pct=self.vstate.battery_pct, pos_enu_m=self.pos_enu,
            bounds_min=self.bounds[0], bounds_max=self.bounds[1], cfg=self.cfg.failsafe)
        for m in v.dropped:
            if m not in self.dropped_members:
                self.dropped_members.add(m)
                self.event("failsafe", rule="neighbour_lost", uav=m, action="continue without it")
                log.warning("uav%d lost for good: continuing with %s", m, self.members)
        if v.action is failsafe.FailsafeAction.LAND and ph is not Phase.LAND:
            self.event("failsafe", action="land", reasons=list(v.reasons))
            self.set_phase(Phase.LAND, "; ".join(v.reasons))
        elif v.action is failsafe.FailsafeAction.HOLD and ph is not Phase.HOLD:
            self.event("failsafe", action="hold", reasons=list(v.reasons))
            self.hold_point = self.pos_enu.copy()
            self.hold_cause = "failsafe"
            self.set_phase(Phase.HOLD, "; ".join(v.reasons))
        elif v.action is failsafe.FailsafeAction.NONE and ph is Phase.HOLD and self.hold_cause == "failsafe":
            self.hold_cause = None
            tr = self.phases.resume(now, "failsafe cleared")
            if tr is not None:
                self.event("phase", old=tr.old.value, new=tr.new.value, reason="failsafe cleared", s=self.s)
                log.info("failsafe cleared: resuming %s", tr.new.value)
                if tr.new is Phase.FORMATION:  # everyone held: rejoin the slowest progress
                    others = self.fresh(now)
                    self.s = min([self.s, *[n.state.progress_s for n in others.values()
                                            if n.state.progress_s >= 0.0]])
                self._publish_status()
        # the failsafe verdict must not hide a stopped camera (queue or disk full)
        notes = [*v.reasons, *(["photo queue full: capture stopped"]
                              if self.cfg.photos.capture and not self.capture_enabled else [])]
        self.health = "; ".join(notes) if notes else "ok"

    async def _tick(self, now: float, dt: float) -> None:
        self._check_failsafes(now)
        ph = self.phases.phase
        st = self.vstate
        if ph is Phase.TAKEOFF:
            if st.rel_alt_m >= self.takeoff_alt - 0.5:
                self.set_phase(Phase.INITIALISE, f"reached {st.rel_alt_m:.1f} m")
        elif ph is Phase.INITIALISE:
            await self._initialise_tick(now)
        elif ph is Phase.FORMATION:
            await self._formation_tick(now, dt)
        elif ph is Phase.HOLD:
            if self.hold_cause == "rejoin":
                self._rejoin_tick(now)
            elif self.phases.resume_to is Phase.FORMATION:
                # brake along the path, every member alike: the shape is kept while
                # stopping (a hold point here would stop each vehicle dead, and they
                # would overshoot by metres in different places)
                await self._formation_tick(now, dt, braking=True)
                return
            if self.hold_point is None:
                self.hold_point = self.pos_enu.copy()
            await self.send_target(self.hold_point, np.zeros(3), None)
        elif ph in (Phase.LAND, Phase.ABORT):
            if not self.landing_sent:
                await self.ap.land()
                self.landing_sent = True
            if not st.armed:
                self.set_phase(Phase.DONE, "landed and disarmed")

    def _transfer(self):
        """Transfer routes, speeds and priority ranks of all members, computed
        once from the plan (take-offs and slots), identically on every agent."""
        if self._routes is None:
            ids = list(self.plan.uav_ids)
            takeoffs = np.array([self.plan.uav(m).takeoff for m in ids], float)
            slots = np.array([self.plan.reference(m, 0.0)[0] for m in ids], float)
            params = initcheck.InitParams(r_q_m=self.uav_radius_m, margin_m=1.0,
                                          arrive_tol_m=self.cfg.flight.slot_tolerance_m)
            routes, _ = initcheck.layered_routes(takeoffs, slots, params)
            speeds = np.full(len(ids), self.cfg.flight.transfer_speed_mps)
            rank = initcheck.priority_order(routes, speeds)
            self._routes = (ids, routes, speeds, rank, params)
        return self._routes

    async def _initialise_tick(self, now: float) -> None:
        """Fly to the formation slot along the transfer route, under the
        crossing/conflict/deadlock checks (Fig. 4.3; agent/initcheck)."""
        ids, routes, speeds, rank, params = self._transfer()
        fresh = self.fresh(now)
        n = len(ids)
        pos = np.zeros((n, 3))
        active = np.zeros(n, bool)
        moving = np.zeros(n, bool)
        for k, m in enumerate(ids):
            if m == self.id:
                pos[k], active[k], moving[k] = self.pos_enu, True, self.c_i == 1 and not self.at_slot
            elif m in fresh:
                nb = fresh[m]
                pos[k], active[k] = nb.state.pos_enu_m, m in self.members
                ph = nb.status.phase if nb.status is not None else None
                moving[k] = (nb.status is not None and nb.status.c_i == 1 and ph is Phase.INITIALISE
                             and not nb.status.at_slot)
            else:
                pos[k] = routes[k][-1] if m in self.dropped_members else routes[k][0]
        i = ids.index(self.id)
        d = initcheck.decide(i, pos, routes, speeds, moving, rank, params, active=active)
        if d.c != self.c_i:
            self.event("initcheck", c_i=d.c, reason=d.reason.value, blocking=d.blocking_uav, rank=int(rank[i]))
        self.c_i = d.c
        slot = routes[i][-1]
        dist = float(np.linalg.norm(slot - self.pos_enu))
        self.at_slot = dist <= self.cfg.flight.slot_tolerance_m
        v = self.cfg.flight.transfer_speed_mps
        if d.c == 1 and not self.at_slot:
            self.hold_point = None
            rem = initcheck.remaining_route(routes[i], self.pos_enu)
            carrot = initcheck.point_along(rem, v * 1.0)
            step = carrot - self.pos_enu
            vel = step / max(float(np.linalg.norm(step)), 1e-6) * min(v, dist)
            await self.send_target(carrot, vel, None)
        elif self.at_slot:
            self.hold_point = None
            await self.send_target(slot, np.zeros(3), None)
        else:
            if self.hold_point is None:
                self.hold_point = self.pos_enu.copy()
            await self.send_target(self.hold_point, np.zeros(3), None)
        if not self.at_slot:
            return
        others = [m for m in self.members if m != self.id]
        if not self.cfg.flight.wait_all_at_slot or all(
                m in fresh and fresh[m].status is not None
                and (fresh[m].status.at_slot or fresh[m].status.phase is Phase.FORMATION) for m in others):
            self._start_formation("all members at their slots")

    async def _formation_tick(self, now: float, dt: float, braking: bool = False) -> None:
        fresh = self.fresh(now)
        ts = self.cfg.flight.time_scale
        others_s = [keeper.progress_now(n.state.progress_s, (now - n.seen_s) * ts, self.rate)
                    for n in fresh.values() if n.state.progress_s >= 0.0]
        # e_n (5.16) at equal times: the position was measured at the telemetry's
        # time, so compare it with the reference of that moment, not of now
        t_meas = self.vstate.t_mono_ns / 1e9
        hist = self.s_hist
        s_meas = float(np.interp(t_meas, [h[0] for h in hist], [h[1] for h in hist])) if hist else self.s
        err_vec = np.asarray(self.plan.reference(self.id, s_meas)[0]) - self.pos_enu
        self.err_m = float(np.linalg.norm(err_vec))
        # a member rejoining (progress unknown, < 0): brake the reference and wait for it
        rejoining = any(n.state.progress_s < 0.0 for n in fresh.values())
        self.s, self.rate = keeper.advance(self.s, others_s, self.err_m, dt * self.cfg.flight.time_scale,
                                           self.plan.duration_s, self.cfg.keeper, self.rate,
                                           wait=rejoining or braking)
        hist.append((now, self.s))
        ref_pos, _ = self.plan.reference(self.id, self.s)
        _, ref_vel = self.plan.reference(self.id, self.s + self.cfg.keeper.vel_lead_s * self.rate)
        cmd = keeper.correct(ref_pos, ref_vel, np.asarray(ref_pos) - err_vec, self.rate, self.cfg.keeper)
        yaw = self._yaw_at(self.s)
        await self.send_target(cmd.pos_enu_m, cmd.vel_enu_mps, yaw)
        self.event("keeper", s=self.s, rate=self.rate, err_m=self.err_m,
                   err_enu_m=[float(x) for x in cmd.err_enu_m], ref_enu_m=[float(x) for x in ref_pos],
                   pos_enu_m=[float(x) for x in self.pos_enu])
        await self._camera_triggers()
        if not braking and self.s >= self.plan.duration_s and self.err_m < 1.0:
            self.set_phase(Phase.LAND, "end of the formation path")

    def _yaw_at(self, s: float) -> float | None:
        """Vehicle yaw (ENU) at progress s: the camera of the next trigger, so the
        gimballed camera faces its surface when the photo is taken."""
        for trig in self.plan.uav(self.id).triggers:
            if trig.t_s >= s - 0.5:
                return trig.yaw_rad
        return None

    # ---------------------------------------------------------------- photos
    async def _camera_triggers(self) -> None:
        triggers = self.plan.uav(self.id).triggers
        while self.next_trigger < len(triggers) and triggers[self.next_trigger].t_s <= self.s:
            self.next_trigger += 1
            if not self.capture_enabled:
                self.event("camera", skipped=self.next_trigger, reason="capture stopped: queue full")
                continue
            self.photo_index += 1
            self.pending_captures[self.photo_index] = (self.s, self.next_trigger)
            try:
                await self.ap.trigger_camera(self.photo_index)
            except AutopilotError as exc:
                log.warning("camera trigger %d refused: %s", self.photo_index, exc)
                self.event("camera", trigger=self.photo_index, error=str(exc))

    async def _photo_loop(self) -> None:
        async for cap in self.ap.photos():
            await self._on_capture(cap)

    async def _on_capture(self, cap: PhotoCaptured) -> None:
        if not cap.ok:
            self.event("camera", index=cap.index, error="capture failed")
            return
        try:
            photo = await asyncio.to_thread(
                photo_from_capture, cap, uav_id=self.id, mission_id=self.plan.mission_id, origin=self.origin,
                header=self._hdr(), att_rpy_rad=self.vstate.att_rpy_rad if self.vstate else (0.0, 0.0, 0.0))
        except (OSError, ValueError) as exc:
            log.error("photo %d (%s) unreadable: %s", cap.index, cap.file_url, exc)
            self.event("camera", index=cap.index, error=f"unreadable: {exc}", file=cap.file_url)
            return
        data = photo.encode()
        try:
            await asyncio.to_thread(self.queue.put, data)
        except QueueFull as exc:
            # Capture stops; the JPEG stays where the camera wrote it.
            self.capture_enabled = False
            self.health = f"photo queue full: capture stopped ({exc})"
            log.error("%s; %s kept on the camera", exc, cap.file_url)
            self.event("camera", index=cap.index, error="queue full", kept=cap.file_url)
            self._publish_status()
            return
        if not self.queue.has_room(len(data)):
            self.capture_enabled = False
            self.health = "photo queue full: capture stopped"
            self._publish_status()
        self.photos_captured += 1
        self.event("photo", photo_id=photo.photo_id, bytes=len(data), queued=len(self.queue))
        if self.mcap is not None:
            self.mcap.image(f"/uav{self.id}/camera", photo.capture_t_ns, photo.jpeg, f"uav{self.id}_camera")

    def _on_photo_ack(self, ack: messages.PhotoAck, latency_s: float) -> None:
        self.event("photo_ack", photo_id=ack.photo_id, duplicate=ack.duplicate, latency_s=latency_s)
        if not self.capture_enabled and self.cfg.photos.capture and self.queue.bytes < 0.5 * self.queue.budget_bytes:
            self.capture_enabled = True
            self.health = "ok"


def make_autopilot(cfg: AgentConfig):
    a = cfg.autopilot
    key = None
    if a.signing_key_file is not None:
        from skynet.secrets import read_secret_file

        key = read_secret_file(a.signing_key_file, size=32)
    if a.backend is Backend.MAVSDK:
        if key is not None:
            # MAVSDK 4.1's Python binding exposes no MAVLink 2 signing: never fly unsigned by surprise
            from skynet.config import ConfigError

            raise ConfigError(None, "autopilot.signing_key_file",
                              "backend 'mavsdk' cannot sign MAVLink (MAVSDK 4.1's Python API has no signing); "
                              "use backend 'pymavlink' or remove the key")
        from .autopilot.mavsdk_backend import MavsdkAutopilot

        return MavsdkAutopilot(system_id=a.source_system)
    from .autopilot.mavlink import MavlinkAutopilot

    return MavlinkAutopilot(source_system=a.source_system, target_system=None, signing_key=key)


def main(cfg: AgentConfig) -> int:
    logging.basicConfig(level=getattr(logging, cfg.log.level.upper(), logging.INFO), stream=sys.stderr,
                        format=f"%(asctime)s uav{cfg.uav_id} %(name)s %(levelname)s %(message)s")
    return asyncio.run(Agent(cfg).run())
