"""Adaptive twisting sliding-mode control, AdTSM (thesis 3.35-3.44, Table 3.4): u = u_eq + u_T (3.35)
with u_eq (3.40), the twisting term (3.42) and the gain adaptation (3.44).
"""

from __future__ import annotations

import dataclasses

from sitl.control.attitude.base import AttitudeController, ControllerKind, SlidingGains, sat
from sitl.dynamics import QuadParams


@dataclasses.dataclass(frozen=True, slots=True)
class AdtsmGains:
    """Table 3.4."""

    omega_bar: tuple = (200.0, 200.0, 200.0)
    alpha_min: tuple = (2.001, 2.001, 2.001)   # alpha_m, the adaptation threshold
    alpha_max: tuple = (2.12, 2.12, 2.12)      # alpha_M
    rho: tuple = (3.0, 3.0, 3.0)
    mu: tuple = (0.25, 0.25, 0.25)
    eps: tuple = (0.6, 0.6, 0.6)
    eta: tuple = (0.01, 0.01, 0.01)


class Adtsm(AttitudeController):
    """Adaptive twisting SMC: u = u_eq + u_T (3.35), u_eq (3.40), twisting (3.42), adaptation (3.44)."""

    kind = ControllerKind.ADTSM

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None, gains: AdtsmGains | None = None):
        self.g = gains or AdtsmGains()
        super().__init__(params, sliding)

    def reset(self) -> None:
        super().reset()
        self.alpha = list(self.g.alpha_min)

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
        g, bl = self.g, self.sg.boundary
        out = []
        for i in range(3):
            s, a = sig[i], self.alpha[i]
            # (3.42): the weaker push mu*alpha while sigma is already heading to zero
            ut = -(g.mu[i] * a if s * sdot[i] <= 0.0 else a) * sat(s, bl)
            out.append(self._ueq(rates, f, i) + ut)
            # (3.44)
            if a > g.alpha_min[i]:
                da = g.omega_bar[i] * abs(s) * (1.0 if abs(s) ** g.rho[i] - g.eps[i] > 0.0 else -1.0)
            else:
                da = g.eta[i]
            # the floor: below alpha_m (3.44) only grows, so a discrete decrease stops at alpha_m
            self.alpha[i] = min(max(a + da * dt, g.alpha_min[i]), g.alpha_max[i])
        return tuple(out)
