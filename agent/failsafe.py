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
import math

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


def is_stale(seen_s: float | None, now_s: float, stale_s: float) -> bool:
    """Whether a member last heard at ``seen_s`` (monotonic s; None: never) is
    stale at ``now_s``: the one staleness rule of the agent."""
    return seen_s is None or now_s - seen_s > stale_s


def is_lost(seen_s: float | None, alive: bool, now_s: float, stale_s: float) -> bool:
    """A member is lost when its state is stale or its liveliness token is gone."""
    return is_stale(seen_s, now_s, stale_s) or not alive


def update_lost_since(lost_since_s: dict[int, float], *, now_s: float, members: tuple[int, ...], self_id: int,
                      last_seen_s: dict[int, float], alive: dict[int, bool], stale_s: float) -> dict[int, float]:
    """When each lost member was first seen lost (s), for :func:`evaluate`:
    members lost now keep their first time (or get ``now_s``), the others leave."""
    out = {}
    for m in members:
        if m == self_id:
            continue
        seen = last_seen_s.get(m)
        if is_lost(seen, alive.get(m, seen is not None), now_s, stale_s):
            out[m] = lost_since_s.get(m, now_s)
    return out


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
        if is_lost(seen, alive.get(m, seen is not None), now_s, cfg.stale_s):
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
    # scalar comparisons: this runs at every control tick, on three numbers
    p = [float(v) for v in pos_enu_m]
    if all(map(math.isfinite, p)) and any(v < lo or v > hi for v, lo, hi in zip(p, bounds_min, bounds_max)):
        action = max(action, FailsafeAction.HOLD)
        reasons.append("outside the site bounds: hold")
    return Verdict(action, tuple(reasons), tuple(lost), tuple(dropped))
