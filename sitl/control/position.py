"""Position loop outside the attitude loop: a kinematic reference shaper (speed and acceleration
limits, like ArduCopter's WPNAV/PSC square-root controller), a position-velocity PID, and the map from
the wanted acceleration and yaw to attitude setpoint and collective thrust.

Frames: world ENU (m, m/s), yaw from east counter-clockwise (rad); attitude ZYX in FLU body (see
:mod:`sitl.dynamics`). Thrust in N. Scalar math (called at 50 Hz from the vehicle loop).
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True, slots=True)
class PositionGains:
    """ArduCopter-like defaults: PSC_POSXY_P 1, PSC_VELXY_P 2 / I 1, PSC_POSZ_P 1, PSC_VELZ_P 5 (here as
    acceleration per velocity error), ANGLE_MAX 30 deg."""

    pos_p_xy: float = 1.0
    vel_p_xy: float = 3.0
    vel_i_xy: float = 0.5
    pos_p_z: float = 1.0
    vel_p_z: float = 4.0
    vel_i_z: float = 2.0
    i_max_mps2: float = 2.0
    # vertical integrator range: it also learns the hover thrust (ArduCopter's MOT_THST_HOVER), so it
    # must cover the 0.8 kg payload, +53 % of the nominal weight
    i_max_z_mps2: float = 7.0
    angle_max_rad: float = math.radians(30.0)
    accel_z_max_mps2: float = 12.0


def sqrt_controller(err: float, p: float, accel: float) -> float:
    """ArduPilot's sqrt_controller: linear near zero, sqrt(2 a d) far away (velocity for a distance)."""
    if accel <= 0.0:
        return p * err
    lin = accel / (p * p)
    if abs(err) > lin:
        return math.copysign(math.sqrt(2.0 * accel * (abs(err) - 0.5 * lin)), err)
    return p * err


class ReferenceShaper:
    """A moving reference (pos, vel in ENU) that approaches a goal position, or follows a goal velocity,
    within horizontal speed ``speed_xy``, climb ``speed_up``, descent ``speed_dn`` (m/s) and accelerations
    ``accel_xy`` / ``accel_z`` (m/s^2)."""

    __slots__ = ("pos", "vel", "acc", "goal_pos", "goal_vel", "goal_ff", "speed_xy", "speed_up", "speed_dn", "accel_xy",
                 "accel_z", "jerk_xy", "jerk_z")

    def __init__(self, pos_enu_m, speed_xy=5.0, speed_up=2.5, speed_dn=1.5, accel_xy=2.5, accel_z=1.0,
                 jerk_xy=5.0, jerk_z=5.0):
        self.pos = [float(v) for v in pos_enu_m]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]
        # jerk limits (PSC_JERK_XY / PSC_JERK_Z, 5 m/s^3 by default): the attitude loop needs time to tilt
        self.jerk_xy, self.jerk_z = jerk_xy, jerk_z
        self.goal_pos: list | None = list(self.pos)
        self.goal_vel: list | None = None
        self.goal_ff: list | None = None      # velocity of a moving position goal (m/s)
        self.speed_xy, self.speed_up, self.speed_dn = speed_xy, speed_up, speed_dn
        self.accel_xy, self.accel_z = accel_xy, accel_z

    def reset(self, pos_enu_m, vel_enu_mps=(0.0, 0.0, 0.0)) -> None:
        self.pos = [float(v) for v in pos_enu_m]
        self.vel = [float(v) for v in vel_enu_mps]
        self.acc = [0.0, 0.0, 0.0]
        self.goal_pos, self.goal_vel, self.goal_ff = list(self.pos), None, None

    def set_position(self, pos_enu_m, vel_ff_enu_mps=None) -> None:
        """A position goal; with ``vel_ff_enu_mps`` a moving one (ArduCopter's pos+vel target): the goal
        advances at that velocity and the velocity is fed forward."""
        self.goal_pos, self.goal_vel = [float(v) for v in pos_enu_m], None
        self.goal_ff = None if vel_ff_enu_mps is None else [float(v) for v in vel_ff_enu_mps]

    def set_velocity(self, vel_enu_mps) -> None:
        self.goal_pos, self.goal_vel, self.goal_ff = None, [float(v) for v in vel_enu_mps], None

    def update(self, dt: float) -> tuple:
        """Advance by ``dt`` s; returns (pos, vel, acc) of the reference."""
        if self.goal_pos is not None:
            ff = self.goal_ff or (0.0, 0.0, 0.0)
            if self.goal_ff is not None:
                self.goal_pos = [self.goal_pos[i] + ff[i] * dt for i in range(3)]
            dx, dy = self.goal_pos[0] - self.pos[0], self.goal_pos[1] - self.pos[1]
            d = math.hypot(dx, dy)
            v = min(self.speed_xy, abs(sqrt_controller(d, 0.7, 0.6 * self.accel_xy)))
            want = [ff[0] + v * dx / d, ff[1] + v * dy / d] if d > 1e-9 else [ff[0], ff[1]]
            lim = max(self.speed_xy, math.hypot(ff[0], ff[1]))
            h = math.hypot(want[0], want[1])
            if h > lim:
                want = [want[0] * lim / h, want[1] * lim / h]
            dz = self.goal_pos[2] - self.pos[2]
            vz = ff[2] + sqrt_controller(dz, 0.7, 0.6 * self.accel_z)
            want.append(min(max(self.speed_up, ff[2]), max(-max(self.speed_dn, -ff[2]), vz)))
        else:
            gv = self.goal_vel
            h = math.hypot(gv[0], gv[1])
            k = min(1.0, self.speed_xy / h) if h > 0 else 1.0
            want = [gv[0] * k, gv[1] * k, min(self.speed_up, max(-self.speed_dn, gv[2]))]
        # acceleration- and jerk-limited approach to the wanted velocity (horizontal as a vector):
        # the wanted acceleration is K (want - vel), K chosen so that the jerk limit is just reachable
        kx = self.jerk_xy / max(self.accel_xy, 1e-6)
        ax, ay = kx * (want[0] - self.vel[0]), kx * (want[1] - self.vel[1])
        na = math.hypot(ax, ay)
        if na > self.accel_xy:
            ax, ay = ax * self.accel_xy / na, ay * self.accel_xy / na
        kz = self.jerk_z / max(self.accel_z, 1e-6)
        az = max(-self.accel_z, min(self.accel_z, kz * (want[2] - self.vel[2])))
        jx, jy = ax - self.acc[0], ay - self.acc[1]
        nj = math.hypot(jx, jy)
        lim = self.jerk_xy * dt
        if nj > lim:
            jx, jy = jx * lim / nj, jy * lim / nj
        jz = max(-self.jerk_z * dt, min(self.jerk_z * dt, az - self.acc[2]))
        self.acc = [self.acc[0] + jx, self.acc[1] + jy, self.acc[2] + jz]
        acc = tuple(self.acc)
        self.vel = [self.vel[i] + acc[i] * dt for i in range(3)]
        self.pos = [self.pos[i] + self.vel[i] * dt for i in range(3)]
        if self.goal_pos is not None and self.goal_ff is None:
            # land exactly on the goal once the sqrt profile has brought us within a step
            for i in range(3):
                if abs(self.goal_pos[i] - self.pos[i]) < 1e-4 and abs(self.vel[i]) < 1e-3:
                    self.pos[i], self.vel[i], self.acc[i] = self.goal_pos[i], 0.0, 0.0
        return tuple(self.pos), tuple(self.vel), acc


