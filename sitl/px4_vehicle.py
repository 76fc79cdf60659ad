"""PX4's behaviour toward a companion, on the same flying core as the ArduCopter vehicle.

What it reproduces (measured on PX4 v1.15 SIH: /work/shared/reference/px4-offboard-notes.md):

* Modes are PX4's (:class:`skynet.px4.Px4Mode`). It boots in AUTO.LOITER and returns to it after
  every disarm. Disarmed, every known mode is ACCEPTED. Armed, OFFBOARD needs a setpoint within
  COM_OF_LOSS_T (else TEMPORARILY_REJECTED), AUTO.MISSION (no mission) and the RC modes (no RC) are
  TEMPORARILY_REJECTED.
* Takeoff (NAV_TAKEOFF) takes param7 AMSL; NaN means current altitude + MIS_TAKEOFF_ALT; a value not
  above the vehicle is ACCEPTED and does nothing (the preflight disarm follows). Disarmed it is ACCEPTED
  and switches to AUTO.TAKEOFF without arming. It ends in AUTO.LOITER.
* Offboard loss: setpoints older than COM_OF_LOSS_T in OFFBOARD trigger "Failsafe activated" and the
  COM_OBL_RC_ACT action (Position/Altitude without RC: descend at MPC_LAND_SPEED holding position,
  reported as POSCTL); while the intended mode is still OFFBOARD, fresh setpoints bring it back.
* Data-link loss: NAV_DLL_ACT after COM_DL_LOSS_T without a heartbeat (off by default).
* Parameters have PX4's names (:data:`PX4_DEFAULT_PARAMS`); ArduPilot's are absent (no answer).

The ArduCopter core (:class:`sitl.vehicle.Vehicle`) flies underneath: OFFBOARD is its GUIDED, AUTO.LOITER
its LOITER, AUTO.LAND and the failsafe descent its LAND, AUTO.RTL its RTL; its own parameters are set
from the PX4 ones and are not visible on MAVLink.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from skynet.ardupilot import CopterMode, MavResult, Severity
from skynet.frames import geodetic_to_enu
from skynet.px4 import Px4DataLinkLossAction, Px4Mode, Px4OffboardLossAction
from sitl.copter_params import CM_PER_M
from sitl.gcs_failsafe import FailsafeChange, GcsFailsafe
from sitl.sim import SimConfig
from sitl.vehicle import Vehicle
from sitl.vehicle_config import Dialect, VehicleConfig

#: PX4's parameters the SITL has, with PX4 v1.15's defaults (PX4 units: m, m/s, s)
PX4_DEFAULT_PARAMS: dict[str, float] = {
    "MAV_SYS_ID": 1.0, "NAV_DLL_ACT": 0.0, "COM_DL_LOSS_T": 10.0, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0,
    "COM_OBC_LOSS_T": 5.0, "COM_RC_IN_MODE": 1.0, "MPC_XY_VEL_MAX": 12.0, "MPC_XY_CRUISE": 5.0,
    "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5, "MPC_LAND_SPEED": 0.7, "MIS_TAKEOFF_ALT": 2.5,
    "RTL_RETURN_ALT": 30.0, "COM_DISARM_LAND": 2.0, "COM_DISARM_PRFLT": 10.0,
}
#: The EKF origin sits this far above home (GPS_GLOBAL_ORIGIN 489.29 vs home 487.55 m AMSL, measured)
ORIGIN_ABOVE_HOME_M = 1.74
#: AUTO.TAKEOFF is done (AUTO.LOITER) within this of its altitude, m
TAKEOFF_DONE_M = 0.3
#: A takeoff altitude not this far above the vehicle is "Already higher than takeoff altitude", m
TAKEOFF_MIN_CLIMB_M = 0.5
#: The core's EKF-ready text becomes PX4's; its other EKF texts are dropped
ARDUPILOT_EKF_READY_TEXT = "EKF3 IMU0 is using GPS"
ARDUPILOT_ONLY_TEXT_PREFIX = "EKF3"
PX4_READY_TEXT = "Ready for takeoff!"
#: Modes reachable in the air without RC or a mission
AIR_MODES = {Px4Mode.OFFBOARD, Px4Mode.AUTO_LOITER, Px4Mode.AUTO_LAND, Px4Mode.AUTO_RTL, Px4Mode.AUTO_TAKEOFF}
#: The core mode each PX4 mode flies with
CORE_MODE = {Px4Mode.OFFBOARD: CopterMode.GUIDED, Px4Mode.AUTO_LOITER: CopterMode.LOITER,
             Px4Mode.AUTO_TAKEOFF: CopterMode.GUIDED, Px4Mode.AUTO_LAND: CopterMode.LAND,
             Px4Mode.AUTO_RTL: CopterMode.RTL, Px4Mode.POSCTL: CopterMode.LAND, Px4Mode.ALTCTL: CopterMode.LAND}
#: COM_OBL_RC_ACT -> the mode its failsafe flies (no RC: Position/Altitude/Manual descend, reported POSCTL)
OFFBOARD_LOSS_MODE = {Px4OffboardLossAction.POSITION: Px4Mode.POSCTL, Px4OffboardLossAction.ALTITUDE: Px4Mode.POSCTL,
                      Px4OffboardLossAction.MANUAL: Px4Mode.POSCTL, Px4OffboardLossAction.RETURN: Px4Mode.AUTO_RTL,
                      Px4OffboardLossAction.LAND: Px4Mode.AUTO_LAND, Px4OffboardLossAction.HOLD: Px4Mode.AUTO_LOITER}
#: NAV_DLL_ACT -> the mode its failsafe flies
DATA_LINK_LOSS_MODE = {Px4DataLinkLossAction.HOLD: Px4Mode.AUTO_LOITER, Px4DataLinkLossAction.RETURN: Px4Mode.AUTO_RTL,
                       Px4DataLinkLossAction.LAND: Px4Mode.AUTO_LAND}


def _enum_or(enum_cls, value: float, default):
    try:
        return enum_cls(int(value))
    except ValueError:
        return default


class Px4Vehicle(Vehicle):
    """One simulated PX4 multicopter (see module docstring). ``px4_mode`` is what HEARTBEAT reports,
    ``intended`` the mode last commanded (PX4's user intention), ``failsafe`` whether a failsafe flies it."""

    dialect = Dialect.PX4

    def __init__(self, cfg: VehicleConfig, sim_cfg: SimConfig, rng: np.random.Generator):
        overrides = dict(cfg.params)
        # no RC on a PX4 companion setup; the core's parameters are derived from PX4's (_core_params)
        super().__init__(dataclasses.replace(cfg, params=(), rc_mode_switch=False), sim_cfg, rng)
        self.px4_params = dict(PX4_DEFAULT_PARAMS)
        self.px4_params["MAV_SYS_ID"] = float(cfg.sysid)
        self.px4_params.update({k: float(v) for k, v in overrides.items()})
        self.mode = CopterMode.LOITER
        self.px4_mode = self.intended = Px4Mode.AUTO_LOITER
        self.failsafe = False
        self.setpoint_at_s: float | None = None
        #: the simulated time a message arriving now stands for (the pacer's, set by the MAVLink edge):
        #: setpoints read late because this process was starved still count from their arrival
        self.arrival_clock: Callable[[], float] | None = None
        self._takeoff_goal_rel_m: float | None = None
        self._dll = GcsFailsafe()
        self._core_params()

    # -- parameters ---------------------------------------------------------------------------------
    @property
    def mav_params(self) -> dict[str, float]:
        return self.px4_params

    def set_param(self, name: str, value: float) -> bool:
        if name not in self.px4_params or not math.isfinite(value):
            return False
        self.px4_params[name] = float(value)
        self._core_params()
        return True

    def _core_params(self) -> None:
        """The ArduCopter core's parameters from the PX4 ones (its failsafe stays off: PX4's is here)."""
        p, core = self.px4_params, self.params
        core.update(WPNAV_SPEED=p["MPC_XY_VEL_MAX"] * CM_PER_M, WPNAV_SPEED_UP=p["MPC_Z_VEL_MAX_UP"] * CM_PER_M,
                    WPNAV_SPEED_DN=p["MPC_Z_VEL_MAX_DN"] * CM_PER_M, LAND_SPEED=p["MPC_LAND_SPEED"] * CM_PER_M,
                    RTL_ALT=p["RTL_RETURN_ALT"] * CM_PER_M, DISARM_DELAY=p["COM_DISARM_PRFLT"], FS_GCS_ENABLE=0.0,
                    WP_YAW_BEHAVIOR=0.0)
        self._apply_speeds()

    # -- modes ----------------------------------------------------------------------------------------
    def _fly(self, m: Px4Mode) -> None:
        """Fly mode ``m`` now (the reported mode; the intention is the caller's)."""
        self.px4_mode = m
        core = CORE_MODE.get(m, CopterMode.LOITER)
        if m is not Px4Mode.AUTO_TAKEOFF:
            self._takeoff_goal_rel_m = None
        if self.sim.flying:
            self._enter_mode(core)
        else:
            self.mode = core

    def set_px4_mode(self, main: int, sub: int) -> MavResult:
        """MAV_CMD_DO_SET_MODE / SET_MODE with PX4's main and sub mode."""
        m = Px4Mode.of(main, sub)
        if m is None:
            return MavResult.FAILED
        if self.armed:
            if m is Px4Mode.OFFBOARD and not self.setpoints_fresh():
                return MavResult.TEMPORARILY_REJECTED
            if m is Px4Mode.AUTO_MISSION:
                self._say(Severity.CRITICAL, "Switching to Mission is currently not available")
                return MavResult.TEMPORARILY_REJECTED
            if m not in AIR_MODES:
                return MavResult.TEMPORARILY_REJECTED   # an RC mode without RC
            if m is Px4Mode.AUTO_TAKEOFF:
                return self.takeoff_amsl(math.nan)
        self.intended = m
        self.failsafe = False
        self._fly(m)
        return MavResult.ACCEPTED

    def set_custom_mode(self, custom_mode: int) -> MavResult:
        m = Px4Mode.of_custom_mode(int(custom_mode))
        return MavResult.FAILED if m is None else self.set_px4_mode(*m.value)

    def do_set_mode(self, base_mode: float, custom: float, sub: float) -> MavResult:
        return self.set_px4_mode(int(custom), int(sub))

    def setpoints_fresh(self) -> bool:
        return self.setpoint_at_s is not None and self.t_s - self.setpoint_at_s <= self.px4_params["COM_OF_LOSS_T"]

    # -- commands ------------------------------------------------------------------------------------
    def arm(self, force: bool = False) -> MavResult:
        if not self.ekf_ready and not force:
            self._say(Severity.CRITICAL, "Arming denied: Resolve system health failures first")
            return MavResult.TEMPORARILY_REJECTED
        if self.px4_mode is Px4Mode.OFFBOARD and not self.setpoints_fresh() and not force:
            return MavResult.TEMPORARILY_REJECTED
        core, self.mode = self.mode, CopterMode.LOITER
        result = super().arm(force)
        self.mode = core
        return result

    def _disarm(self) -> None:
        super()._disarm()
        self.intended = self.px4_mode = Px4Mode.AUTO_LOITER
        self.mode = CopterMode.LOITER
        self.failsafe = False
        self._takeoff_goal_rel_m = None

    def takeoff_command(self, param7: float) -> MavResult:
        return self.takeoff_amsl(param7)

    def takeoff_amsl(self, alt_amsl_m: float) -> MavResult:
        """NAV_TAKEOFF with PX4's AMSL altitude (NaN: here + MIS_TAKEOFF_ALT)."""
        here_rel_m = float(self.sim.pos_enu_m[2])
        goal_rel_m = (here_rel_m + self.px4_params["MIS_TAKEOFF_ALT"] if not math.isfinite(alt_amsl_m)
                      else float(alt_amsl_m) - self.home_alt_amsl_m)
        self.intended = Px4Mode.AUTO_TAKEOFF
        self.failsafe = False
        if not self.armed or not self.ekf_ready:
            self._fly(Px4Mode.AUTO_TAKEOFF)
            return MavResult.ACCEPTED
        if goal_rel_m < here_rel_m + TAKEOFF_MIN_CLIMB_M:
            self._say(Severity.INFO, "Already higher than takeoff altitude")
            return MavResult.ACCEPTED
        self._fly(Px4Mode.AUTO_TAKEOFF)
        self._takeoff_goal_rel_m = goal_rel_m
        if self.sim.flying and not self.sim.on_ground:
            x, y, _ = self.sim.pos_enu_m
            self.sim.shaper.set_position((x, y, goal_rel_m))
            return MavResult.ACCEPTED
        self.mode = CopterMode.GUIDED
        return super().takeoff(goal_rel_m)

    def land(self) -> MavResult:
        return self.set_px4_mode(*Px4Mode.AUTO_LAND.value)

    def rtl(self) -> MavResult:
        if not self.ekf_ready:
            return MavResult.FAILED
        return self.set_px4_mode(*Px4Mode.AUTO_RTL.value)

    def set_target(self, pos_enu_m=None, vel_enu_mps=None, yaw_enu_rad: float | None = None,
                   yaw_rate_radps: float | None = None) -> bool:
        """A setpoint: counted for the offboard rules in any mode, flown only in OFFBOARD."""
        self.setpoint_at_s = self.arrival_clock() if self.arrival_clock is not None else self.t_s
        if self.px4_mode is not Px4Mode.OFFBOARD:
            return False
        return super().set_target(pos_enu_m, vel_enu_mps, yaw_enu_rad, yaw_rate_radps)

    def reposition_amsl(self, lat_deg: float, lon_deg: float, alt_amsl_m: float, change_mode: bool) -> MavResult:
        """DO_REPOSITION: fly there in AUTO.LOITER (altitude AMSL whatever the frame). Without the
        CHANGE_MODE flag PX4 answers UNSUPPORTED and flies anyway."""
        if not (self.armed and self.sim.flying):
            return MavResult.FAILED
        if not all(math.isfinite(v) for v in (lat_deg, lon_deg, alt_amsl_m)):
            return MavResult.FAILED
        self.intended = Px4Mode.AUTO_LOITER
        self.failsafe = False
        self._fly(Px4Mode.AUTO_LOITER)
        e, n, _ = geodetic_to_enu(lat_deg, lon_deg, alt_amsl_m, self.home)
        self.sim.shaper.set_position((float(e), float(n), float(alt_amsl_m) - self.home_alt_amsl_m))
        return MavResult.ACCEPTED if change_mode else MavResult.UNSUPPORTED

    # -- the 50 Hz logic ------------------------------------------------------------------------------
    def _say(self, severity: Severity, text: str) -> None:
        """PX4's words: its readiness is "Ready for takeoff!" (ArduPilot's EKF texts are not PX4's)."""
        if text == ARDUPILOT_EKF_READY_TEXT:
            text = PX4_READY_TEXT
        elif text.startswith(ARDUPILOT_ONLY_TEXT_PREFIX):
            return
        super()._say(severity, text)

    def _logic(self) -> None:
        super()._logic()
        sim = self.sim
        if not (self.armed and sim.flying):
            return
        if self.px4_mode is Px4Mode.AUTO_TAKEOFF and self._takeoff_goal_rel_m is not None:
            if abs(sim.pos_enu_m[2] - self._takeoff_goal_rel_m) < TAKEOFF_DONE_M:
                self.intended = Px4Mode.AUTO_LOITER
                self._fly(Px4Mode.AUTO_LOITER)
        if self.px4_mode is Px4Mode.POSCTL:
            sim.shaper.speed_dn = self.px4_params["MPC_LAND_SPEED"]
        self._offboard_check()
        self._data_link_check()

    def _offboard_check(self) -> None:
        if self.intended is not Px4Mode.OFFBOARD:
            return
        fresh = self.setpoints_fresh()
        if self.px4_mode is Px4Mode.OFFBOARD and not fresh:
            action = _enum_or(Px4OffboardLossAction, self.px4_params["COM_OBL_RC_ACT"], Px4OffboardLossAction.POSITION)
            self._say(Severity.CRITICAL, "Failsafe activated")
            self.failsafe = True
            self._fly(OFFBOARD_LOSS_MODE.get(action, Px4Mode.AUTO_LAND))
        elif self.failsafe and fresh:
            self._say(Severity.INFO, "Failsafe deactivated")
            self.failsafe = False
            self._fly(Px4Mode.OFFBOARD)

    def gcs_heartbeat(self) -> None:
        super().gcs_heartbeat()
        self._dll.heartbeat(self.t_s)

    def _data_link_check(self) -> None:
        action = _enum_or(Px4DataLinkLossAction, self.px4_params["NAV_DLL_ACT"], Px4DataLinkLossAction.DISABLED)
        change = self._dll.update(self.t_s, int(action), self.px4_params["COM_DL_LOSS_T"], self._taken_off)
        if change is FailsafeChange.TRIGGERED and action in DATA_LINK_LOSS_MODE:
            self._say(Severity.CRITICAL, "Connection to ground station lost")
            self.intended = DATA_LINK_LOSS_MODE[action]
            self.failsafe = True
            self._fly(self.intended)
        elif change is FailsafeChange.CLEARED:
            self._say(Severity.INFO, "Data link regained")

    # -- the MAVLink edge's view ------------------------------------------------------------------------
    @property
    def origin_alt_amsl_m(self) -> float:
        return self.home_alt_amsl_m + ORIGIN_ABOVE_HOME_M

    @property
    def relative_frame_bias_m(self) -> float:
        """PX4's MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT) setpoints land 2 (origin - home) too high (measured)."""
        return 2.0 * (self.origin_alt_amsl_m - self.home_alt_amsl_m)

    @property
    def gcs_failsafe(self) -> bool:
        return self.failsafe
