"""The agent's flight policy (pure): phase ticks, failsafe decisions and the
phase side of commands.

:class:`FlightPolicy` holds the flight state of one UAV (path progress ``s``,
its rate, the initialisation action c_i, the hold point and why it holds)
and the :class:`~agent.phases.PhaseMachine`, the one place the phase
changes. Each control tick the service hands it plain values (its own
:class:`OwnState`, a :class:`Picture` of the other members) and gets back a
:class:`Step`: the target to send, whether to land or to put the vehicle
back into GUIDED, the camera triggers due, the phase transitions made (and
refused) and the events to log. No asyncio, no mesh, no autopilot.

Positions ENU m, velocities ENU m/s, ``s`` in plan seconds, times monotonic s.
"""

from __future__ import annotations

import collections
import functools
import logging

import numpy as np

from skynet.ardupilot import CopterMode
from skynet.messages import Phase
from skynet.plan import Plan
from skynet.px4 import Px4Mode

from . import failsafe, guard, initcheck, keeper
from .config import AgentConfig
from .phases import PhaseError, PhaseMachine, Transition
from .steps import HoldCause, MemberView, OwnState, Picture, Step, Target
from .transfer import (
    MemberPicture,
    Transfer,
    absent_position,
    all_at_slots,
    plan_transfer,
    transfer_target,
)

log = logging.getLogger("agent.policy")

#: the take-off counts as done this close below the take-off altitude, m
TAKEOFF_REACHED_TOL_M = 0.5
#: the formation path ends (LAND) once s reached its end and the error is below this, m
END_OF_PATH_ERR_M = 1.0
#: the vehicle faces the camera of the next trigger, or of one passed this recently (plan s)
YAW_TRIGGER_PAST_S = 0.5
#: after a restart in the air, BRAKE may still be reported this long after reconnecting, s
REJOIN_BRAKE_GRACE_S = 1.5
#: ... and every member gets this long to be heard before rejoining on those heard, s
REJOIN_WAIT_ALL_S = 10.0
#: (t, s) pairs kept to look up the reference at a measurement's time: 2 s at 20 Hz
S_HISTORY_TICKS = 40
#: rate (Hz of flight time) of the initialisation checks (agent/initcheck): 10 Hz, at 1-2 m/s
#: of transfer speed 0.1-0.2 m of flight between two decisions, within the clearance's margin
#: over 2·r_Q; the target along the route is still taken at every control tick
INITCHECK_HZ = 10.0
#: ArduCopter's mode after its companion-link failsafe (FS_GCS_ENABLE = 7) braked the vehicle
BRAKE_MODE = CopterMode.BRAKE.name
#: The modes in which the vehicle flies the targets we send: ArduPilot's GUIDED, PX4's OFFBOARD
STEERED_MODES = frozenset({CopterMode.GUIDED.name, Px4Mode.OFFBOARD.label})

#: the phases the failsafe rules watch over
_WATCHED = (Phase.INITIALISE, Phase.FORMATION, Phase.HOLD)


