"""Attitude controllers: AQCSM (3.22, 3.30), AdTSM (3.35-3.44), first-order SMC (2.5), ATSM (3.42-3.43)
and a cascaded PID like ArduCopter's (the Solo's built-in controller, the thesis's baseline).

All work per axis on Euler angles, as the thesis does (the small-angle reduction (3.13)-(3.17) with
nominal inertia I0), while the plant is the full model. Inputs: attitude (roll, pitch, yaw in rad, ZYX,
see :mod:`sitl.dynamics`), body rates (rad/s), the attitude setpoint (rad) and the step dt (s). Output:
body torques (N m) about x_B, y_B, z_B.

Error sign: we use e = Theta - Theta_d throughout (3.36), so that every law reads u = -gain * (...);
the thesis defines e = Theta_d - Theta in (3.19) for AQCSM, which with (3.22) as printed would be
positive feedback.

sigma_dot = e_ddot + lambda e_dot (3.37) is computed from the difference of Euler rates rather than of
sigma, so that a step of the setpoint does not put a spike into it.

Controllers are small mutable objects (adaptive gains, integrators); their design values are frozen
dataclasses. ``update`` is the scalar hot path, ``torque`` its numpy form.
"""

from __future__ import annotations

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


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _sat(x: float, width: float) -> float:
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


@dataclasses.dataclass(frozen=True, slots=True)
class AqcsmGains:
    """Table 3.3; alpha_max (alpha_M of (3.31)) is not tabulated, our choice."""

    alpha0: float = 1.24
    omega_bar: tuple = (200.0, 200.0, 200.0)
    alpha_min: tuple = (0.01, 0.02, 0.03)
    alpha_max: tuple = (3.0, 3.0, 3.0)
    eps: tuple = (0.7, 0.7, 0.7)
    eta: tuple = (0.01, 0.01, 0.01)


@dataclasses.dataclass(frozen=True, slots=True)
class AtsmGains:
    """(3.43), a fixed rule alpha = max(alpha_*, gamma |sigma|^rho); the thesis gives no values, ours."""

    alpha_star: tuple = (2.001, 2.001, 2.001)
    gamma: tuple = (0.5, 0.5, 0.5)
    rho: tuple = (1.0, 1.0, 1.0)
    mu: tuple = (0.25, 0.25, 0.25)


@dataclasses.dataclass(frozen=True, slots=True)
class SmcGains:
    """(2.5) on the manifold (3.18): u = u_eq - Q sign(sigma); Q above the 0.5 N m disturbance bound."""

    q: tuple = (0.6, 0.6, 0.6)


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


class AttitudeController:
    """Base: computes the tracking terms every sliding law uses."""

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
        e = (att[0] - att_d[0], att[1] - att_d[1], _wrap(att[2] - att_d[2]))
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

    def update(self, att: tuple, pqr: tuple, att_d: tuple, dt: float) -> tuple:
        raise NotImplementedError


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
        e, rates, sig, sdot, f = self._errors(att, pqr, att_d, dt)
        g, bl = self.g, self.sg.boundary
        out = []
        for i in range(3):
            s, a = sig[i], self.alpha[i]
            # (3.42): the weaker push mu*alpha while sigma is already heading to zero
            ut = -(g.mu[i] * a if s * sdot[i] <= 0.0 else a) * _sat(s, bl)
            out.append(self._ueq(rates, f, i) + ut)
            # (3.44)
            if a > g.alpha_min[i]:
                da = g.omega_bar[i] * abs(s) * (1.0 if abs(s) ** g.rho[i] - g.eps[i] > 0.0 else -1.0)
            else:
                da = g.eta[i]
            # the floor: below alpha_m (3.44) only grows, so a discrete decrease stops at alpha_m
            self.alpha[i] = min(max(a + da * dt, g.alpha_min[i]), g.alpha_max[i])
        return tuple(out)


class Atsm(AttitudeController):
    """Accelerated twisting SMC with the fixed one-stage rule (3.43) in (3.42), plus u_eq (3.40)."""

    kind = ControllerKind.ATSM

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None, gains: AtsmGains | None = None):
        self.g = gains or AtsmGains()
        super().__init__(params, sliding)

    def update(self, att, pqr, att_d, dt):
        e, rates, sig, sdot, f = self._errors(att, pqr, att_d, dt)
        g, bl = self.g, self.sg.boundary
        out = []
        for i in range(3):
            s = sig[i]
            a = max(g.alpha_star[i], g.gamma[i] * abs(s) ** g.rho[i])
            ut = -(g.mu[i] * a if s * sdot[i] <= 0.0 else a) * _sat(s, bl)
            out.append(self._ueq(rates, f, i) + ut)
        return tuple(out)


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


class Smc(AttitudeController):
    """Conventional first-order SMC (2.5) on the manifold (3.18): u = u_eq - Q sign(sigma)."""

    kind = ControllerKind.SMC

    def __init__(self, params: QuadParams, sliding: SlidingGains | None = None, gains: SmcGains | None = None):
        self.g = gains or SmcGains()
        super().__init__(params, sliding)

    def update(self, att, pqr, att_d, dt):
        e, rates, sig, sdot, f = self._errors(att, pqr, att_d, dt)
        bl = self.sg.boundary
        return tuple(self._ueq(rates, f, i) - self.g.q[i] * _sat(sig[i], bl) for i in range(3))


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
        g = self.g
        e = (att_d[0] - att[0], att_d[1] - att[1], _wrap(att_d[2] - att[2]))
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


CONTROLLERS = {ControllerKind.ADTSM: Adtsm, ControllerKind.AQCSM: Aqcsm, ControllerKind.SMC: Smc,
               ControllerKind.ATSM: Atsm, ControllerKind.PID: Pid}


def make_attitude_controller(kind: ControllerKind | str, params: QuadParams,
                             sliding: SlidingGains | None = None) -> AttitudeController:
    """A fresh controller of ``kind`` with its default (thesis) design values, using nominal ``params``."""
    return CONTROLLERS[ControllerKind(kind)](params, sliding)
