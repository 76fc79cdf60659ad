"""ArduCopter's behaviour around the flying core: modes, arming and its refusals, EKF start-up, GUIDED
targets, takeoff, LAND/RTL/BRAKE/LOITER, auto-disarm, the GCS failsafe and a small parameter set.

Pure (no sockets, no asyncio); everything runs in simulated time, so a speedup changes nothing but
the wall clock. The MAVLink edge (:mod:`sitl.mavlink`) turns messages into the calls below and
drains :attr:`Vehicle.outbox`. Behaviour follows ArduCopter 4.x as measured on ArduPilot SITL
(/work/shared/reference/ardupilot-guided-notes.md) and documented at ardupilot.org:

* GUIDED mode: targets in :mod:`sitl.guided`; takeoff only when armed in GUIDED.
* Takeoff (MAV_CMD_NAV_TAKEOFF, https://ardupilot.org/dev/docs/copter-commands-in-guided-mode.html):
  refused with MAV_RESULT_FAILED when disarmed or not in GUIDED; DISARM_DELAY (10 s) disarms an armed
  copter that has not taken off.
* GCS failsafe: :mod:`sitl.gcs_failsafe`. Parameters: :mod:`sitl.copter_params`. Mode refusals:
  :mod:`sitl.mode_rules`. AUTO: :mod:`sitl.auto` (plans: :mod:`sitl.mission_store`); fence: :mod:`sitl.fence`.
* LAND descends at WPNAV_SPEED_DN above 10 m and LAND_SPEED (0.5 m/s) below; disarms ~2 s after touchdown.

Frames: the local frame is ENU about home (m); the MAVLink edge converts to NED and WGS84.
Altitude datums: home's altitude is AMSL (what MAVLink's GLOBAL_POSITION_INT.alt reports); heights in
the local frame are above home (``_rel_m``); the height above the WGS84 ellipsoid is AMSL + the geoid
separation N (``VehicleConfig.geoid_separation_m``).
"""

from __future__ import annotations

import enum
import math
from collections import deque

import numpy as np

from skynet.ardupilot import CopterMode, MavResult, Severity
from sitl.auto import AUTO_PARAMS, Auto
from sitl.arming import PrearmReport, arming_failure
from sitl.camera_api import TriggeredCamera
from sitl.copter_params import CM_PER_M, SPEED_PARAM_OF_TYPE, SYSID_PARAMS, apply_speeds, wpnav_mps
from sitl.copter_params import DEFAULT_PARAMS as COPTER_PARAMS
from sitl.fence import FENCE_PARAMS, Fence
from sitl.gcs_failsafe import FailsafeChange, GcsFailsafe, mode_of_action
from sitl.guided import GuidedTargets, bearing_to, stopping_point
from sitl.mission_store import MissionStore
from sitl.mode_rules import ARMABLE_MODES, mode_refusal
from sitl.sim import Sim, SimConfig
from sitl.vehicle_config import Dialect, Event, StatusText, VehicleConfig

__all__ = ["DEFAULT_PARAMS", "CopterMode", "Event", "MavResult", "StatusText", "Vehicle", "VehicleConfig"]

#: The copter's parameters with those of AUTO and the fence
DEFAULT_PARAMS = {**COPTER_PARAMS, **AUTO_PARAMS, **FENCE_PARAMS}
#: Below this height (m above home) LAND descends at LAND_SPEED instead of WPNAV_SPEED_DN
LAND_ALT_LOW_REL_M = 10.0
LOGIC_DIV = 8       # vehicle logic every 8 physics steps (50 Hz at 400 Hz)
#: Disarm this long after touchdown, s; touchdowns within this time of the takeoff do not count, s
TOUCHDOWN_DISARM_S = 2.0
TAKEOFF_GRACE_S = 1.0
#: RTL: the climb is done within this of RTL_ALT (m); home is reached within this radius (m) and speed (m/s)
RTL_CLIMB_TOLERANCE_M = 0.2
RTL_HOME_RADIUS_M = 0.5
RTL_HOME_SPEED_MPS = 0.05
#: A descent aims below the ground (m above home): it ends on touchdown
DESCENT_TARGET_REL_M = -3.0
#: BRAKE: deceleration as a fraction of the tilt limit's, and jerk per unit of deceleration (1/s)
BRAKE_ACCEL_FRACTION = 0.9
BRAKE_JERK_PER_ACCEL_PER_S = 4.0
#: A LiPo cell's nominal voltage, V
CELL_NOMINAL_V = 3.7


