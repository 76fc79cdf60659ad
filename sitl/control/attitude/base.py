"""The template of the attitude laws: :class:`AttitudeController`, and what the sliding-mode laws share.

All laws work per axis on Euler angles, as the thesis does (the small-angle reduction (3.13)-(3.17) with
nominal inertia I0), while the plant is the full model (:mod:`sitl.dynamics`). Each law implements one
``update(att, pqr, att_d, dt) -> tau``, documented input by input.

Error sign: we use e = Theta - Theta_d throughout (3.36), so that every law reads u = -gain * (...);
the thesis defines e = Theta_d - Theta in (3.19) for AQCSM, which with (3.22) as printed would be
positive feedback.

sigma_dot = e_ddot + lambda e_dot (3.37) is computed from the difference of Euler rates rather than of
sigma, so that a step of the setpoint does not put a spike into it.

Controllers are small mutable objects (adaptive gains, integrators); their design values are frozen
dataclasses. ``update`` is the scalar hot path, ``torque`` its numpy form.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import math

import numpy as np

from sitl.dynamics import QuadParams, euler_rates_list


class ControllerKind(enum.StrEnum):
    ADTSM = "adtsm"
    AQCSM = "aqcsm"
    SMC = "smc"
    ATSM = "atsm"
    PID = "pid"


def wrap(a: float) -> float:
    """An angle (rad) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def sat(x: float, width: float) -> float:
    """sign(x), or x/width inside a boundary layer of ``width`` (0 = pure sign)."""
    if width > 0.0:
        y = x / width
        return 1.0 if y > 1.0 else (-1.0 if y < -1.0 else y)
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@dataclasses.dataclass(frozen=True, slots=True)
class SlidingGains:
    """Design values shared by the sliding-mode laws (Tables 3.3 and 3.4 where they give them)."""

    lam: tuple = (4.68, 4.68, 3.84)          # Lambda in (3.18), 1/s: Tables 3.3, 3.4
    # Boundary layer on sign(sigma), rad/s (0 = the pure sign of the thesis). Sampled at dt, a pure sign
    # law with gain alpha moves the body rate by alpha dt / I per step; on this relative-degree-one
    # manifold the twisting asymmetry (mu alpha vs alpha) then turns that into a biased period-2 limit
    # cycle, a steady error of ~alpha dt / (I lambda) (about 1 deg at 1 kHz). A layer that wide removes
    # it; :meth:`for_dt` sizes it for a sampling step. The default suits 1 kHz.
    boundary: float = 0.24
    sdot_tau_s: float = 0.005                 # low-pass time constant on sigma_dot, s (0 = raw difference)

    @staticmethod
    def for_dt(dt_s: float, alpha_nm: float = 2.12, inertia_kgm2: float = 8.85e-3) -> "SlidingGains":
        """Gains whose boundary layer is one step's rate increment alpha dt / I at ``dt_s`` and whose
        sigma_dot filter spans five steps."""
        return SlidingGains(boundary=alpha_nm * dt_s / inertia_kgm2, sdot_tau_s=5.0 * dt_s)


class AttitudeController(abc.ABC):
    """The template: ``update`` one control step; the base computes the tracking terms every sliding
    law uses. ``params``: the nominal vehicle (its inertia I0); ``sliding``: the manifold and boundary
    layer (:class:`SlidingGains`)."""

    kind: ControllerKind

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None):
        inertia = params.inertia()
        self.i0 = (float(inertia[0, 0]), float(inertia[1, 1]), float(inertia[2, 2]))
        self.sg = sliding or SlidingGains()
        self.reset()

    def reset(self) -> None:
        self._prev_rates: tuple | None = None
        self._sdot = [0.0, 0.0, 0.0]

    @property
    def gains(self) -> tuple | None:
        """The current adaptive gains (one per axis), or None for a fixed-gain law."""
        return None

    def torque(self, att_rpy_rad, rates_pqr_radps, att_d_rpy_rad, dt_s: float) -> np.ndarray:
        """Body torques (N m) for the given attitude, body rates and setpoint; numpy in and out."""
        return np.array(self.update(tuple(float(v) for v in att_rpy_rad), tuple(float(v) for v in rates_pqr_radps),
                                    tuple(float(v) for v in att_d_rpy_rad), dt_s))

    def _errors(self, att: tuple, pqr: tuple, att_d: tuple, dt: float):
        """e, e_dot, sigma (3.36) and sigma_dot (3.37) per axis, plus f(X) (3.17)."""
        rates = euler_rates_list(att[0], att[1], pqr[0], pqr[1], pqr[2])
        prev = self._prev_rates if self._prev_rates is not None else rates
        self._prev_rates = rates
        lam = self.sg.lam
        e = (att[0] - att_d[0], att[1] - att_d[1], wrap(att[2] - att_d[2]))
        sig = tuple(rates[i] + lam[i] * e[i] for i in range(3))
        raw = [(rates[i] - prev[i]) / dt + lam[i] * rates[i] for i in range(3)]
        tau = self.sg.sdot_tau_s
        if tau > 0.0:
            k = dt / (tau + dt)
            self._sdot = [self._sdot[i] + k * (raw[i] - self._sdot[i]) for i in range(3)]
            sdot = tuple(self._sdot)
        else:
            sdot = tuple(raw)
        ixx, iyy, izz = self.i0
        p, q, r = pqr
        f = ((iyy - izz) * q * r, (izz - ixx) * p * r, (ixx - iyy) * p * q)
        return e, rates, sig, sdot, f

    def _ueq(self, rates: tuple, f: tuple, i: int) -> float:
        """(3.40) with a piecewise-constant setpoint (X1d_ddot = 0)."""
        return self.i0[i] * (-self.sg.lam[i] * rates[i]) - f[i]

    @abc.abstractmethod
    def update(self, att: tuple, pqr: tuple, att_d: tuple, dt: float) -> tuple:
        """Body torques for one control step.

        Inputs:
            att, attitude (roll phi, pitch theta, yaw psi), rad: ZYX Euler angles of the FLU body in ENU
            pqr, body rates (p, q, r) about x_B, y_B, z_B, rad/s
            att_d, attitude setpoint (phi_d, theta_d, psi_d), rad
            dt, control step, s
        Output:
            tau, body torques (tau_x, tau_y, tau_z) about x_B, y_B, z_B, N m
        """
