"""Adaptive quasi-continuous second-order sliding-mode control, AQCSM: the law (3.22) with the gain
adaptation (3.30) (Table 3.3).
"""

from __future__ import annotations

import dataclasses
import math

from sitl.control.attitude.base import AttitudeController, ControllerKind, SlidingGains
from sitl.dynamics import QuadParams


@dataclasses.dataclass(frozen=True, slots=True)
class AqcsmGains:
    """Table 3.3; alpha_max (alpha_M of (3.31)) is not tabulated, our choice."""

    alpha0: float = 1.24
    omega_bar: tuple = (200.0, 200.0, 200.0)
    alpha_min: tuple = (0.01, 0.02, 0.03)
    alpha_max: tuple = (3.0, 3.0, 3.0)
    eps: tuple = (0.7, 0.7, 0.7)
    eta: tuple = (0.01, 0.01, 0.01)


class Aqcsm(AttitudeController):
    """Adaptive quasi-continuous second-order SMC: (3.22) with the gain law (3.30)."""

    kind = ControllerKind.AQCSM

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None, gains: AqcsmGains | None = None):
        self.g = gains or AqcsmGains()
        super().__init__(params, sliding)

    def reset(self) -> None:
        super().reset()
        self.alpha = [self.g.alpha0] * 3

    @property
    def gains(self) -> tuple:
        return tuple(self.alpha)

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
        g = self.g
        out = []
        for i in range(3):
            s, sd, a = sig[i], sdot[i], self.alpha[i]
            root = math.sqrt(abs(s))
            den = abs(sd) + root
            # (3.22); continuous except at sigma = sigma_dot = 0, where u = 0
            out.append(-a * (sd + math.copysign(root, s)) / den if den > 1e-12 else 0.0)
            # (3.30)
            if a > g.alpha_min[i]:
                da = g.omega_bar[i] * abs(s) * (1.0 if abs(s) - g.eps[i] > 0.0 else -1.0)
            else:
                da = g.eta[i]
            self.alpha[i] = min(max(a + da * dt, g.alpha_min[i]), g.alpha_max[i])
        return tuple(out)