class RtlPhase(enum.Enum):
    NONE = "none"
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


class Vehicle:
    """One simulated ArduCopter. Call :meth:`advance` with simulated time; read state; call commands."""

    dialect = Dialect.ARDUPILOT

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
        self.camera: TriggeredCamera | None = None
        self._rc_switched = False
        self._armed_at: float | None = None
        self._taken_off = False
        self._takeoff_t = 0.0
        self._touchdown_at: float | None = None
        self._guided = GuidedTargets(self.sim)
        self._rtl_phase = RtlPhase.NONE
        self._gcs = GcsFailsafe()
        self._batt_low_sent = False
        self.missions, self.auto, self.fence = MissionStore(), Auto(), Fence()
        self._prearm = PrearmReport()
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
        reporting = self.dialect is Dialect.ARDUPILOT and not self.armed and self._prearm.due(t)
        if reporting and (why := self._arming_failure()):
            self._say(Severity.CRITICAL, f"PreArm: {why}")
        if self.armed:
            landed = sim.on_ground and (not sim.flying or self.mode == CopterMode.LAND or self._descending())
            if not self._taken_off and self._armed_at is not None:
                if t - self._armed_at >= self.params["DISARM_DELAY"] > 0:
                    self._say(Severity.INFO, "Disarming motors")
                    self._disarm()
            elif self._taken_off and landed and sim.t_s > (self._takeoff_t + TAKEOFF_GRACE_S):
                if self._touchdown_at is None:
                    self._touchdown_at = t
                elif t - self._touchdown_at >= TOUCHDOWN_DISARM_S:
                    self._say(Severity.INFO, "Land complete, disarming")
                    self._disarm()
            else:
                self._touchdown_at = None
        if self.mode == CopterMode.AUTO:
            self.auto.update(self)
        self._update_mode_targets()
        self.fence.enforce(self)
        self._gcs_failsafe_check()
        if sim.voltage_v < self.params["BATT_LOW_VOLT"] and self.armed and not self._batt_low_sent:
            self._batt_low_sent = True
            self._say(Severity.CRITICAL, f"Battery 1 is low {sim.voltage_v:.2f}V used {self.mah_used:.0f} mAh")

    def _descending(self) -> bool:
        return ((self.mode == CopterMode.RTL and self._rtl_phase == RtlPhase.LAND)
                or (self.mode == CopterMode.AUTO and self.auto.descending))

    def _update_mode_targets(self) -> None:
        sim = self.sim
        if not sim.flying:
            return
        t = self.t_s
        height_rel_m = sim.pos_enu_m[2]
        if self.mode == CopterMode.GUIDED:
            self._guided.update(t, self.params["GUID_TIMEOUT"])
        elif self.mode == CopterMode.LAND or self._descending():
            sim.shaper.speed_dn = (self._wpnav("WPNAV_SPEED_DN") if height_rel_m > LAND_ALT_LOW_REL_M
                                   else self.params["LAND_SPEED"] / CM_PER_M)
        elif self.mode == CopterMode.RTL:
            sp = sim.shaper
            if self._rtl_phase == RtlPhase.CLIMB and abs(height_rel_m - sp.goal_pos[2]) < RTL_CLIMB_TOLERANCE_M:
                self._rtl_phase = RtlPhase.RETURN
                sp.set_position((0.0, 0.0, sp.goal_pos[2]))
                sim.yaw_target = bearing_to(sim, (0.0, 0.0)) or sim.yaw_target
            elif (self._rtl_phase == RtlPhase.RETURN and math.hypot(*sim.pos_enu_m[:2]) < RTL_HOME_RADIUS_M
                  and abs(sp.vel[0]) + abs(sp.vel[1]) < RTL_HOME_SPEED_MPS):
                self._rtl_phase = RtlPhase.LAND
                self._start_descent()
        elif self.mode == CopterMode.STABILIZE:
            # no pilot: the throttle stick sits at its minimum
            sim.flying = False

    def _gcs_failsafe_check(self) -> None:
        action = int(self.params["FS_GCS_ENABLE"])
        change = self._gcs.update(self.t_s, action, self.params["FS_GCS_TIMEOUT"],
                                  self.armed and self.sim.flying and self._taken_off)
        if change is FailsafeChange.CLEARED:
            self._say(Severity.INFO, "GCS Failsafe Cleared")
        elif change is FailsafeChange.TRIGGERED:
            target = mode_of_action(action)
            self._say(Severity.CRITICAL, "GCS Failsafe")
            if self.mode not in (target, CopterMode.LAND):
                self._enter_mode(target)

    # -- inputs ---------------------------------------------------------------------------------------
    def gcs_heartbeat(self) -> None:
        """A HEARTBEAT arrived from a ground station or companion (any other system)."""
        self._gcs.heartbeat(self.t_s)

    def set_mode(self, mode: int) -> MavResult:
        refusal = mode_refusal(self, mode)
        if refusal is not None:
            self._say(*refusal)
            return MavResult.FAILED
        self._enter_mode(CopterMode(int(mode)))
        return MavResult.ACCEPTED

    def _enter_mode(self, m: CopterMode) -> None:
        sim = self.sim
        prev = self.mode
        self.mode = m
        self._guided.clear()
        if m == prev and m != CopterMode.RTL:
            return
        if m == CopterMode.AUTO:
            self.auto.start(self)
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
                sp.accel_xy = BRAKE_ACCEL_FRACTION * sim.nominal.g_mps2 * math.tan(sim.pos_ctrl.k.angle_max_rad)
                sp.jerk_xy = BRAKE_JERK_PER_ACCEL_PER_S * sp.accel_xy
            sp.set_position(stopping_point(sp))
        elif m == CopterMode.LAND:
            self._start_descent()
        elif m == CopterMode.RTL:
            rtl_rel_m = max(pos[2], self.params["RTL_ALT"] / CM_PER_M)
            self._rtl_phase = RtlPhase.CLIMB
            sp.set_position((pos[0], pos[1], rtl_rel_m))

    def _start_descent(self) -> None:
        sp = self.sim.shaper
        x, y = (sp.goal_pos[0], sp.goal_pos[1]) if sp.goal_pos is not None else self.sim.pos_enu_m[:2]
        sp.set_position((x, y, DESCENT_TARGET_REL_M))

    def arm(self, force: bool = False) -> MavResult:
        if self.armed:
            return MavResult.ACCEPTED
        if (why := self._arming_failure()) and not force:
            self._say(Severity.CRITICAL, f"Arm: {why}")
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

    def _arming_failure(self) -> str | None:
        return arming_failure(self.t_s, self.cfg.ekf_delay_s, self.ekf_ready, bool(self.params["ARMING_CHECK"]))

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
        self._gcs.reset()
        self.sim.disarm()

    def takeoff(self, alt_rel_m: float) -> MavResult:
        """MAV_CMD_NAV_TAKEOFF to ``alt_rel_m`` above home."""
        if not self.armed or self.mode != CopterMode.GUIDED or not self.ekf_ready:
            return MavResult.FAILED
        if self._taken_off and not self.sim.on_ground:
            return MavResult.FAILED      # already flying
        if not (math.isfinite(alt_rel_m) and alt_rel_m > 0):
            return MavResult.FAILED
        self.lift_off(alt_rel_m)
        return MavResult.ACCEPTED

    def lift_off(self, alt_rel_m: float) -> None:
        """Start flying from here up to ``alt_rel_m`` above home (a GUIDED or an AUTO takeoff)."""
        sim = self.sim
        sim.start_flying()
        self._apply_speeds()
        x, y, _ = sim.pos_enu_m
        sim.shaper.set_position((x, y, alt_rel_m))
        self._taken_off = True
        self._takeoff_t = self.t_s

    def do_set_mode(self, base_mode: float, custom: float, sub: float) -> MavResult:
        """MAV_CMD_DO_SET_MODE: param2 is the ArduCopter mode number."""
        return self.set_mode(int(custom))

    def set_custom_mode(self, custom_mode: int) -> MavResult:
        """SET_MODE: custom_mode is the ArduCopter mode number."""
        return self.set_mode(custom_mode)

    def takeoff_command(self, param7: float) -> MavResult:
        """MAV_CMD_NAV_TAKEOFF: param7 is the altitude above home (ArduCopter in GUIDED)."""
        return self.takeoff(float(param7))

    def land(self) -> MavResult:
        self._enter_mode(CopterMode.LAND)
        return MavResult.ACCEPTED

    def rtl(self) -> MavResult:
        if not self.ekf_ready:
            return MavResult.FAILED
        self._enter_mode(CopterMode.RTL)
        return MavResult.ACCEPTED

    def condition_yaw(self, angle_deg: float, rate_dps: float, direction: int, relative: bool) -> MavResult:
        """MAV_CMD_CONDITION_YAW: see :meth:`sitl.guided.GuidedTargets.condition_yaw`."""
        self._guided.condition_yaw(angle_deg, rate_dps, direction, relative)
        return MavResult.ACCEPTED

    def change_speed(self, speed_type: int, speed_mps: float) -> MavResult:
        """MAV_CMD_DO_CHANGE_SPEED: 0/1 horizontal, 2 climb, 3 descent (m/s; <= 0 means no change)."""
        if speed_mps <= 0:
            return MavResult.ACCEPTED
        name = SPEED_PARAM_OF_TYPE.get(int(speed_type))
        if name is None:
            return MavResult.FAILED
        self.params[name] = speed_mps * CM_PER_M
        self._apply_speeds()
        return MavResult.ACCEPTED

    def set_target(self, pos_enu_m=None, vel_enu_mps=None, yaw_enu_rad: float | None = None,
                   yaw_rate_radps: float | None = None) -> bool:
        """A GUIDED target (ENU about home): position (persists), velocity (times out after GUID_TIMEOUT),
        or both (a moving position with velocity feed-forward; the velocity times out, the position
        stays). Ignored outside GUIDED flight. Returns whether it was applied."""
        if self.mode != CopterMode.GUIDED or not self.armed or not self.sim.flying:
            return False
        self._guided.set(self.t_s, pos_enu_m, vel_enu_mps, yaw_enu_rad, yaw_rate_radps,
                         yaw_toward=self.params["WP_YAW_BEHAVIOR"] != 0)
        return True

    def set_param(self, name: str, value: float) -> bool:
        """PARAM_SET; returns False for an unknown name (ArduPilot then stays silent)."""
        if name not in self.params or not math.isfinite(value):
            return False
        self.params[name] = float(value)
        if name in SYSID_PARAMS:
            for alias in SYSID_PARAMS:
                self.params[alias] = float(value)
        self._apply_speeds()
        return True

    @property
    def mav_params(self) -> dict[str, float]:
        """The parameters MAVLink sees (by name)."""
        return self.params

    def _wpnav(self, name: str) -> float:
        return wpnav_mps(self.params, name)

    def _apply_speeds(self) -> None:
        apply_speeds(self.params, self.sim)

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
        return self.sim.energy_used_wh / (p.battery_cells * CELL_NOMINAL_V) * 1000.0

    @property
    def gcs_failsafe(self) -> bool:
        return self._gcs.active

    # -- altitude datums ----------------------------------------------------------------------------------
    @property
    def home_alt_amsl_m(self) -> float:
        """Home's altitude above mean sea level, m."""
        return self.home.alt_amsl_m

    @property
    def origin_alt_amsl_m(self) -> float:
        """The EKF origin's altitude (GPS_GLOBAL_ORIGIN), m AMSL: home's on ArduCopter."""
        return self.home.alt_amsl_m

    @property
    def relative_frame_bias_m(self) -> float:
        """How much higher than asked a relative-altitude setpoint is flown, m (none on ArduCopter)."""
        return 0.0

    @property
    def geoid_separation_m(self) -> float:
        """N: geoid height above the WGS84 ellipsoid here, m (ellipsoid height = AMSL + N)."""
        return self.cfg.geoid_separation_m
