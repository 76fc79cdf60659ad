"""What the agent means PX4 to be doing, and whether a mode PX4 reports was our doing.

PX4 has no GUIDED (/work/shared/reference/px4-offboard-notes.md): targets are flown in OFFBOARD,
which PX4 enters only while setpoints arrive (one within COM_OF_LOSS_T) and leaves on its own when
they stop; takeoff ends in AUTO.LOITER; hold, land and RTL are PX4's own modes (AUTO.LOITER,
AUTO.LAND, AUTO.RTL), left OFFBOARD on purpose. :class:`OffboardIntent` is that intention (pure, no
I/O): the backend asks it whether a target should (re-)enter OFFBOARD, and tells it each mode the
HEARTBEAT shows, to learn whether a pilot or a failsafe took over.
"""

from __future__ import annotations

import enum
import math

from skynet.px4 import Px4Mode

#: A target this far (m, horizontal or vertical) from the position held by a hold command releases it
HOLD_RELEASE_M = 1.0
#: Entering OFFBOARD is tried again at most this often while targets arrive (s); PX4 answers in ms
OFFBOARD_RETRY_S = 1.0

OFFBOARD = Px4Mode.OFFBOARD.label
LOITER = Px4Mode.AUTO_LOITER.label
TAKEOFF = Px4Mode.AUTO_TAKEOFF.label
LAND = Px4Mode.AUTO_LAND.label
RTL = Px4Mode.AUTO_RTL.label


class Intent(enum.Enum):
    """What the agent last asked of the vehicle."""

    NONE = "none"            # nothing yet (on the ground)
    FLY = "fly"              # fly targets in OFFBOARD (from takeoff on)
    HOLD = "hold"            # AUTO.LOITER by our hold command
    LAND = "land"            # AUTO.LAND by our command
    RTL = "rtl"              # AUTO.RTL by our command
    EXTERNAL = "external"    # a mode we did not command: a pilot or a failsafe has it


#: The modes each intention expects PX4 to show (PX4 returns to AUTO.LOITER after every disarm)
EXPECTED = {Intent.NONE: {LOITER, TAKEOFF}, Intent.FLY: {TAKEOFF, LOITER, OFFBOARD}, Intent.HOLD: {LOITER},
            Intent.LAND: {LAND, LOITER}, Intent.RTL: {RTL, LAND, LOITER}, Intent.EXTERNAL: set()}


class OffboardIntent:
    """The agent's intention toward one PX4 vehicle. Times are monotonic seconds, positions
    (lat deg, lon deg, alt m above home)."""

    def __init__(self) -> None:
        self.intent = Intent.NONE
        self.hold_at: tuple[float, float, float] | None = None
        self._last_try_s = -math.inf

    def commanded(self, intent: Intent, hold_at: tuple[float, float, float] | None = None) -> None:
        """We asked for ``intent`` (takeoff, or a target mode: FLY; hold: HOLD at ``hold_at``; ...)."""
        self.intent = intent
        self.hold_at = hold_at
        self._last_try_s = -math.inf

    def on_mode(self, mode: str) -> bool:
        """PX4 now shows ``mode``; True when that was not our doing (then the intention is EXTERNAL,
        until we command again). OFFBOARD is always ours: only our setpoints keep it."""
        if mode == OFFBOARD:
            if self.intent is Intent.EXTERNAL:
                self.intent = Intent.FLY
            return False
        if mode in EXPECTED[self.intent]:
            return False
        self.intent = Intent.EXTERNAL
        return True

    def should_enter(self, now_s: float, mode: str, armed: bool, target: tuple[float, float, float]) -> bool:
        """Whether this target should (re-)enter OFFBOARD now (not more often than OFFBOARD_RETRY_S)."""
        if self.intent is Intent.HOLD and self.hold_at is not None and _apart(target, self.hold_at):
            self.intent = Intent.FLY
        if self.intent is not Intent.FLY or not armed or mode == OFFBOARD:
            return False
        if now_s - self._last_try_s < OFFBOARD_RETRY_S:
            return False
        self._last_try_s = now_s
        return True


def _apart(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
    """Whether positions (lat deg, lon deg, alt m) are more than HOLD_RELEASE_M apart on either axis."""
    m_per_deg = 111_320.0
    dn = (a[0] - b[0]) * m_per_deg
    de = (a[1] - b[1]) * m_per_deg * math.cos(math.radians(a[0]))
    return math.hypot(dn, de) > HOLD_RELEASE_M or abs(a[2] - b[2]) > HOLD_RELEASE_M
