"""ArduCopter's behaviour around the flying core: modes, arming and its refusals, EKF start-up, GUIDED
targets, takeoff, LAND/RTL/BRAKE/LOITER, auto-disarm, the GCS failsafe and a small parameter set.

Pure (no sockets, no asyncio); everything runs in simulated time, so a speedup changes nothing but
the wall clock. The MAVLink edge (:mod:`sitl.mavlink`) turns messages into the calls below and
drains :attr:`Vehicle.outbox`. Behaviour follows ArduCopter 4.x as measured on ArduPilot SITL
(/work/shared/reference/ardupilot-guided-notes.md) and documented at ardupilot.org:

* GUIDED mode (https://ardupilot.org/copter/docs/ac2_guidedmode.html): position targets persist,
  velocity targets stop after GUID_TIMEOUT (3 s) without an update; takeoff only when armed in GUIDED.
* Takeoff (MAV_CMD_NAV_TAKEOFF, https://ardupilot.org/dev/docs/copter-commands-in-guided-mode.html):
  refused with MAV_RESULT_FAILED when disarmed or not in GUIDED; DISARM_DELAY (10 s) disarms an armed
  copter that has not taken off.
* GCS failsafe (https://ardupilot.org/copter/docs/gcs-failsafe.html; the action enum as in
  ArduCopter/events.cpp): FS_GCS_ENABLE 1 RTL, 2 RTL (the old "continue mission"), 3 SmartRTL (here RTL),
  4/5 LAND, 6 DO_LAND_START or RTL (here RTL), 7 BRAKE; triggered after FS_GCS_TIMEOUT seconds without a
  GCS HEARTBEAT, only once a GCS has been seen and only when armed and flying.
* LAND descends at WPNAV_SPEED_DN above 10 m and LAND_SPEED (0.5 m/s) below; disarms ~2 s after touchdown.

Frames: the local frame is ENU about home (m); the MAVLink edge converts to NED and WGS84.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections import deque

import numpy as np

from skynet.ardupilot import CopterMode, MavResult, Severity
from skynet.frames import Origin
from sitl.sim import Sim, SimConfig


DEFAULT_PARAMS: dict[str, float] = {
    "SYSID_THISMAV": 1.0, "MAV_SYSID": 1.0,        # 4.7 renamed SYSID_THISMAV to MAV_SYSID: serve both
    "WPNAV_SPEED": 500.0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0, "WPNAV_ACCEL": 250.0,
    "LAND_SPEED": 50.0, "RTL_ALT": 1500.0, "WP_YAW_BEHAVIOR": 2.0, "ANGLE_MAX": 3000.0,
    "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0, "BATT_LOW_VOLT": 14.0, "ARMING_CHECK": 1.0,
    "DISARM_DELAY": 10.0, "GUID_TIMEOUT": 3.0,
}
#: modes that need a position estimate (ArduCopter's mode->requires_GPS())
POSITION_MODES = {CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE}
ARMABLE_MODES = {CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.BRAKE}
LAND_ALT_LOW_M = 10.0
LOGIC_DIV = 8       # vehicle logic every 8 physics steps (50 Hz at 400 Hz)


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Identity and start-up behaviour (times in simulated seconds)."""

    sysid: int = 1
    home: Origin = Origin(-35.363261, 149.165230, 584.0)
    heading_deg: float = 0.0
    ekf_delay_s: float = 5.0
    rc_mode_switch: bool = True
    rc_switch_at_s: float = 2.0
    params: tuple = ()              # (NAME, value) overrides of DEFAULT_PARAMS


@dataclasses.dataclass(frozen=True, slots=True)
class StatusText:
    severity: Severity
    text: str


class Event(enum.Enum):
    HOME_SET = "home_set"


