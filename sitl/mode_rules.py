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
#: ArduCopter modes the SITL does not fly
UNMODELLED_MODES = {CopterMode.ACRO, CopterMode.CIRCLE, CopterMode.DRIFT, CopterMode.SPORT, CopterMode.POSHOLD,
                    CopterMode.SMART_RTL}


def mode_refusal(v, mode: int) -> tuple[Severity, str] | None:
    """Why ``v`` may not change to ``mode`` (an ArduCopter custom mode number) now, or None."""
    try:
        m = CopterMode(int(mode))
    except ValueError:
        return Severity.WARNING, f"No such mode {int(mode)}"
    if m in UNMODELLED_MODES:
        return Severity.WARNING, f"Mode change to {m.name} failed: not modelled"
    # GUIDED is accepted without a position while disarmed (the notes: before the EKF is ready)
    if m in POSITION_MODES and not v.ekf_ready and (m != CopterMode.GUIDED or v.armed):
        return Severity.WARNING, f"Mode change to {m.name} failed: requires position"
    if m == CopterMode.AUTO and m != v.mode and (why := v.auto.refusal(v)):
        return (Severity.CRITICAL if why.startswith("Auto:") else Severity.WARNING), why
    return None