class FlightPolicy:
    """The flight state and decisions of one UAV (see the module docstring)."""

    def __init__(self, cfg: AgentConfig, plan: Plan) -> None:
        self.cfg = cfg
        self.id = cfg.uav_id
        self.plan = plan
        self.phases = PhaseMachine()
        inf = float("inf")
        self.bounds_min = plan.bounds_min or (-inf, -inf, -inf)
        self.bounds_max = plan.bounds_max or (inf, inf, inf)
        self.s = 0.0
        self.rate = 0.0
        self.err_m = 0.0
        self.c_i = 1
        self.at_slot = False
        #: the last decision of the initialisation checks and when it was taken (monotonic s)
        self.init_decision: initcheck.Decision | None = None
        self.init_decided_s = 0.0
        self.hold_point: np.ndarray | None = None
        self.hold_cause: HoldCause | None = None
        self.rejoin_since_s = 0.0
        self.takeoff_alt_rel_m = 0.0
        self.landing_sent = False
        self.next_trigger = 0
        self.dropped: set[int] = set()
        self.lost_since_s: dict[int, float] = {}
        self.failsafe_reasons: tuple[str, ...] = ()
        self.guarding: int | None = None    # the neighbour the separation guard acts against
        self.s_hist: collections.deque[tuple[float, float]] = collections.deque(maxlen=S_HISTORY_TICKS)

    # ----------------------------------------------------------------- views
    @functools.cached_property
    def transfer(self) -> Transfer:
        """Every member's transfer route, speed and rank, computed on first use, identically on every agent."""
        return plan_transfer(self.plan, float(self.plan.uav_radius_m), self.cfg.flight)

    @property
    def phase(self) -> Phase:
        return self.phases.phase

    @property
    def members(self) -> tuple[int, ...]:
        base = self.cfg.members or tuple(self.plan.uav_ids)
        return tuple(m for m in base if m not in self.dropped)

    def progress_out(self) -> float:
        """The s to publish: -1 ("unknown") before take-off and while rejoining,
        so that the others do not adopt an s = 0 (they read s >= 0 only)."""
        unknown = self.hold_cause is HoldCause.REJOIN or self.phase is Phase.PREFLIGHT
        return -1.0 if unknown else float(self.s)

    def _fresh(self, picture: Picture) -> dict[int, MemberView]:
        members = self.members
        return {m: v for m, v in picture.fresh.items() if m in members}

    # ------------------------------------------------------------ the phase
    def _go(self, step: Step, new: Phase, now_s: float, reason: str) -> Transition | None:
        try:
            tr = self.phases.go(new, now_s, reason)
        except PhaseError as exc:
            step.refused.append(exc)
            return None
        if tr is not None:
            self._entered(step, tr)
        return tr

    def _entered(self, step: Step, tr: Transition) -> None:
        if tr.new not in (Phase.FORMATION, Phase.HOLD):
            self.rate = 0.0  # whatever comes next starts the reference from rest
        step.transitions.append(tr)

    def _resume(self, step: Step, now_s: float, reason: str) -> Transition | None:
        tr = self.phases.resume(now_s, reason)
        if tr is not None:
            self._entered(step, tr)
        return tr

    def start_formation(self, now_s: float, reason: str, step: Step | None = None) -> Step:
        step = Step() if step is None else step
        self.s = 0.0
        self.s_hist.clear()
        self.rate = 0.0  # the reference accelerates from rest (keeper rate slew)
        self._go(step, Phase.FORMATION, now_s, reason)
        return step

    # -------------------------------------------------------------- commands
    def require(self, allowed: bool, what: str) -> None:
        """Refuse a command in this phase (raised to the commander, not logged as a refused transition)."""
        if not allowed:
            raise PhaseError(f"{what} refused in phase {self.phase.value}")

    def begin_takeoff(self, now_s: float, alt_rel_m: float) -> Step:
        step = Step()
        self.takeoff_alt_rel_m = alt_rel_m
        self._go(step, Phase.TAKEOFF, now_s, "takeoff")
        return step

    def takeoff_refused(self, now_s: float) -> Step:
        step = Step()
        self._go(step, Phase.PREFLIGHT, now_s, "takeoff refused")
        return step

    def hold(self, now_s: float, pos_enu_m: np.ndarray, cause: HoldCause | None, reason: str) -> Step:
        """Hold at ``pos_enu_m`` (cause None: keep the current cause, as the stop policy does)."""
        step = Step()
        if cause is not None:
            self.hold_point = np.array(pos_enu_m, float)
            self.hold_cause = cause
        self._go(step, Phase.HOLD, now_s, reason)
        return step

    def resume(self, now_s: float, reason: str) -> Step:
        step = Step()
        self.hold_cause = None
        self._resume(step, now_s, reason)
        return step

    def land(self, now_s: float, phase: Phase, reason: str, *, sent: bool) -> Step:
        """LAND or ABORT; ``sent``: the LAND command already went to the autopilot."""
        step = Step()
        if sent:
            self.landing_sent = True
        self._go(step, phase, now_s, reason)
        return step

    def rejoin(self, now_s: float, pos_enu_m: np.ndarray, alt_rel_m: float) -> Step:
        """Restarted over a vehicle in the air: hold where it is until the mesh
        tells which phase and progress to resume (see :meth:`_rejoin_tick`)."""
        step = Step()
        self.takeoff_alt_rel_m = alt_rel_m
        self.hold_point = np.array(pos_enu_m, float)
        self.hold_cause = HoldCause.REJOIN
        self.rejoin_since_s = now_s
        try:
            step.transitions.append(self.phases.rejoin(now_s, "restarted in the air: holding until the mesh is heard"))
        except PhaseError as exc:
            step.refused.append(exc)
        return step

    # ------------------------------------------------------------------ tick
    def tick(self, now_s: float, dt_s: float, own: OwnState, picture: Picture) -> Step:
        """One control tick: the failsafe rules, then the current phase's step."""
        step = Step()
        self._failsafes(step, now_s, own, picture)
        if self.phase is not Phase.INITIALISE:
            self.init_decision = None        # (re-)entering the initialisation decides afresh
        self._phase_tick(step, now_s, dt_s, own, picture)
        if self.phase in _WATCHED:
            if own.mode == BRAKE_MODE and self.hold_cause is not HoldCause.REJOIN:
                # our own companion-link failsafe braked the vehicle while this agent was starved or
                # stopped: it ignores our targets until it is back in GUIDED
                step.guided = True
            if step.target is not None:
                self._guard(step, own, picture)
        return step

    def _phase_tick(self, step: Step, now_s: float, dt_s: float, own: OwnState, picture: Picture) -> None:
        ph = self.phase
        if ph is Phase.TAKEOFF:
            if own.alt_rel_m >= self.takeoff_alt_rel_m - TAKEOFF_REACHED_TOL_M:
                self._go(step, Phase.INITIALISE, now_s, f"reached {own.alt_rel_m:.1f} m")
        elif ph is Phase.INITIALISE:
            self._initialise(step, now_s, own, picture)
        elif ph is Phase.FORMATION:
            self._formation(step, now_s, dt_s, own, picture)
        elif ph is Phase.HOLD:
            if self.hold_cause is HoldCause.REJOIN:
                self._rejoin_tick(step, now_s, own, picture)
            elif self.phases.resume_to is Phase.FORMATION:
                # brake along the path, every member alike: the shape is kept while
                # stopping (a hold point here would stop each vehicle dead, and they
                # would overshoot by metres in different places)
                self._formation(step, now_s, dt_s, own, picture, braking=True)
                return
            if self.hold_point is None:
                self.hold_point = own.pos_enu_m.copy()
            step.target = Target(self.hold_point, np.zeros(3), None)
        elif ph in (Phase.LAND, Phase.ABORT):
            step.land = not self.landing_sent
            if not own.armed:
                self._go(step, Phase.DONE, now_s, "landed and disarmed")

    def _guard(self, step: Step, own: OwnState, picture: Picture) -> None:
        """The separation guard (agent/guard, eq. 6.1) on the step's target; an event when it starts
        or stops acting, naming the neighbour and the distance."""
        ts = self.cfg.flight.time_scale          # the states' age is wall time; the vehicles fly sim time
        # a neighbour brakes its share only while its agent is heard and its vehicle flies its targets
        near = [(m, guard.predicted(v.pos_enu_m, v.vel_enu_mps, v.age_s * ts), v.vel_enu_mps,
                 v.age_s * ts if v.mode in STEERED_MODES else float("inf"))
                for m, v in picture.fresh.items()]
        g = guard.guard(own.pos_enu_m, own.vel_enu_mps, step.target.pos_enu_m, step.target.vel_enu_mps, near,
                        float(self.plan.uav_radius_m))
        if g.closest_uav != self.guarding:
            step.events.append(("guard", dict(uav=g.closest_uav, distance_m=None if g.closest_uav is None
                                              else round(g.closest_m, 3), was=self.guarding)))
            if g.closest_uav is not None:
                log.warning("separation guard: uav%d %.2f m away, opening the gap", g.closest_uav, g.closest_m)
            self.guarding = g.closest_uav
        if g.closest_uav is not None:
            step.target = Target(g.pos_enu_m, g.vel_enu_mps, step.target.yaw_enu_rad)

    def _failsafes(self, step: Step, now_s: float, own: OwnState, picture: Picture) -> None:
        ph = self.phase
        if ph not in _WATCHED:
            return
        members = self.members
        self.lost_since_s = failsafe.update_lost_since(
            self.lost_since_s, now_s=now_s, members=members, self_id=self.id, last_seen_s=picture.last_seen_s,
            alive=picture.alive, stale_s=self.cfg.failsafe.stale_s)
        v = failsafe.evaluate(
            now_s=now_s, members=members, self_id=self.id, last_seen_s=picture.last_seen_s, alive=picture.alive,
            lost_since_s=self.lost_since_s, battery_pct=own.battery_pct, pos_enu_m=own.pos_enu_m,
            bounds_min=self.bounds_min, bounds_max=self.bounds_max, cfg=self.cfg.failsafe)
        for m in v.dropped:
            if m not in self.dropped:
                self.dropped.add(m)
                step.events.append(("failsafe", dict(rule="neighbour_lost", uav=m, action="continue without it")))
                log.warning("uav%d lost for good: continuing with %s", m, self.members)
        reason = "; ".join(v.reasons)
        if v.action is failsafe.FailsafeAction.LAND and ph is not Phase.LAND:
            step.events.append(("failsafe", dict(action="land", reasons=list(v.reasons))))
            self._go(step, Phase.LAND, now_s, reason)
        elif v.action is failsafe.FailsafeAction.HOLD and ph is not Phase.HOLD:
            step.events.append(("failsafe", dict(action="hold", reasons=list(v.reasons))))
            self.hold_point = own.pos_enu_m.copy()
            self.hold_cause = HoldCause.FAILSAFE
            self._go(step, Phase.HOLD, now_s, reason)
        elif (v.action is failsafe.FailsafeAction.NONE and ph is Phase.HOLD
              and self.hold_cause is HoldCause.FAILSAFE):
            self.hold_cause = None
            tr = self._resume(step, now_s, "failsafe cleared")
            if tr is not None:
                log.info("failsafe cleared: resuming %s", tr.new.value)
                if tr.new is Phase.FORMATION:  # everyone held: rejoin the slowest progress
                    heard = [v.progress_s for v in self._fresh(picture).values() if v.progress_s >= 0.0]
                    self.s = min([self.s, *heard])
        self.failsafe_reasons = v.reasons

    def _initialise(self, step: Step, now_s: float, own: OwnState, picture: Picture) -> None:
        """Fly to the formation slot along the transfer route, under the
        crossing/conflict/deadlock checks (Fig. 4.3; agent/initcheck)."""
        tr = self.transfer
        fresh = self._fresh(picture)
        members = self.members
        pic: dict[int, MemberPicture] = {}
        for k, m in enumerate(tr.ids):
            if m == self.id:
                pic[m] = MemberPicture(own.pos_enu_m, True, self.c_i == 1 and not self.at_slot)
            elif m in fresh:
                v = fresh[m]
                pic[m] = MemberPicture(v.pos_enu_m, m in members,
                                       v.c_i == 1 and v.phase is Phase.INITIALISE and not v.at_slot)
            else:
                pic[m] = MemberPicture(absent_position(tr, k, m in self.dropped), False, False)
        # the checks at INITCHECK_HZ of flight time (agent/initcheck), the target at every tick
        reuse = (self.init_decision is not None
                 and now_s - self.init_decided_s < 1.0 / (INITCHECK_HZ * self.cfg.flight.time_scale))
        ts = transfer_target(tr, self.id, own.pos_enu_m, pic, self.init_decision if reuse else None)
        d = ts.decision
        if not reuse:
            self.init_decision, self.init_decided_s = d, now_s
        if d.c != self.c_i:
            step.events.append(("initcheck", dict(c_i=d.c, reason=d.reason.value, blocking=d.blocking_uav,
                                                  rank=int(d.rank))))
        self.c_i = d.c
        self.at_slot = ts.at_slot
        if ts.target is not None:
            self.hold_point = None
            step.target = Target(ts.target[0], ts.target[1], None)
        else:
            if self.hold_point is None:
                self.hold_point = own.pos_enu_m.copy()
            step.target = Target(self.hold_point, np.zeros(3), None)
        if not self.at_slot:
            return
        others = [m for m in members if m != self.id]
        if not self.cfg.flight.wait_all_at_slot or all_at_slots(
                others, {m: v.phase for m, v in fresh.items()}, {m: v.at_slot for m, v in fresh.items()}):
            self.start_formation(now_s, "all members at their slots", step)

    def _formation(self, step: Step, now_s: float, dt_s: float, own: OwnState, picture: Picture,
                   braking: bool = False) -> None:
        """Advance the shared progress s (agent/keeper) and fly the corrected reference (5.16-5.18)."""
        fresh = self._fresh(picture)
        ts = self.cfg.flight.time_scale
        kp = self.cfg.keeper
        others_s = [keeper.progress_now(v.progress_s, v.age_s * ts, self.rate)
                    for v in fresh.values() if v.progress_s >= 0.0]
        # e_n (5.16) at equal times: the position was measured at the telemetry's
        # time, so compare it with the reference of that moment, not of now
        hist = self.s_hist
        s_meas = keeper.progress_at(hist, own.t_meas_s) if hist else self.s
        err_vec = np.asarray(self.plan.reference(self.id, s_meas)[0]) - own.pos_enu_m
        self.err_m = float(np.linalg.norm(err_vec))
        # a member rejoining (progress unknown, < 0): brake the reference and wait for it; and wait
        # while our vehicle does not fly our targets (braked by its failsafe, taken over): a
        # reference running on without it would lead the others into it
        rejoining = any(v.progress_s < 0.0 for v in fresh.values())
        self.s, self.rate = keeper.advance(self.s, others_s, self.err_m, dt_s * ts, self.plan.duration_s, kp,
                                           self.rate, wait=rejoining or braking or own.mode not in STEERED_MODES)
        hist.append((now_s, self.s))
        ref_pos, _ = self.plan.reference(self.id, self.s)
        _, ref_vel = self.plan.reference(self.id, self.s + kp.vel_lead_s * self.rate)
        cmd = keeper.correct(ref_pos, ref_vel, np.asarray(ref_pos) - err_vec, self.rate, kp)
        step.target = Target(cmd.pos_enu_m, cmd.vel_enu_mps, self.yaw_at(self.s))
        step.events.append(("keeper", dict(
            s=self.s, rate=self.rate, err_m=self.err_m, err_enu_m=[float(x) for x in cmd.err_enu_m],
            ref_enu_m=[float(x) for x in ref_pos], pos_enu_m=[float(x) for x in own.pos_enu_m])))
        step.triggers.extend(self._triggers_due())
        if not braking and self.s >= self.plan.duration_s and self.err_m < END_OF_PATH_ERR_M:
            self._go(step, Phase.LAND, now_s, "end of the formation path")

    def _triggers_due(self) -> list[int]:
        triggers = self.plan.uav(self.id).triggers
        due = []
        while self.next_trigger < len(triggers) and triggers[self.next_trigger].t_s <= self.s:
            self.next_trigger += 1
            due.append(self.next_trigger)
        return due

    def yaw_at(self, s: float) -> float | None:
        """Vehicle yaw (ENU rad) at progress s: the camera of the next trigger, so the
        gimballed camera faces its surface when the photo is taken."""
        for trig in self.plan.uav(self.id).triggers:
            if trig.t_s >= s - YAW_TRIGGER_PAST_S:
                return trig.yaw_rad
        return None

    def _rejoin_tick(self, step: Step, now_s: float, own: OwnState, picture: Picture) -> None:
        if own.mode == BRAKE_MODE:
            # our own companion-link failsafe braked the vehicle while we were dead
            step.guided = True
            return
        if now_s - self.rejoin_since_s < REJOIN_BRAKE_GRACE_S:
            return  # the failsafe may report BRAKE just after we reconnected
        others = {m: v for m, v in self._fresh(picture).items() if v.phase is not None and v.progress_s >= 0.0}
        expected = [m for m in self.members if m != self.id]
        if len(others) < len(expected) and now_s - self.rejoin_since_s < REJOIN_WAIT_ALL_S:
            return  # give every member a chance to be heard
        if not others:
            return  # nobody to take the phase from: keep holding (safe)
        phases = {v.phase for v in others.values()}
        self.s = keeper.rejoin_progress([v.progress_s for v in others.values()], 0.0)
        new = Phase.INITIALISE if Phase.INITIALISE in phases and self.s == 0.0 else Phase.FORMATION
        self.hold_cause = None
        self.hold_point = None
        # the photos before s were taken by our previous run (and wait in the disk queue)
        self.next_trigger = sum(1 for t in self.plan.uav(self.id).triggers if t.t_s <= self.s)
        self._go(step, new, now_s, f"restarted in the air; resumed {new.value} at s={self.s:.1f} from the mesh")
