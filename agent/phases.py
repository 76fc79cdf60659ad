"""Mission phases of an agent (pure): PREFLIGHT -> TAKEOFF -> INITIALISE ->
FORMATION -> LAND -> DONE, plus HOLD and ABORT.

:class:`PhaseMachine` is the one place the phase changes. It refuses
transitions the mission does not have, remembers the phase to resume after
HOLD, and keeps a history of ``(t_mono_s, from, to, reason)`` that the agent
publishes in UavStatus and logs.
"""

from __future__ import annotations

import dataclasses

from skynet.messages import Phase

P = Phase

#: Allowed transitions. HOLD, LAND and ABORT can be entered from any airborne
#: phase; TAKEOFF falls back to PREFLIGHT when the autopilot refuses to arm or
#: take off.
ALLOWED: dict[Phase, frozenset[Phase]] = {
    P.PREFLIGHT: frozenset({P.TAKEOFF, P.INITIALISE, P.FORMATION, P.HOLD, P.LAND, P.ABORT, P.DONE}),
    P.TAKEOFF: frozenset({P.PREFLIGHT, P.INITIALISE, P.HOLD, P.LAND, P.ABORT}),
    P.INITIALISE: frozenset({P.FORMATION, P.HOLD, P.LAND, P.ABORT}),
    P.FORMATION: frozenset({P.HOLD, P.LAND, P.ABORT}),
    P.HOLD: frozenset({P.TAKEOFF, P.INITIALISE, P.FORMATION, P.LAND, P.ABORT}),
    P.LAND: frozenset({P.DONE, P.ABORT, P.HOLD}),
    P.ABORT: frozenset({P.DONE}),
    P.DONE: frozenset({P.TAKEOFF}),
}

AIRBORNE = frozenset({P.TAKEOFF, P.INITIALISE, P.FORMATION, P.HOLD})


class PhaseError(RuntimeError):
    """A transition the mission does not allow."""


@dataclasses.dataclass(frozen=True, slots=True)
class Transition:
    t_s: float
    old: Phase
    new: Phase
    reason: str


class PhaseMachine:
    def __init__(self, phase: Phase = P.PREFLIGHT) -> None:
        self.phase = phase
        self.resume_to: Phase | None = None
        self.history: list[Transition] = []

    def can(self, new: Phase) -> bool:
        return new in ALLOWED[self.phase]

    def go(self, new: Phase, t_s: float, reason: str) -> Transition | None:
        """Change phase; a no-op (None) if already there; PhaseError if not allowed."""
        if new is self.phase:
            return None
        if not self.can(new):
            raise PhaseError(f"cannot go from {self.phase.value} to {new.value} ({reason})")
        if new is P.HOLD:
            self.resume_to = self.phase if self.phase is not P.PREFLIGHT else None
        elif self.phase is P.HOLD and new is not self.resume_to:
            self.resume_to = None
        tr = Transition(t_s, self.phase, new, reason)
        self.phase = new
        self.history.append(tr)
        return tr

    def resume(self, t_s: float, reason: str) -> Transition | None:
        """Leave HOLD for the phase it interrupted."""
        if self.phase is not P.HOLD or self.resume_to is None:
            return None
        target, self.resume_to = self.resume_to, None
        return self.go(target, t_s, reason)

    def rejoin(self, t_s: float, reason: str) -> Transition:
        """A (re)started agent whose vehicle is already in the air: PREFLIGHT ->
        HOLD, with TAKEOFF as the phase to resume (the vehicle is airborne, so a
        resume climbs to the take-off altitude it already has, then initialises)."""
        if self.phase is not P.PREFLIGHT:
            raise PhaseError(f"cannot rejoin from {self.phase.value} ({reason})")
        tr = self.go(P.HOLD, t_s, reason)
        assert tr is not None
        self.resume_to = P.TAKEOFF
        return tr
