"""Rigid-body dynamics of a 3DR Solo (thesis section 3.2) plus translation, motors and wind.

Frames. World: local ENU (x east, y north, z up, metres, origin = home on the
ground). Body: FLU (x forward, y left, z up along the rotor axes, as the
thesis puts the rotor axes along +z_B). In this z-up pair the rotation (3.3)
and the mixing (3.11) are consistent: motor 1 is at +x_B, 2 at +y_B, 3 at
-x_B, 4 at -y_B; 1 and 3 turn counter-clockwise. Euler angles are ZYX:
roll ``phi``, pitch ``theta``, yaw ``psi`` (from east, counter-clockwise).

State vector (16 floats)::

    0:3   pos_enu_m        3:6   vel_enu_mps
    6:9   att_rpy_rad      9:12  rates_pqr_radps (body)
    12:16 motor_thrust_n   (F1..F4, each with a first-order lag)

Rotation: the full model, omega = H theta_dot (3.1, 3.2) inverted exactly,
I omega_dot = tau + tau_b + tau_p - tau_a + d (3.10 with 3.4-3.9), with a full
3x3 inertia so that the off-diagonal uncertainty of Table 3.2 can be applied.
Translation: m a = R [0, 0, F] - m g e_z - drag(v - wind) + f_ext.

The public functions take and return numpy arrays. The hot path
(:func:`rk4_step_list`) works on Python lists with ``math``: with 16 states,
numpy's per-call overhead costs more than the arithmetic (see bench/sitl_rtf.py).

Parameter sources (Table 3.1 for m, l, I; the rest estimated, see
:class:`QuadParams` field comments).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

G_MPS2 = 9.81  # Table 3.1
N_STATE = 16


@dataclasses.dataclass(frozen=True, slots=True)
class QuadParams:
    """Physical parameters of the simulated Solo (SI units)."""

    mass_kg: float = 1.50            # Table 3.1
    arm_m: float = 0.205             # Table 3.1, l
    inertia_kgm2: tuple = ((8.85e-3, 0.0, 0.0), (0.0, 15.5e-3, 0.0), (0.0, 0.0, 23.09e-3))  # Table 3.1
    g_mps2: float = G_MPS2
    # Per-motor thrust limit. Solo: 880 Kv motors, 10x4.5 props, 4S: typical static-thrust tables give
    # 0.85-0.95 kgf per motor. 8.5 N makes hover 43 % of full thrust, and with the Solo's maximum
    # payload of 0.8 kg (thesis 3.6.1) hover needs 66 %, the usual limit for controllable flight.
    motor_max_n: float = 8.5
    motor_min_n: float = 0.0
    motor_tau_s: float = 0.03        # spin-up lag of a 10" prop on a 880 Kv motor: 20-50 ms typical
    torque_coeff_m: float = 0.016    # c in (3.11): k_m / k_f for a 10x4.5 prop (C_Q / C_T * D ~ 0.016 m)
    thrust_coeff: float = 1.35e-5    # k_f, F = k_f Omega^2: hover 3.7 N at ~5000 rpm, max 8.5 N at ~7600 rpm
    rotor_inertia_kgm2: float = 7.5e-5   # I_r: 12 g 10" prop (m L^2 / 12) plus motor bell
    aero_friction: tuple = (5e-5, 5e-5, 5e-5)  # k_a in (3.9), N m s^2
    drag_lin_kgps: float = 0.05      # linear (rotor) drag
    drag_quad_kgpm: float = 0.037    # 0.5 rho Cd A with Cd A ~ 0.06 m^2: drag = weight*tan(30 deg) at 15 m/s
    # Battery: Solo smart battery 4S 5200 mAh, 14.8 V, 77 Wh. Power from momentum theory
    # P = T^1.5 / (eta sqrt(2 rho A)) per motor, prop disc A = pi 0.127^2, eta (figure of merit x motor x
    # ESC) = 0.45, plus 8 W avionics: hover ~186 W, 85 % usable -> ~21 min (3DR: "up to 20-25 min").
    battery_wh: float = 77.0
    battery_cells: int = 4
    battery_r_ohm: float = 0.03
    battery_usable: float = 0.85
    power_eta: float = 0.45
    prop_disc_m2: float = math.pi * 0.127 ** 2
    avionics_w: float = 8.0
    rho_kgpm3: float = 1.225

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.g_mps2

    def inertia(self) -> np.ndarray:
        return np.array(self.inertia_kgm2, float)

    def with_payload(self, payload_kg: float, delta_inertia: np.ndarray | None = None) -> "QuadParams":
        """Parameters with a payload (kg) and an inertia change (3x3, kg m^2) added."""
        inertia = self.inertia() + (np.zeros((3, 3)) if delta_inertia is None else np.asarray(delta_inertia))
        return dataclasses.replace(self, mass_kg=self.mass_kg + payload_kg,
                                   inertia_kgm2=tuple(tuple(float(v) for v in row) for row in inertia))


#: Table 3.2, the inertia uncertainty. Read as absolute kg m^2 it would be 55 times the nominal Ixx and
#: five times m l^2 of the whole vehicle, which no 2.3 kg quadcopter has; we read it as fractions of the
#: nominal inertia: Delta I_ij = T_ij sqrt(I_ii I_jj). See :func:`table_3_2_delta_inertia`.
TABLE_3_2 = ((0.4825, 0.0044, -0.0077), (0.0044, 0.2437, 0.0115), (-0.0077, 0.0115, 0.2437))
PAYLOAD_MAX_KG = 0.8  # thesis 3.6.1: "the Solo's most capable payload of 0.8 kg"


def table_3_2_delta_inertia(params: QuadParams) -> np.ndarray:
    """Delta I (kg m^2) of Table 3.2 scaled by the nominal inertia (see :data:`TABLE_3_2`)."""
    d = np.sqrt(np.diag(params.inertia()))
    return np.asarray(TABLE_3_2) * np.outer(d, d)


def mix(torque_nm, thrust_n: float, params: QuadParams) -> np.ndarray:
    """Invert (3.11): body torques (tau_phi, tau_theta, tau_psi) N m and total thrust N -> F1..F4 N."""
    tx, ty, tz = (float(v) for v in torque_nm)
    return np.array(mix_list(tx, ty, tz, float(thrust_n), params.arm_m, params.torque_coeff_m))


def mix_list(tx: float, ty: float, tz: float, f: float, arm: float, c: float) -> list:
    """Scalar form of :func:`mix` (unsaturated)."""
    a = 0.25 * f
    yaw = 0.25 * tz / c
    return [a - 0.5 * ty / arm - yaw, a + 0.5 * tx / arm + yaw, a + 0.5 * ty / arm - yaw, a - 0.5 * tx / arm + yaw]


def mix_saturated(tx: float, ty: float, tz: float, f: float, params: QuadParams) -> list:
    """Motor commands within [min, max] for the wanted torques and thrust.

    Like ArduCopter's mixer, yaw gives way first, then roll/pitch are scaled, so that
    thrust and attitude keep authority when a motor saturates. Scalar code: it runs at 400 Hz."""
    lo, hi = params.motor_min_n, params.motor_max_n
    arm = params.arm_m
    f = min(max(f, 4 * lo), 4 * hi)
    a = 0.25 * f
    # roll/pitch part, scaled into the headroom around the collective: motors 1..4 get
    # (-py, px, py, -px) with py = 0.5 ty / arm, px = 0.5 tx / arm
    py, px = 0.5 * ty / arm, 0.5 * tx / arm
    head = min(a - lo, hi - a)
    peak = max(abs(px), abs(py))
    if peak > head:
        k = head / peak if peak > 0 else 0.0
        px, py = px * k, py * k
    yaw = 0.25 * tz / params.torque_coeff_m
    # the room yaw has: the smallest distance of any roll/pitch-mixed motor from a limit
    m = max(abs(px), abs(py))
    room = min(a - m - lo, hi - a - m)
    if abs(yaw) > room:
        yaw = math.copysign(max(room, 0.0), yaw)
    m1, m2, m3, m4 = a - py - yaw, a + px + yaw, a + py - yaw, a - px + yaw
    return [lo if m1 < lo else hi if m1 > hi else m1, lo if m2 < lo else hi if m2 > hi else m2,
            lo if m3 < lo else hi if m3 > hi else m3, lo if m4 < lo else hi if m4 > hi else m4]


def body_torques(thrust_n, params: QuadParams) -> np.ndarray:
    """(3.4)-(3.6) with c of (3.11): F1..F4 (N) -> (tau_phi, tau_theta, tau_psi) N m."""
    f1, f2, f3, f4 = (float(v) for v in thrust_n)
    return np.array([params.arm_m * (f2 - f4), params.arm_m * (f3 - f1),
                     params.torque_coeff_m * (-f1 + f2 - f3 + f4)])


def rotation(att_rpy_rad) -> np.ndarray:
    """R of (3.3): body -> world for ZYX Euler angles (rad)."""
    phi, th, psi = (float(v) for v in att_rpy_rad)
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th), math.cos(psi), math.sin(psi)
    return np.array([[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                     [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                     [-st, ct * sf, ct * cf]])


def h_matrix(att_rpy_rad) -> np.ndarray:
    """H of (3.2): omega = H theta_dot."""
    phi, th = float(att_rpy_rad[0]), float(att_rpy_rad[1])
    return np.array([[1.0, 0.0, -math.sin(th)],
                     [0.0, math.cos(phi), math.cos(th) * math.sin(phi)],
                     [0.0, -math.sin(phi), math.cos(th) * math.cos(phi)]])


def euler_rates(att_rpy_rad, rates_pqr) -> np.ndarray:
    """theta_dot = H^-1 omega (3.1), rad/s."""
    return np.array(euler_rates_list(float(att_rpy_rad[0]), float(att_rpy_rad[1]), *(float(v) for v in rates_pqr)))


def euler_rates_list(phi: float, th: float, p: float, q: float, r: float) -> tuple:
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(th)
    tt = math.sin(th) / ct
    return (p + sf * tt * q + cf * tt * r, cf * q - sf * r, (sf * q + cf * r) / ct)


class Plant:
    """Precomputed constants for :func:`rk4_step_list` (immutable after construction)."""

    __slots__ = ("p", "m", "inv_m", "i", "iinv", "kf_inv", "ir", "ka", "l", "c", "g", "kdl", "kdq", "tau_m_inv")

    def __init__(self, params: QuadParams):
        self.p = params
        self.m = params.mass_kg
        self.inv_m = 1.0 / params.mass_kg
        inertia = params.inertia()
        self.i = tuple(tuple(float(v) for v in row) for row in inertia)
        self.iinv = tuple(tuple(float(v) for v in row) for row in np.linalg.inv(inertia))
        self.kf_inv = 1.0 / params.thrust_coeff
        self.ir = params.rotor_inertia_kgm2
        self.ka = tuple(float(v) for v in params.aero_friction)
        self.l, self.c, self.g = params.arm_m, params.torque_coeff_m, params.g_mps2
        self.kdl, self.kdq = params.drag_lin_kgps, params.drag_quad_kgpm
        self.tau_m_inv = 1.0 / params.motor_tau_s


def derivative_list(s: list, cmd: list, wind: tuple, dist_nm: tuple, f_ext: tuple, pl: Plant) -> list:
    """ds/dt for the 16-state vector (see module docstring); scalar math for speed."""
    _, _, _, vx, vy, vz, phi, th, psi, p, q, r, f1, f2, f3, f4 = s
    sin, cos, sqrt = math.sin, math.cos, math.sqrt
    cf, sf, ct, st, cp, sp = cos(phi), sin(phi), cos(th), sin(th), cos(psi), sin(psi)
    f = f1 + f2 + f3 + f4
    # thrust along the third column of R (3.3)
    ax = (cp * st * cf + sp * sf) * f
    ay = (sp * st * cf - cp * sf) * f
    az = ct * cf * f
    wx, wy, wz = vx - wind[0], vy - wind[1], vz - wind[2]
    k = pl.kdl + pl.kdq * sqrt(wx * wx + wy * wy + wz * wz)
    inv_m = pl.inv_m
    ax = (ax - k * wx + f_ext[0]) * inv_m
    ay = (ay - k * wy + f_ext[1]) * inv_m
    az = (az - k * wz + f_ext[2]) * inv_m - pl.g
    # torques (3.4)-(3.6)
    l, c = pl.l, pl.c
    tx = l * (f2 - f4)
    ty = l * (f3 - f1)
    tz = c * (-f1 + f2 - f3 + f4)
    # propeller gyroscopic torque: Omega_r = -O1 + O2 - O3 + O4, F = k_f Omega^2
    kfi = pl.kf_inv
    om_r = (-sqrt(max(f1, 0.0) * kfi) + sqrt(max(f2, 0.0) * kfi)
            - sqrt(max(f3, 0.0) * kfi) + sqrt(max(f4, 0.0) * kfi))
    tx += pl.ir * om_r * q
    ty -= pl.ir * om_r * p
    # body gyroscopic torque (3.7): -S(omega) I omega = -(omega x I omega)
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = pl.i
    hx = i00 * p + i01 * q + i02 * r
    hy = i10 * p + i11 * q + i12 * r
    hz = i20 * p + i21 * q + i22 * r
    tx -= q * hz - r * hy
    ty -= r * hx - p * hz
    tz -= p * hy - q * hx
    # aerodynamic friction (3.9), opposing the rotation
    ka = pl.ka
    tx += dist_nm[0] - ka[0] * p * abs(p)
    ty += dist_nm[1] - ka[1] * q * abs(q)
    tz += dist_nm[2] - ka[2] * r * abs(r)
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = pl.iinv
    dp = j00 * tx + j01 * ty + j02 * tz
    dq = j10 * tx + j11 * ty + j12 * tz
    dr = j20 * tx + j21 * ty + j22 * tz
    # theta_dot = H^-1 omega (3.1)
    tt = st / ct
    dphi = p + sf * tt * q + cf * tt * r
    dth = cf * q - sf * r
    dpsi = (sf * q + cf * r) / ct
    tm = pl.tau_m_inv
    return [vx, vy, vz, ax, ay, az, dphi, dth, dpsi, dp, dq, dr,
            (cmd[0] - f1) * tm, (cmd[1] - f2) * tm, (cmd[2] - f3) * tm, (cmd[3] - f4) * tm]


_ZERO3 = (0.0, 0.0, 0.0)


def rk4_step_list(s: list, cmd: list, dt: float, pl: Plant, wind: tuple = _ZERO3,
                  dist_nm: tuple = _ZERO3, f_ext: tuple = _ZERO3) -> list:
    """One classical RK4 step of :func:`derivative_list`, inputs held over the step."""
    d = derivative_list
    k1 = d(s, cmd, wind, dist_nm, f_ext, pl)
    h = 0.5 * dt
    k2 = d([a + h * b for a, b in zip(s, k1)], cmd, wind, dist_nm, f_ext, pl)
    k3 = d([a + h * b for a, b in zip(s, k2)], cmd, wind, dist_nm, f_ext, pl)
    k4 = d([a + dt * b for a, b in zip(s, k3)], cmd, wind, dist_nm, f_ext, pl)
    t = dt / 6.0
    return [a + t * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]


def step(state: np.ndarray, motor_cmd_n: np.ndarray, dt_s: float, params: QuadParams,
         wind_enu_mps: np.ndarray | None = None, dist_body_nm: np.ndarray | None = None,
         plant: Plant | None = None) -> np.ndarray:
    """Advance the 16-state (see module docstring) by ``dt_s`` with RK4; returns the new state array.

    ``motor_cmd_n`` (4,) is clipped to the motor limits; ground contact is not modelled here
    (see :func:`ground_contact_list`)."""
    pl = plant or Plant(params)
    lo, hi = params.motor_min_n, params.motor_max_n
    cmd = [min(max(float(v), lo), hi) for v in motor_cmd_n]
    wind = _ZERO3 if wind_enu_mps is None else tuple(float(v) for v in wind_enu_mps)
    dist = _ZERO3 if dist_body_nm is None else tuple(float(v) for v in dist_body_nm)
    return np.array(rk4_step_list([float(v) for v in state], cmd, dt_s, pl, wind, dist))


def hover_state(params: QuadParams, pos_enu_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> np.ndarray:
    """The equilibrium at ``pos_enu_m`` with motors at hover thrust."""
    s = np.zeros(N_STATE)
    s[0:3] = pos_enu_m
    s[8] = yaw_rad
    s[12:16] = params.hover_thrust_n / 4
    return s


def ground_contact_list(s: list) -> bool:
    """Keep the vehicle on or above the ground plane z = 0 (in place). Returns True if it rests on it.

    A resting vehicle sits level with no velocity; it lifts off once thrust exceeds weight
    (the integrator then returns z > 0)."""
    if s[2] > 0.0:
        return False
    s[2] = 0.0
    s[3] = s[4] = s[5] = 0.0
    s[6] = s[7] = 0.0
    s[9] = s[10] = s[11] = 0.0
    return True


def hover_power_w(thrust_n, params: QuadParams) -> float:
    """Electrical power (W) for motor thrusts F1..F4 (N): momentum theory / eta, plus avionics."""
    k = 1.0 / (params.power_eta * math.sqrt(2.0 * params.rho_kgpm3 * params.prop_disc_m2))
    return params.avionics_w + k * sum(max(float(f), 0.0) ** 1.5 for f in thrust_n)


def hover_endurance_min(params: QuadParams) -> float:
    """Hover time (min) on the usable battery energy."""
    p = hover_power_w([params.hover_thrust_n / 4] * 4, params)
    return 60.0 * params.battery_wh * params.battery_usable / p


def battery_voltage_v(soc: float, current_a: float, params: QuadParams) -> float:
    """Terminal voltage (V): a LiPo open-circuit curve (4.2 V full, 3.5 V at the usable end, per cell)
    minus the internal-resistance drop."""
    soc = min(max(soc, 0.0), 1.0)
    ocv = 3.5 + 0.55 * soc + 0.15 * soc ** 4 if soc > 0.0 else 3.3
    return params.battery_cells * ocv - current_a * params.battery_r_ohm


class Wind:
    """Steady wind plus gusts (ENU, m/s): a first-order Gauss-Markov gust per axis
    (Dryden-like, time constant ``tau_s``), seeded by an explicit generator."""

    __slots__ = ("mean", "sigma", "tau", "rng", "gust")

    def __init__(self, mean_enu_mps=(0.0, 0.0, 0.0), gust_sigma_mps: float = 0.0, tau_s: float = 2.0,
                 rng: np.random.Generator | None = None):
        self.mean = tuple(float(v) for v in mean_enu_mps)
        self.sigma = float(gust_sigma_mps)
        self.tau = float(tau_s)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.gust = [0.0, 0.0, 0.0]

    def update(self, dt_s: float) -> tuple:
        """Advance the gust state by ``dt_s``; returns the wind vector (ENU m/s)."""
        if self.sigma > 0.0:
            a = math.exp(-dt_s / self.tau)
            b = self.sigma * math.sqrt(1.0 - a * a)
            n = self.rng.standard_normal(3).tolist()
            self.gust = [a * g + b * float(x) for g, x in zip(self.gust, n)]
        return (self.mean[0] + self.gust[0], self.mean[1] + self.gust[1], self.mean[2] + self.gust[2])


def attitude_derivative_list(s: list, torque_nm: tuple, om_r: float, dist_nm: tuple, pl: Plant) -> list:
    """The rotational part alone, for the attitude study (thesis 3.6: u_z balances gravity, torques are
    applied directly): s = [phi, theta, psi, p, q, r]; ``om_r`` is the residual rotor speed (rad/s)."""
    phi, th, _, p, q, r = s
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = pl.i
    hx = i00 * p + i01 * q + i02 * r
    hy = i10 * p + i11 * q + i12 * r
    hz = i20 * p + i21 * q + i22 * r
    ka = pl.ka
    tx = torque_nm[0] + dist_nm[0] + pl.ir * om_r * q - (q * hz - r * hy) - ka[0] * p * abs(p)
    ty = torque_nm[1] + dist_nm[1] - pl.ir * om_r * p - (r * hx - p * hz) - ka[1] * q * abs(q)
    tz = torque_nm[2] + dist_nm[2] - (p * hy - q * hx) - ka[2] * r * abs(r)
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = pl.iinv
    dphi, dth, dpsi = euler_rates_list(phi, th, p, q, r)
    return [dphi, dth, dpsi, j00 * tx + j01 * ty + j02 * tz, j10 * tx + j11 * ty + j12 * tz,
            j20 * tx + j21 * ty + j22 * tz]


def rk4_attitude_list(s: list, torque_nm: tuple, dt: float, pl: Plant, dist_nm: tuple = _ZERO3) -> list:
    """RK4 step of :func:`attitude_derivative_list`; the rotor speeds follow from mixing the torque
    with hover thrust (3.11), so the propeller gyroscopic torque is included."""
    f = mix_list(torque_nm[0], torque_nm[1], torque_nm[2], pl.m * pl.g, pl.l, pl.c)
    kfi = pl.kf_inv
    om = [math.sqrt(max(v, 0.0) * kfi) for v in f]
    om_r = -om[0] + om[1] - om[2] + om[3]
    d = attitude_derivative_list
    k1 = d(s, torque_nm, om_r, dist_nm, pl)
    h = 0.5 * dt
    k2 = d([a + h * b for a, b in zip(s, k1)], torque_nm, om_r, dist_nm, pl)
    k3 = d([a + h * b for a, b in zip(s, k2)], torque_nm, om_r, dist_nm, pl)
    k4 = d([a + dt * b for a, b in zip(s, k3)], torque_nm, om_r, dist_nm, pl)
    t = dt / 6.0
    return [a + t * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]
