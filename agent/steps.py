"""What the flight policy (agent/policy) takes and returns, as plain values:
this vehicle (:class:`OwnState`) and the other members (:class:`Picture` of
:class:`MemberView`) in; the :class:`Step` to carry out (a :class:`Target`,
land, GUIDED, camera triggers, phase transitions made and refused, events) out.

Positions ENU m, velocities ENU m/s, progress in plan seconds, times monotonic s.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from skynet.messages import Phase

from .phases import PhaseError, Transition


class HoldCause(enum.Enum):
    """Why the UAV is in HOLD (None when it is not holding for one of these)."""

    COMMAND = "command"    # an operator's hold: left by a resume command
    FAILSAFE = "failsafe"  # a failsafe rule: left when the rules clear
    REJOIN = "rejoin"      # restarted in the air: left when the mesh gives the phase and progress


@dataclasses.dataclass(frozen=True, slots=True)
class MemberView:
    """One other member, as last heard (state and status)."""

    pos_enu_m: np.ndarray
    progress_s: float         # its published s; < 0: unknown (before take-off, rejoining)
    age_s: float              # wall seconds since its state arrived
    phase: Phase | None       # None until a status was heard
    c_i: int = 0
    at_slot: bool = False
    vel_enu_mps: np.ndarray | None = None   # its velocity then (the separation guard extrapolates)
    mode: str | None = None                 # its vehicle's mode then


@dataclasses.dataclass(frozen=True, slots=True)
class Picture:
    """The other members: ``fresh`` ones (state within the failsafe's stale_s),
    and for the failsafe rules every member's last-seen time and liveliness."""

    fresh: dict[int, MemberView]
    last_seen_s: dict[int, float]
    alive: dict[int, bool]


@dataclasses.dataclass(frozen=True, slots=True)
class OwnState:
    """This vehicle, from its telemetry."""

    pos_enu_m: np.ndarray
    t_meas_s: float           # monotonic time the position was measured
    alt_rel_m: float
    armed: bool
    mode: str
    battery_pct: float
    vel_enu_mps: np.ndarray | None = None   # its velocity (the separation guard's closing speed)


@dataclasses.dataclass(frozen=True, slots=True)
class Target:
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray | None
    yaw_enu_rad: float | None


@dataclasses.dataclass(slots=True)
class Step:
    """What the service must do after a policy call."""

    target: Target | None = None
    land: bool = False            # send LAND (once: then call :meth:`FlightPolicy.landing_sent`)
    guided: bool = False          # put the vehicle back into GUIDED
    triggers: list[int] = dataclasses.field(default_factory=list)   # trigger ordinals due (1-based)
    transitions: list[Transition] = dataclasses.field(default_factory=list)
    refused: list[PhaseError] = dataclasses.field(default_factory=list)
    events: list[tuple[str, dict]] = dataclasses.field(default_factory=list)
