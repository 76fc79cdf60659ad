"""ArduCopter's arming checks as the simulated vehicle has them, and how their failures are worded.

AP_Arming words a failed check "Arm: ..." while it runs the checks of an arming request (its
running_arming_checks) and "PreArm: ..." in its periodic report while disarmed: the first report 4 s
after boot, then one every 30 s, while a check fails. Before the EKF has a position the failing check
moves on with the start-up: accelerometers, then home, then the position estimate (ArduCopter SITL,
/work/shared/reference/ardupilot-guided-notes.md). Pure; times are simulated seconds.
"""

from __future__ import annotations

#: The failing check by the fraction of the EKF delay that has passed
PREARM_ACCELS_BEFORE = 0.2
PREARM_HOME_BEFORE = 0.4
#: AP_Arming::update: the first periodic report (report_immediately), then its period, s
PREARM_FIRST_S = 4.0
PREARM_PERIOD_S = 30.0


def arming_failure(t_s: float, ekf_delay_s: float, ekf_ready: bool, arming_check: bool) -> str | None:
    """The failing check's text (no prefix), or None once the EKF has a position. ARMING_CHECK 0 skips
    the sensor checks, but a position estimate stays mandatory."""
    if ekf_ready:
        return None
    frac = t_s / max(ekf_delay_s, 1e-9) if arming_check else 1.0
    if frac < PREARM_ACCELS_BEFORE:
        return "Accels inconsistent"
    if frac < PREARM_HOME_BEFORE:
        return "AHRS: waiting for home"
    return "Need Position Estimate"


class PrearmReport:
    """When the periodic "PreArm:" report is due (AP_Arming::update's timing)."""

    def __init__(self) -> None:
        self._last_s = 0.0
        self._first = True

    def due(self, t_s: float) -> bool:
        """True once per report period (and first at 4 s); the caller then reports a failing check."""
        if t_s - self._last_s > (PREARM_FIRST_S if self._first else PREARM_PERIOD_S):
            self._first = False
            self._last_s = t_s
            return True
        return False
