"""The flying core of one simulated vehicle: dynamics + attitude loop + position loop + mixer + wind,
disturbances and sensor noise, stepped at a fixed rate (400 Hz by default, the ArduCopter main loop).

Pure: no I/O, no asyncio, randomness from one explicit ``np.random.Generator`` (deterministic per seed).
Frames: world ENU with the origin at home on the ground (m, m/s); attitude ZYX roll/pitch/yaw (rad) in
FLU body, yaw from east (see :mod:`sitl.dynamics`). :mod:`sitl.vehicle` decides what to fly;
this module only flies it.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from sitl import dynamics as dyn
from sitl.control.attitude import ControllerKind, SlidingGains, make_attitude_controller
from sitl.control.position import PositionController, ReferenceShaper


class GpsGrade(enum.StrEnum):
    RTK = "rtk"      # u-blox M8P RTK as retrofitted in the thesis: ~2 cm
    GPS = "gps"      # plain GNSS: ~1.5 m horizontal
    NONE = "none"    # perfect (tests)


_NO_TORQUE = (0.0, 0.0, 0.0)

GPS_SIGMA_M = {GpsGrade.RTK: (0.02, 0.03), GpsGrade.GPS: (1.5, 2.5), GpsGrade.NONE: (0.0, 0.0)}


@dataclasses.dataclass(frozen=True, slots=True)
class SimConfig:
    """What to simulate. Units in names; torques in body axes."""

    controller: ControllerKind = ControllerKind.ADTSM
    rate_hz: float = 400.0
    position_rate_div: int = 8                 # position loop every 8th step: 50 Hz
    payload_kg: float = 0.0
    delta_inertia: bool = False                # add Table 3.2's Delta I (scaled, see dynamics)
    torque_dist_nm: tuple = (0.0, 0.0, 0.0)
    wind_enu_mps: tuple = (0.0, 0.0, 0.0)
    gust_sigma_mps: float = 0.0
    gps: GpsGrade = GpsGrade.RTK
    baro_sigma_m: float = 0.1
    imu_noise: bool = True                     # attitude 0.05 deg, gyro 0.2 deg/s white noise
    idle_thrust_frac: float = 0.05             # armed on the ground: motors spin at 5 % (MOT_SPIN_ARM)


class Sim:
    """One vehicle's physics and control; ``step()`` advances ``dt_s``."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator, yaw_rad: float = 0.0,
                 params: dyn.QuadParams | None = None):
        self.cfg = cfg
        self.rng = rng
        self.nominal = params or dyn.QuadParams()
        true = self.nominal
        if cfg.payload_kg or cfg.delta_inertia:
            di = dyn.table_3_2_delta_inertia(self.nominal) if cfg.delta_inertia else None
            true = self.nominal.with_payload(cfg.payload_kg, di)
        self.true = true
        self.plant = dyn.Plant(true)
        self.dt_s = 1.0 / cfg.rate_hz
        self.t_s = 0.0
        self.steps = 0
        self.s = [0.0] * dyn.N_STATE
        self.s[8] = yaw_rad
        self.att_ctrl = make_attitude_controller(cfg.controller, self.nominal, SlidingGains.for_dt(self.dt_s))
        self.pos_ctrl = PositionController(self.nominal.mass_kg, self.nominal.g_mps2)
        self.shaper = ReferenceShaper((0.0, 0.0, 0.0))
        self.yaw_target = yaw_rad
        self.yaw_rate_max = math.radians(90.0)
        self.yaw_ref = yaw_rad
        self.wind = dyn.Wind(cfg.wind_enu_mps, cfg.gust_sigma_mps, rng=rng)
        self.wind_now = tuple(cfg.wind_enu_mps)
        self.armed = False
        self.flying = False          # the position loop commands the motors
        self.on_ground = True
        self.energy_used_wh = 0.0
        self.current_a = 0.0
        self.voltage_v = dyn.battery_voltage_v(1.0, 0.0, true)
        self._att_d = (0.0, 0.0, yaw_rad)
        self._thrust = 0.0
        self._cmd = [0.0] * 4
        hs, vs = GPS_SIGMA_M[cfg.gps]
        # height comes from the barometer unless the GNSS is better (RTK), as in ArduPilot's EKF3
        if cfg.gps != GpsGrade.NONE:
            vs = min(vs, cfg.baro_sigma_m)
        self._gps_sigma = (hs, hs, vs)
        self._gps_err = [0.0, 0.0, 0.0]
        self.torque_nm = (0.0, 0.0, 0.0)
        self._noise = (0.0,) * 6     # IMU noise drawn at 50 Hz: attitude (rad) and gyro (rad/s)
        self._at_rest = False        # the last step left the state unchanged (resting on the ground)
        self._rest_inputs: tuple | None = None

    # -- inputs from the vehicle logic ------------------------------------------------------------
    def arm(self) -> None:
        self.armed = True

    def disarm(self) -> None:
        self.armed = False
        self.flying = False

    def start_flying(self) -> None:
        """Hand the motors to the position loop, starting from where the vehicle is."""
        if not self.flying:
            self.flying = True
            self.shaper.reset(self.pos_enu_m, (0.0, 0.0, 0.0))
            self.yaw_ref = self.yaw_target = self.s[8]
            self.att_ctrl.reset()
            self.pos_ctrl.reset()

    # -- state ------------------------------------------------------------------------------------
    @property
    def pos_enu_m(self) -> tuple:
        return (self.s[0], self.s[1], self.s[2])

    @property
    def vel_enu_mps(self) -> tuple:
        return (self.s[3], self.s[4], self.s[5])

    @property
    def att_rpy_rad(self) -> tuple:
        return (self.s[6], self.s[7], self.s[8])

    @property
    def rates_pqr_radps(self) -> tuple:
        return (self.s[9], self.s[10], self.s[11])

    @property
    def motor_thrust_n(self) -> tuple:
        return tuple(self.s[12:16])

    def state_array(self) -> np.ndarray:
        return np.array(self.s)

    def nav_pos_enu_m(self) -> tuple:
        """The position a GPS/EKF reports (truth plus the slowly wandering GNSS error)."""
        return tuple(self.s[i] + self._gps_err[i] for i in range(3))

    # -- stepping ---------------------------------------------------------------------------------
    def _update_gps_error(self, dt: float) -> None:
        # first-order Gauss-Markov with a 30 s correlation time: GNSS error wanders, it is not white
        a = math.exp(-dt / 30.0)
        b = math.sqrt(1.0 - a * a)
        n = self.rng.standard_normal(3).tolist()
        self._gps_err = [a * e + b * sg * float(x) for e, sg, x in zip(self._gps_err, self._gps_sigma, n)]

    def step(self) -> None:
        """One physics step (and the control loops due at it)."""
        dt = self.dt_s
        s = self.s
        cfg = self.cfg
        p = self.true
        if self.steps % cfg.position_rate_div == 0:
            self._slow_update(dt * cfg.position_rate_div)
        if not self.armed:
            cmd = [0.0] * 4
        elif not self.flying:
            cmd = [cfg.idle_thrust_frac * p.motor_max_n] * 4
        else:
            att = (s[6], s[7], s[8])
            pqr = (s[9], s[10], s[11])
            if cfg.imu_noise:
                n = self._noise
                att = (att[0] + n[0], att[1] + n[1], att[2] + n[2])
                pqr = (pqr[0] + n[3], pqr[1] + n[4], pqr[2] + n[5])
            tau = self.att_ctrl.update(att, pqr, self._att_d, dt)
            self.torque_nm = tau
            cmd = dyn.mix_saturated(tau[0], tau[1], tau[2], self._thrust, p)
        self._cmd = cmd
        dist = cfg.torque_dist_nm if self.flying else _NO_TORQUE
        inputs = (cmd, self.wind_now, dist)
        if not (self._at_rest and inputs == self._rest_inputs):
            new = dyn.rk4_step_list(s, cmd, dt, self.plant, self.wind_now, dist)
            self.on_ground = dyn.ground_contact_list(new)
            # a vehicle resting on the ground under the same inputs is a fixed point of the step (the
            # contact zeroes what the integrator moved): skip the integration until an input changes
            self._at_rest = self.on_ground and new == s
            self._rest_inputs = inputs
            self.s = new
        self.t_s += dt
        self.steps += 1

    def _slow_update(self, dt: float) -> None:
        """50 Hz: wind, noise draws, battery, position loop."""
        cfg = self.cfg
        self.wind_now = self.wind.update(dt)
        if cfg.imu_noise:
            n = self.rng.standard_normal(6).tolist()
            a, g = math.radians(0.05), math.radians(0.2)
            self._noise = (a * n[0], a * n[1], a * n[2], g * n[3], g * n[4], g * n[5])
        if cfg.gps != GpsGrade.NONE:
            self._update_gps_error(dt)
        # battery
        power = dyn.hover_power_w(self.s[12:16], self.true) if self.armed else self.true.avionics_w
        self.energy_used_wh += power * dt / 3600.0
        soc = self.soc
        self.current_a = power / max(self.voltage_v, 1.0)
        self.voltage_v = dyn.battery_voltage_v(soc, self.current_a, self.true)
        if self.flying:
            ref_pos, ref_vel, ref_acc = self.shaper.update(dt)
            # yaw slews toward the target at yaw_rate_max
            dy = (self.yaw_target - self.yaw_ref + math.pi) % (2 * math.pi) - math.pi
            step = self.yaw_rate_max * dt
            self.yaw_ref += max(-step, min(step, dy))
            nav = self.nav_pos_enu_m()
            self._att_d, self._thrust = self.pos_ctrl.update(nav, self.vel_enu_mps, self.att_rpy_rad, ref_pos,
                                                            ref_vel, ref_acc, self.yaw_ref, dt)

    @property
    def soc(self) -> float:
        """Battery state of charge of the usable energy, 0..1."""
        usable = self.true.battery_wh * self.true.battery_usable
        return max(0.0, 1.0 - self.energy_used_wh / usable)
