"""GUIDED mode's targets (https://ardupilot.org/copter/docs/ac2_guidedmode.html): position targets
persist, velocity targets stop after GUID_TIMEOUT without an update, a position with a velocity is a
moving position whose velocity times out; yaw, yaw rate, or (WP_YAW_BEHAVIOR) yaw toward the target.

All in the vehicle's home-relative ENU frame (m, m/s), yaw from east (rad), simulated seconds.
"""

from __future__ import annotations

import math

from sitl.sim import Sim

#: A yaw-rate target moves the yaw target this far ahead, s
YAW_RATE_LOOKAHEAD_S = 0.25
#: Yaw toward a position target only farther than this, m (WP_YAW_BEHAVIOR)
YAW_TOWARD_MIN_DISTANCE_M = 2.0


def bearing_to(sim: Sim, xy) -> float | None:
    """ENU yaw (rad) from the vehicle to ``xy`` (m), None when closer than YAW_TOWARD_MIN_DISTANCE_M."""
    x, y = sim.pos_enu_m[:2]
    dx, dy = xy[0] - x, xy[1] - y
    return math.atan2(dy, dx) if math.hypot(dx, dy) > YAW_TOWARD_MIN_DISTANCE_M else None


def stopping_point(sp) -> tuple:
    """Where the reference shaper ``sp`` can stop from its velocity (m, ENU): v^2 / 2a plus the jerk
    ramp v a / 2j, per axis (AC_PosControl's stopping point)."""
    v = sp.vel
    out = []
    for i in range(3):
        a, j = (sp.accel_xy, sp.jerk_xy) if i < 2 else (sp.accel_z, sp.jerk_z)
        out.append(sp.pos[i] + v[i] * abs(v[i]) / (2 * a) + v[i] * a / (2 * j))
    return tuple(out)


class GuidedTargets:
    """The live GUIDED target of one vehicle's flying core."""

    def __init__(self, sim: Sim) -> None:
        self.sim = sim
        self.vel_target_at_s: float | None = None
        self.yaw_rate_radps: float | None = None

    def clear(self) -> None:
        """On a mode change: no velocity timeout, no yaw rate."""
        self.vel_target_at_s = None
        self.yaw_rate_radps = None

    def update(self, t_s: float, guid_timeout_s: float) -> None:
        """At the vehicle logic rate: time out a stale velocity; follow a yaw rate."""
        sim = self.sim
        if self.vel_target_at_s is not None and t_s - self.vel_target_at_s > guid_timeout_s:
            # ArduCopter on a stale target: velocity-only -> stop; position+velocity -> keep the
            # position, drop the velocity
            if sim.shaper.goal_pos is not None:
                sim.shaper.goal_ff = None
            else:
                sim.shaper.set_velocity((0.0, 0.0, 0.0))
            self.vel_target_at_s = None
        if self.yaw_rate_radps is not None:
            sim.yaw_target = sim.yaw_ref + self.yaw_rate_radps * YAW_RATE_LOOKAHEAD_S

    def set(self, t_s: float, pos_enu_m=None, vel_enu_mps=None, yaw_enu_rad: float | None = None,
            yaw_rate_radps: float | None = None, yaw_toward: bool = True) -> None:
        """A position (m) and/or velocity (m/s) target, and a yaw (rad) or yaw rate (rad/s); without
        either and with ``yaw_toward``, turn toward a position target."""
        sim = self.sim
        if pos_enu_m is not None:
            ff = None if vel_enu_mps is None else tuple(float(v) for v in vel_enu_mps)
            sim.shaper.set_position(tuple(float(v) for v in pos_enu_m), ff)
            self.vel_target_at_s = None if ff is None else t_s
            if yaw_enu_rad is None and yaw_rate_radps is None and yaw_toward:
                b = bearing_to(sim, pos_enu_m[:2])
                if b is not None:
                    sim.yaw_target = b
        elif vel_enu_mps is not None:
            sim.shaper.set_velocity(tuple(float(v) for v in vel_enu_mps))
            self.vel_target_at_s = t_s
        if yaw_enu_rad is not None:
            sim.yaw_target = float(yaw_enu_rad)
            self.yaw_rate_radps = None
        elif yaw_rate_radps is not None:
            self.yaw_rate_radps = float(yaw_rate_radps)

    def condition_yaw(self, angle_deg: float, rate_dps: float, direction: int, relative: bool) -> None:
        """MAV_CMD_CONDITION_YAW: heading (deg from north, or relative with direction +1 cw / -1 ccw),
        at ``rate_dps`` (deg/s; <= 0 keeps the current limit)."""
        sim = self.sim
        heading = math.pi / 2 - sim.yaw_ref
        if relative:
            target = heading + math.radians(angle_deg) * (1 if direction >= 0 else -1)
        else:
            target = math.radians(angle_deg)
        sim.yaw_target = math.pi / 2 - target
        if rate_dps > 0:
            sim.yaw_rate_max = math.radians(rate_dps)
        self.yaw_rate_radps = None
