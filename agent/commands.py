"""Operator commands on ``skynet/{site}/uav/{id}/cmd``: takeoff, start, hold,
resume, land, abort.

The queryable's reply is the acknowledgement (a CommandReply): accepted once
the autopilot took the command, refused with the autopilot's MAV_RESULT, or
refused by the agent (result :data:`AGENT_REFUSED`) for a command this phase
does not allow. The autopilot is commanded first; the phase then changes in
the flight policy (agent/policy), whose step the service applies.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable

import numpy as np

from skynet import frames, messages
from skynet.messages import CommandAction, Phase

from .autopilot.base import AutopilotError, CommandRefused
from .config import AgentConfig
from .phases import AIRBORNE, PhaseError
from .policy import FlightPolicy
from .steps import HoldCause, Step
from .vehicle import enu_of

log = logging.getLogger("agent.commands")

#: CommandReply.result of a command the agent itself refused (MAV_RESULT values are >= 0)
AGENT_REFUSED = -1
#: the lowest take-off altitude the agent asks for, m above home
MIN_TAKEOFF_ALT_M = 2.0
MAX_REPLY_TEXT = 512  # CommandReply.message length limit (wire schema)


class Commands:
    """Executes the commands addressed to this UAV."""

    def __init__(self, cfg: AgentConfig, ap, policy: FlightPolicy, origin: frames.Origin, *,
                 apply: Callable[[Step], Awaitable[None]], own_pos: Callable[[], np.ndarray],
                 header: Callable[[], dict], clock: Callable[[], float],
                 event: Callable[..., None] | None = None) -> None:
        self.cfg = cfg
        self.id = cfg.uav_id
        self.ap = ap
        self.policy = policy
        self.origin = origin
        self.apply = apply
        self.own_pos = own_pos
        self.header = header
        self.clock = clock
        self.event = event or (lambda topic, **fields: None)
        self.malformed = 0

    def _reply(self, action: CommandAction, ok: bool, result: int, text: str) -> bytes:
        self.event("command", action=action.value, accepted=ok, result=result, message=text)
        return messages.CommandReply(**self.header(), uav_id=self.id, action=action, accepted=ok,
                                     result=result, message=text[:MAX_REPLY_TEXT]).encode()

    async def handle(self, key: str, payload: bytes | None) -> bytes:
        """The queryable's handler: decode, check the addressee, execute, reply."""
        try:
            cmd = messages.Command.decode(payload or b"")
        except messages.WireError as exc:
            self.malformed += 1
            return messages.CommandReply(**self.header(), uav_id=self.id, action=CommandAction.HOLD,
                                         accepted=False, result=AGENT_REFUSED,
                                         message=f"malformed command: {exc}").encode()
        if cmd.uav_id != self.id:
            return self._reply(cmd.action, False, AGENT_REFUSED, f"command for uav{cmd.uav_id} sent to uav{self.id}")
        try:
            text = await self.execute(cmd)
        except CommandRefused as exc:
            return self._reply(cmd.action, False, exc.result, str(exc))
        except (AutopilotError, PhaseError, TimeoutError) as exc:
            return self._reply(cmd.action, False, AGENT_REFUSED, str(exc))
        return self._reply(cmd.action, True, 0, text)

    async def execute(self, cmd: messages.Command) -> str:
        a, ph, pol = cmd.action, self.policy.phase, self.policy
        if a is CommandAction.TAKEOFF:
            pol.require(ph in (Phase.PREFLIGHT, Phase.DONE), "takeoff")
            await self.takeoff(cmd.alt_rel_m or None)
            return f"airborne to {pol.takeoff_alt_rel_m:.1f} m"
        if a is CommandAction.START:
            if ph is Phase.PREFLIGHT:
                await self.takeoff(cmd.alt_rel_m or None)
                return "taking off; formation starts when all members are at their slots"
            pol.require(ph is Phase.INITIALISE, "start")
            await self.apply(pol.start_formation(self.clock(), "start command"))
            return "formation started"
        if a is CommandAction.HOLD:
            pol.require(ph in AIRBORNE, "hold")
            await self.ap.hold()
            await self.apply(pol.hold(self.clock(), self.own_pos(), HoldCause.COMMAND, "hold command"))
            return "holding"
        if a is CommandAction.RESUME:
            pol.require(ph is Phase.HOLD, "resume")
            await self.apply(pol.resume(self.clock(), "resume command"))
            return f"resumed {pol.phase.value}"
        if a is CommandAction.LAND:
            await self.ap.land()
            await self.apply(pol.land(self.clock(), Phase.LAND, "land command", sent=True))
            return "landing"
        if a is CommandAction.ABORT:
            await self.ap.land()
            await self.apply(pol.land(self.clock(), Phase.ABORT, "abort command", sent=True))
            return "aborted: landing"
        raise PhaseError(f"unknown action {a}")

    async def takeoff(self, alt_rel_m: float | None = None) -> None:
        """Arm and climb: to ``alt_rel_m`` (above home), else [flight] takeoff_alt_m, else this
        UAV's transfer altitude layer (agent/transfer), at least MIN_TAKEOFF_ALT_M."""
        cfg, pol = self.cfg, self.policy
        layer = pol.transfer.route(self.id)[0]
        st = await self.ap.wait_ready(cfg.autopilot.ready_timeout_s)
        ground = enu_of(st, self.origin)
        alt = alt_rel_m or cfg.flight.takeoff_alt_m or float(layer[2] - ground[2])
        await self.apply(pol.begin_takeoff(self.clock(), max(alt, MIN_TAKEOFF_ALT_M)))
        try:
            await self.ap.arm(cfg.autopilot.arm_timeout_s)
            await self.ap.takeoff(pol.takeoff_alt_rel_m)  # within DISARM_DELAY of arming
        except AutopilotError:
            await self.apply(pol.takeoff_refused(self.clock()))
            raise
        self.event("takeoff", alt_rel_m=pol.takeoff_alt_rel_m)