class Vehicle:
    """One simulated ArduCopter. Call :meth:`advance` with simulated time; read state; call commands."""

    def __init__(self, cfg: VehicleConfig, sim_cfg: SimConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.home = cfg.home
        self.sim = Sim(sim_cfg, rng, yaw_rad=math.pi / 2 - math.radians(cfg.heading_deg))
        self.params = dict(DEFAULT_PARAMS)
        self.params["SYSID_THISMAV"] = self.params["MAV_SYSID"] = float(cfg.sysid)
        for name, value in cfg.params:
            self.params[name] = float(value)
        self.mode = CopterMode.STABILIZE
        self.armed = False
        self.ekf_ready = False
        self.home_set = False
        self.outbox: deque = deque(maxlen=256)
        self.camera = None                     # optional sitl.mavlink.Camera
        self._rc_switched = False
        self._armed_at: float | None = None
        self._taken_off = False
        self._takeoff_t = 0.0
        self._touchdown_at: float | None = None
        self._vel_target_at: float | None = None
        self._yaw_rate: float | None = None
        self._rtl_phase = ""
        self._last_gcs_hb: float | None = None
        self._gcs_failsafe = False
        self._batt_low_sent = False
        self._apply_speeds()

    # -- time ---------------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated seconds since boot."""
        return self.sim.t_s

    def advance(self, seconds: float) -> None:
        """Run physics and logic for ``seconds`` of simulated time (whole physics steps)."""
        n = int(round(seconds / self.sim.dt_s))
        sim = self.sim
        for _ in range(n):
            if sim.steps % LOGIC_DIV == 0:
                self._logic()
            sim.step()

    def _say(self, severity: Severity, text: str) -> None:
        self.outbox.append(StatusText(severity, text))

    # -- the 50 Hz logic ---------------------------------------------------------------------------------
    def _logic(self) -> None:
        t = self.t_s
        cfg = self.cfg
        if (cfg.rc_mode_switch and not self._rc_switched and not self.ekf_ready and t >= cfg.rc_switch_at_s):
            # the RC mode channel appears and selects its switch position (STABILIZE by default), once
            self._rc_switched = True
            self.mode = CopterMode.STABILIZE
        if not self.ekf_ready and t >= cfg.ekf_delay_s:
            self.ekf_ready = True
            self.home_set = True
            self._say(Severity.INFO, "EKF3 IMU0 origin set")
            self._say(Severity.INFO, "EKF3 IMU0 is using GPS")
            self.outbox.append(Event.HOME_SET)
        sim = self.sim
        if self.armed:
            landed = sim.on_ground and (not sim.flying or self.mode == CopterMode.LAND or self._descending())
            if not self._taken_off and self._armed_at is not None:
                if t - self._armed_at >= self.params["DISARM_DELAY"] > 0:
                    self._say(Severity.INFO, "Disarming motors")
                    self._disarm()
            elif self._taken_off and landed and sim.t_s > (self._takeoff_t + 1.0):
                if self._touchdown_at is None:
                    self._touchdown_at = t
                elif t - self._touchdown_at >= 2.0:
                    self._say(Severity.INFO, "Land complete, disarming")
                    self._disarm()
            else:
                self._touchdown_at = None
        self._update_mode_targets()
        self._gcs_failsafe_check()
        if sim.voltage_v < self.params["BATT_LOW_VOLT"] and self.armed and not self._batt_low_sent:
            self._batt_low_sent = True
            self._say(Severity.CRITICAL, f"Battery 1 is low {sim.voltage_v:.2f}V used {self.mah_used:.0f} mAh")

    def _descending(self) -> bool:
        return self.mode == CopterMode.RTL and self._rtl_phase == "land"

    def _update_mode_targets(self) -> None:
        sim = self.sim
        if not sim.flying:
            return
        t = self.t_s
        z = sim.pos_enu_m[2]
        if self.mode == CopterMode.GUIDED:
            if self._vel_target_at is not None and t - self._vel_target_at > self.params["GUID_TIMEOUT"]:
                # ArduCopter on a stale target: velocity-only -> stop; position+velocity -> keep the
                # position, drop the velocity
                if sim.shaper.goal_pos is not None:
                    sim.shaper.goal_ff = None
                else:
                    sim.shaper.set_velocity((0.0, 0.0, 0.0))
                self._vel_target_at = None
            if self._yaw_rate is not None:
                sim.yaw_target = sim.yaw_ref + self._yaw_rate * 0.25
        elif self.mode == CopterMode.LAND or (self.mode == CopterMode.RTL and self._rtl_phase == "land"):
            sim.shaper.speed_dn = self._wpnav("WPNAV_SPEED_DN") if z > LAND_ALT_LOW_M else self.params["LAND_SPEED"] / 100
        elif self.mode == CopterMode.RTL:
            sp = sim.shaper
            if self._rtl_phase == "climb" and abs(z - sp.goal_pos[2]) < 0.2:
                self._rtl_phase = "return"
                sp.set_position((0.0, 0.0, sp.goal_pos[2]))
                sim.yaw_target = self._bearing_to((0.0, 0.0)) or sim.yaw_target
            elif self._rtl_phase == "return" and math.hypot(*sim.pos_enu_m[:2]) < 0.5 and abs(sp.vel[0]) + abs(sp.vel[1]) < 0.05:
                self._rtl_phase = "land"
                self._start_descent()
        elif self.mode == CopterMode.STABILIZE:
            # no pilot: the throttle stick sits at its minimum
            sim.flying = False

    def _gcs_failsafe_check(self) -> None:
        action = int(self.params["FS_GCS_ENABLE"])
        if self._last_gcs_hb is None or action == 0:
            return
        silent = self.t_s - self._last_gcs_hb > self.params["FS_GCS_TIMEOUT"]
        if not silent:
            if self._gcs_failsafe:
                self._gcs_failsafe = False
                self._say(Severity.INFO, "GCS Failsafe Cleared")
            return
        if self._gcs_failsafe or not (self.armed and self.sim.flying and self._taken_off):
            return
        self._gcs_failsafe = True
        target = {1: CopterMode.RTL, 2: CopterMode.RTL, 3: CopterMode.RTL, 6: CopterMode.RTL, 4: CopterMode.LAND,
                  5: CopterMode.LAND, 7: CopterMode.BRAKE}.get(action, CopterMode.RTL)
        self._say(Severity.CRITICAL, "GCS Failsafe")
        if self.mode not in (target, CopterMode.LAND):
            self._enter_mode(target)

    # -- inputs ---------------------------------------------------------------------------------------
    def gcs_heartbeat(self) -> None:
        """A HEARTBEAT arrived from a ground station or companion (any other system)."""
        self._last_gcs_hb = self.t_s

    def set_mode(self, mode: int) -> MavResult:
        try:
            m = CopterMode(int(mode))
        except ValueError:
            return MavResult.FAILED
        if m in POSITION_MODES and m != CopterMode.GUIDED and not self.ekf_ready:
            self._say(Severity.WARNING, f"Mode change to {m.name} failed: requires position")
            return MavResult.FAILED
        if m == CopterMode.GUIDED and not self.ekf_ready and self.armed:
            self._say(Severity.WARNING, "Mode change to GUIDED failed: requires position")
            return MavResult.FAILED
        self._enter_mode(m)
        return MavResult.ACCEPTED

    def _enter_mode(self, m: CopterMode) -> None:
        sim = self.sim
        prev = self.mode
        self.mode = m
        self._vel_target_at = None
        self._yaw_rate = None
        if m == prev and m != CopterMode.RTL:
            return
        if not sim.flying:
            return
        pos = sim.pos_enu_m
        sp = sim.shaper
        self._apply_speeds()
        if m in (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.BRAKE):
            # like ArduCopter's init of these modes: stop from the vehicle's actual position and velocity
            sp.reset(sim.nav_pos_enu_m(), sim.vel_enu_mps)
            if m == CopterMode.BRAKE:
                # BRAKE stops as hard as the tilt limit allows
                sp.accel_xy = 0.9 * sim.nominal.g_mps2 * math.tan(sim.pos_ctrl.k.angle_max_rad)
                sp.jerk_xy = 4.0 * sp.accel_xy
            sp.set_position(self._stopping_point())
        elif m == CopterMode.LAND:
            self._start_descent()
        elif m == CopterMode.RTL:
            alt = max(pos[2], self.params["RTL_ALT"] / 100.0)
            self._rtl_phase = "climb"
            sp.set_position((pos[0], pos[1], alt))

    def _start_descent(self) -> None:
        sp = self.sim.shaper
        x, y = (sp.goal_pos[0], sp.goal_pos[1]) if sp.goal_pos is not None else self.sim.pos_enu_m[:2]
        sp.set_position((x, y, -3.0))  # below ground: the descent ends on touchdown

    def _stopping_point(self) -> tuple:
        """Where the shaper can stop from its current velocity: v^2 / 2a plus the jerk ramp v a / 2j."""
        sp = self.sim.shaper
        v = sp.vel
        out = []
        for i in range(3):
            a, j = (sp.accel_xy, sp.jerk_xy) if i < 2 else (sp.accel_z, sp.jerk_z)
            out.append(sp.pos[i] + v[i] * abs(v[i]) / (2 * a) + v[i] * a / (2 * j))
        return tuple(out)

    def arm(self, force: bool = False) -> MavResult:
        if self.armed:
            return MavResult.ACCEPTED
        if not self.ekf_ready and not force:
            # ARMING_CHECK 0 skips the sensor checks, but a position estimate stays mandatory (notes)
            frac = self.t_s / max(self.cfg.ekf_delay_s, 1e-9) if self.params["ARMING_CHECK"] else 1.0
            why = ("Accels inconsistent" if frac < 0.2 else "AHRS: waiting for home" if frac < 0.4
                   else "Need Position Estimate")
            self._say(Severity.CRITICAL, f"PreArm: {why}")
            return MavResult.FAILED
        if self.mode not in ARMABLE_MODES and not force:
            self._say(Severity.CRITICAL, "Arm: Mode not armable")
            return MavResult.FAILED
        self.armed = True
        self._armed_at = self.t_s
        self._taken_off = False
        self._touchdown_at = None
        self.sim.arm()
        return MavResult.ACCEPTED

    def disarm(self, force: bool = False) -> MavResult:
        if not self.armed:
            return MavResult.ACCEPTED
        if self.sim.flying and not self.sim.on_ground and not force:
            self._say(Severity.CRITICAL, "Disarm: not landed")
            return MavResult.FAILED
        self._disarm()
        return MavResult.ACCEPTED

    def _disarm(self) -> None:
        self.armed = False
        self._armed_at = None
        self._touchdown_at = None
        self._gcs_failsafe = False
        self.sim.disarm()

    def takeoff(self, alt_m: float) -> MavResult:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home."""
        if not self.armed or self.mode != CopterMode.GUIDED or not self.ekf_ready:
            return MavResult.FAILED
        if self._taken_off and not self.sim.on_ground:
            return MavResult.FAILED      # already flying
        if not (math.isfinite(alt_m) and alt_m > 0):
            return MavResult.FAILED
        sim = self.sim
        sim.start_flying()
        self._apply_speeds()
        x, y, _ = sim.pos_enu_m
        sim.shaper.set_position((x, y, alt_m))
        self._taken_off = True
        self._takeoff_t = self.t_s
        return MavResult.ACCEPTED

    def land(self) -> MavResult:
        self._enter_mode(CopterMode.LAND)
        return MavResult.ACCEPTED

    def rtl(self) -> MavResult:
        if not self.ekf_ready:
            return MavResult.FAILED
        self._enter_mode(CopterMode.RTL)
        return MavResult.ACCEPTED

    def condition_yaw(self, angle_deg: float, rate_dps: float, direction: int, relative: bool) -> MavResult:
        """MAV_CMD_CONDITION_YAW: heading (deg from north, or relative with direction +1 cw / -1 ccw)."""
        sim = self.sim
        heading = math.pi / 2 - sim.yaw_ref
        if relative:
            target = heading + math.radians(angle_deg) * (1 if direction >= 0 else -1)
        else:
            target = math.radians(angle_deg)
        sim.yaw_target = math.pi / 2 - target
        if rate_dps > 0:
            sim.yaw_rate_max = math.radians(rate_dps)
        self._yaw_rate = None
        return MavResult.ACCEPTED

    def change_speed(self, speed_type: int, speed_mps: float) -> MavResult:
        """MAV_CMD_DO_CHANGE_SPEED: 0/1 horizontal, 2 climb, 3 descent (m/s; <= 0 means no change)."""
        if speed_mps <= 0:
            return MavResult.ACCEPTED
        name = {0: "WPNAV_SPEED", 1: "WPNAV_SPEED", 2: "WPNAV_SPEED_UP", 3: "WPNAV_SPEED_DN"}.get(int(speed_type))
        if name is None:
            return MavResult.FAILED
        self.params[name] = speed_mps * 100.0
        self._apply_speeds()
        return MavResult.ACCEPTED

    def set_target(self, pos_enu_m=None, vel_enu_mps=None, yaw_enu_rad: float | None = None,
                   yaw_rate_radps: float | None = None) -> bool:
        """A GUIDED target (ENU about home): position (persists), velocity (times out after GUID_TIMEOUT),
        or both (a moving position with velocity feed-forward; the velocity times out, the position
        stays). Ignored outside GUIDED flight. Returns whether it was applied."""
        sim = self.sim
        if self.mode != CopterMode.GUIDED or not self.armed or not sim.flying:
            return False
        if pos_enu_m is not None:
            ff = None if vel_enu_mps is None else tuple(float(v) for v in vel_enu_mps)
            sim.shaper.set_position(tuple(float(v) for v in pos_enu_m), ff)
            self._vel_target_at = None if ff is None else self.t_s
            if yaw_enu_rad is None and yaw_rate_radps is None and self.params["WP_YAW_BEHAVIOR"] != 0:
                b = self._bearing_to(pos_enu_m[:2])
                if b is not None:
                    sim.yaw_target = b
        elif vel_enu_mps is not None:
            sim.shaper.set_velocity(tuple(float(v) for v in vel_enu_mps))
            self._vel_target_at = self.t_s
        if yaw_enu_rad is not None:
            sim.yaw_target = float(yaw_enu_rad)
            self._yaw_rate = None
        elif yaw_rate_radps is not None:
            self._yaw_rate = float(yaw_rate_radps)
        return True

    def _bearing_to(self, xy) -> float | None:
        x, y = self.sim.pos_enu_m[:2]
        dx, dy = xy[0] - x, xy[1] - y
        return math.atan2(dy, dx) if math.hypot(dx, dy) > 2.0 else None

    def set_param(self, name: str, value: float) -> bool:
        """PARAM_SET; returns False for an unknown name (ArduPilot then stays silent)."""
        if name not in self.params or not math.isfinite(value):
            return False
        self.params[name] = float(value)
        if name == "SYSID_THISMAV":
            self.params["MAV_SYSID"] = float(value)
        elif name == "MAV_SYSID":
            self.params["SYSID_THISMAV"] = float(value)
        self._apply_speeds()
        return True

    def _wpnav(self, name: str) -> float:
        return max(self.params[name], 10.0) / 100.0

    def _apply_speeds(self) -> None:
        sp = self.sim.shaper
        sp.speed_xy = self._wpnav("WPNAV_SPEED")
        sp.speed_up = self._wpnav("WPNAV_SPEED_UP")
        sp.speed_dn = self._wpnav("WPNAV_SPEED_DN")
        sp.accel_xy = self._wpnav("WPNAV_ACCEL")
        sp.jerk_xy = 5.0   # PSC_JERK_XY
        self.sim.pos_ctrl.k = dataclasses.replace(self.sim.pos_ctrl.k,
                                                  angle_max_rad=math.radians(self.params["ANGLE_MAX"] / 100.0))

    # -- telemetry helpers ------------------------------------------------------------------------------
    @property
    def time_boot_ms(self) -> int:
        return int(self.t_s * 1000.0)

    @property
    def landed(self) -> bool:
        return self.sim.on_ground

    @property
    def mah_used(self) -> float:
        p = self.sim.true
        return self.sim.energy_used_wh / (p.battery_cells * 3.7) * 1000.0

    @property
    def gcs_failsafe(self) -> bool:
        return self._gcs_failsafe
