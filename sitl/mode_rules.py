"""Which ArduCopter mode changes the SITL refuses, and the STATUSTEXT each refusal sends, as
Copter::set_mode words them: "No such mode N" for a mode number the firmware lacks, "Mode change to X
failed: requires position" without an EKF position, "Mode change to AUTO failed: initialisation
failed" without a mission, and (ours, in AP's form) "... failed: not modelled" for an
ArduCopter mode the SITL does not fly. Pure: reads a :class:`sitl.vehicle.Vehicle`, changes nothing."""

from __future__ import annotations

from skynet.ardupilot import CopterMode, Severity

#: Modes that need a position estimate (ArduCopter's mode->requires_GPS())
POSITION_MODES = {CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE, CopterMode.AUTO}
ARMABLE_MODES = {CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.BRAKE}
#: ArduCopter 4.6's flight modes that this SITL does not fly, by number (those CopterMode lacks too)
UNSIMULATED_MODES = {1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 7: "CIRCLE", 11: "DRIFT", 13: "SPORT", 14: "FLIP",
                     15: "AUTOTUNE", 16: "POSHOLD", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS",
                     21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID",
                     26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE"}
#: ArduCopter modes the SITL does not fly
UNMODELLED_MODES = {CopterMode.ACRO, CopterMode.CIRCLE, CopterMode.DRIFT, CopterMode.SPORT, CopterMode.POSHOLD,
                    CopterMode.SMART_RTL}


def mode_refusal(v, mode: int) -> tuple[Severity, str] | None:
    """Why ``v`` may not change to ``mode`` (an ArduCopter custom mode number) now, or None."""
    try:
        m = CopterMode(int(mode))
    except ValueError:
        if int(mode) in UNSIMULATED_MODES:  # a real ArduCopter mode (FLIP, THROW, ...) we do not fly
            return Severity.WARNING, f"Mode change to {UNSIMULATED_MODES[int(mode)]} failed: not modelled"
        return Severity.WARNING, f"No such mode {int(mode)}"
    if m in UNMODELLED_MODES:
        return Severity.WARNING, f"Mode change to {m.name} failed: not modelled"
    # GUIDED is accepted without a position while disarmed (the notes: before the EKF is ready)
    if m in POSITION_MODES and not v.ekf_ready and (m != CopterMode.GUIDED or v.armed):
        return Severity.WARNING, f"Mode change to {m.name} failed: requires position"
    if m == CopterMode.AUTO and m != v.mode and (why := v.auto.refusal(v)):
        return (Severity.CRITICAL if why.startswith("Auto:") else Severity.WARNING), why
    return None