class PositionController:
    """Position-velocity PID to an acceleration, then to (roll, pitch, yaw) setpoint and thrust (N).

    The thrust vector m (a + g e_z) fixes the body z axis (third column of R, (3.3)); with the wanted yaw
    that gives roll and pitch. Thrust is corrected for the actual tilt (1 / cos phi cos theta)."""

    def __init__(self, mass_kg: float, g_mps2: float = 9.81, gains: PositionGains | None = None):
        self.m, self.g = mass_kg, g_mps2
        self.k = gains or PositionGains()
        self.reset()

    def reset(self) -> None:
        self.integ = [0.0, 0.0, 0.0]

    def update(self, pos: tuple, vel: tuple, att: tuple, ref_pos: tuple, ref_vel: tuple, ref_acc: tuple,
               yaw_d: float, dt: float) -> tuple:
        """Returns ((roll_d, pitch_d, yaw_d) rad, thrust N)."""
        k = self.k
        ev = [ref_vel[0] + k.pos_p_xy * (ref_pos[0] - pos[0]) - vel[0],
              ref_vel[1] + k.pos_p_xy * (ref_pos[1] - pos[1]) - vel[1],
              ref_vel[2] + k.pos_p_z * (ref_pos[2] - pos[2]) - vel[2]]
        ki = (k.vel_i_xy, k.vel_i_xy, k.vel_i_z)
        lim = (k.i_max_mps2, k.i_max_mps2, k.i_max_z_mps2)
        for i in range(3):
            self.integ[i] = max(-lim[i], min(lim[i], self.integ[i] + ki[i] * ev[i] * dt))
        ax = ref_acc[0] + k.vel_p_xy * ev[0] + self.integ[0]
        ay = ref_acc[1] + k.vel_p_xy * ev[1] + self.integ[1]
        az = max(-0.8 * self.g, min(k.accel_z_max_mps2, ref_acc[2] + k.vel_p_z * ev[2] + self.integ[2]))
        az_tot = az + self.g
        # tilt limit: horizontal acceleration at most (az + g) tan(angle_max)
        amax = az_tot * math.tan(k.angle_max_rad)
        ah = math.hypot(ax, ay)
        if ah > amax:
            ax, ay = ax * amax / ah, ay * amax / ah
        c, s = math.cos(yaw_d), math.sin(yaw_d)
        axb, ayb = c * ax + s * ay, -s * ax + c * ay
        # body z = (s_theta c_phi, -s_phi, c_theta c_phi) in the yaw frame, see (3.3)
        norm = math.sqrt(axb * axb + ayb * ayb + az_tot * az_tot)
        pitch = math.atan2(axb, az_tot)
        roll = math.asin(max(-1.0, min(1.0, -ayb / norm)))
        tilt = max(0.5, math.cos(att[0]) * math.cos(att[1]))
        thrust = self.m * az_tot / tilt
        return (roll, pitch, yaw_d), thrust
