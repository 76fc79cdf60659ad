"""Accelerated twisting sliding-mode control, ATSM: the twisting term (3.42) with the fixed one-stage
gain rule (3.43), plus u_eq (3.40).
"""

from __future__ import annotations

import dataclasses

from sitl.control.attitude.base import AttitudeController, ControllerKind, SlidingGains, sat
from sitl.dynamics import QuadParams


@dataclasses.dataclass(frozen=True, slots=True)
class AtsmGains:
    """(3.43), a fixed rule alpha = max(alpha_*, gamma |sigma|^rho); the thesis gives no values, ours."""

    alpha_star: tuple = (2.001, 2.001, 2.001)
    gamma: tuple = (0.5, 0.5, 0.5)
    rho: tuple = (1.0, 1.0, 1.0)
    mu: tuple = (0.25, 0.25, 0.25)


class Atsm(AttitudeController):
    """Accelerated twisting SMC with the fixed one-stage rule (3.43) in (3.42), plus u_eq (3.40)."""

    kind = ControllerKind.ATSM

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None, gains: AtsmGains | None = None):
        self.g = gains or AtsmGains()
        super().__init__(params, sliding)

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
        e, rates, sig, sdot, f = self._errors(att, pqr, att_d, dt)
        g, bl = self.g, self.sg.boundary
        out = []
        for i in range(3):
            s = sig[i]
            a = max(g.alpha_star[i], g.gamma[i] * abs(s) ** g.rho[i])
            ut = -(g.mu[i] * a if s * sdot[i] <= 0.0 else a) * sat(s, bl)
            out.append(self._ueq(rates, f, i) + ut)
        return tuple(out)
