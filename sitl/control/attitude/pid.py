"""A cascaded angle-P / rate-PID like ArduCopter's AC_AttitudeControl (the Solo's built-in controller,
the thesis's baseline).
"""

from __future__ import annotations

import dataclasses
import math

from sitl.control.attitude.base import AttitudeController, ControllerKind, SlidingGains, wrap
from sitl.dynamics import QuadParams


@dataclasses.dataclass(frozen=True, slots=True)
class PidGains:
    """ArduCopter-style cascade: angle P -> rate target -> rate PID, expressed as angular acceleration
    (so torque = I0 * output). ATC_ANG_*_P = 4.5 are ArduCopter's defaults; the rate gains give ~25 rad/s
    rate-loop bandwidth, as a tuned Solo has."""

    ang_p: tuple = (4.5, 4.5, 4.5)
    rate_p: tuple = (25.0, 25.0, 10.0)
    rate_i: tuple = (25.0, 25.0, 10.0)
    rate_d: tuple = (0.4, 0.4, 0.0)
    rate_max: tuple = (3.5, 3.5, 1.6)          # rad/s: ~200 deg/s roll/pitch, ~90 deg/s yaw
    i_max: tuple = (1.0, 1.0, 1.0)             # N m of integrator authority


class Pid(AttitudeController):
    """Cascaded angle-P / rate-PID, the structure of ArduCopter's AC_AttitudeControl (no input shaping)."""

    kind = ControllerKind.PID

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None, gains: PidGains | None = None):
        self.g = gains or PidGains()
        super().__init__(params, sliding)

    def reset(self) -> None:
        super().reset()
        self.integ = [0.0, 0.0, 0.0]
        self.prev_err = None

    def update(self, att, pqr, att_d, dt):
        """One step of the law.

        Inputs:
            att, attitude (roll phi, pitch theta, yaw psi), rad: ZYX Euler angles of the FLU body in ENU
            pqr, body rates (p, q, r) about x_B, y_B, z_B, rad/s
            att_d, attitude setpoint (phi_d, theta_d, psi_d), rad
            dt, control step, s
        Output:
            tau, body torques (tau_x, tau_y, tau_z) about x_B, y_B, z_B, N m
        """
        g = self.g
        e = (att_d[0] - att[0], att_d[1] - att[1], wrap(att_d[2] - att[2]))
        # angle error -> Euler-rate target -> body-rate target through H (3.1)
        rd = [max(-g.rate_max[i], min(g.rate_max[i], g.ang_p[i] * e[i])) for i in range(3)]
        sf, cf = math.sin(att[0]), math.cos(att[0])
        st, ct = math.sin(att[1]), math.cos(att[1])
        wd = (rd[0] - st * rd[2], cf * rd[1] + ct * sf * rd[2], -sf * rd[1] + ct * cf * rd[2])
        err = tuple(wd[i] - pqr[i] for i in range(3))
        prev = self.prev_err if self.prev_err is not None else err
        self.prev_err = err
        out = []
        for i in range(3):
            ii = self.i0[i]
            lim = g.i_max[i] / ii
            self.integ[i] = max(-lim, min(lim, self.integ[i] + g.rate_i[i] * err[i] * dt))
            acc = g.rate_p[i] * err[i] + self.integ[i] + g.rate_d[i] * (err[i] - prev[i]) / dt
            out.append(ii * acc)
        return tuple(out)
