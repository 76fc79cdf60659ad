"""Failsafe rules (pure): what the agent must do about lost neighbours, a low
battery, leaving the site bounds, a lost autopilot link or a lost RCU.

:func:`evaluate` takes what the agent knows now and returns one
:class:`Verdict`: the most severe :class:`FailsafeAction` and the reasons. The
service applies it through the phase machine; the policies come from the
``[failsafe]`` config.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from .config import AfterHold, FailsafeConfig


class FailsafeAction(enum.IntEnum):
    """Ordered by severity: the highest wins."""

    NONE = 0
    HOLD = 1
    LAND = 2


@dataclasses.dataclass(frozen=True, slots=True)
class Verdict:
    action: FailsafeAction
    reasons: tuple[str, ...]
    lost: tuple[int, ...]        # members lost right now
    dropped: tuple[int, ...]     # members given up on (policy "continue")


def evaluate(*, now_s: float, members: tuple[int, ...], self_id: int, last_seen_s: dict[int, float],
             alive: dict[int, bool], lost_since_s: dict[int, float], battery_pct: float,
             pos_enu_m, bounds_min, bounds_max, cfg: FailsafeConfig) -> Verdict:
    """Evaluate every failsafe rule.

    ``last_seen_s`` is the monotonic time of each member's newest state,
    ``alive`` its liveliness, ``lost_since_s`` when it was first seen lost
    (the caller keeps it); times in seconds.
    """
    action, reasons, lost, dropped = FailsafeAction.NONE, [], [], []
    for m in members:
        if m == self_id:
            continue
        seen = last_seen_s.get(m)
        stale = seen is None or now_s - seen > cfg.stale_s
        if stale or not alive.get(m, seen is not None):
            since = lost_since_s.get(m, now_s)
            if now_s - since >= cfg.hold_timeout_s and cfg.after_hold is AfterHold.CONTINUE:
                dropped.append(m)
                continue
            lost.append(m)
            if now_s - since >= cfg.hold_timeout_s and cfg.after_hold is AfterHold.LAND:
                action = max(action, FailsafeAction.LAND)
                reasons.append(f"uav{m} lost for {now_s - since:.0f} s: land")
            else:
                action = max(action, FailsafeAction.HOLD)
                reasons.append(f"uav{m} lost: hold")
    if 0 <= battery_pct < cfg.low_battery_pct:
        action = max(action, FailsafeAction.LAND)
        reasons.append(f"battery {battery_pct:.0f}% < {cfg.low_battery_pct:.0f}%: land")
    p = np.asarray(pos_enu_m, float)
    if np.all(np.isfinite(p)) and (np.any(p < np.asarray(bounds_min)) or np.any(p > np.asarray(bounds_max))):
        action = max(action, FailsafeAction.HOLD)
        reasons.append("outside the site bounds: hold")
    return Verdict(action, tuple(reasons), tuple(lost), tuple(dropped))
