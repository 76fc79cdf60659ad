"""Conventional first-order sliding-mode control (2.5) on the manifold (3.18): u = u_eq - Q sign(sigma),
the thesis's baseline.
"""

from __future__ import annotations

import dataclasses

from sitl.control.attitude.base import AttitudeController, ControllerKind, SlidingGains, sat
from sitl.dynamics import QuadParams


@dataclasses.dataclass(frozen=True, slots=True)
class SmcGains:
    """(2.5) on the manifold (3.18): u = u_eq - Q sign(sigma); Q above the 0.5 N m disturbance bound."""

    q: tuple = (0.6, 0.6, 0.6)


class Smc(AttitudeController):
    """Conventional first-order SMC (2.5) on the manifold (3.18): u = u_eq - Q sign(sigma)."""

    kind = ControllerKind.SMC

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None, gains: SmcGains | None = None):
        self.g = gains or SmcGains()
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
        bl = self.sg.boundary
        return tuple(self._ueq(rates, f, i) - self.g.q[i] * sat(sig[i], bl) for i in range(3))
