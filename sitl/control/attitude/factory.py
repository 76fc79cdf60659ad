"""The attitude laws by kind, and a fresh controller of a kind with its thesis design values."""

from __future__ import annotations

from sitl.control.attitude.adtsm import Adtsm
from sitl.control.attitude.aqcsm import Aqcsm
from sitl.control.attitude.atsm import Atsm
from sitl.control.attitude.base import AttitudeController, ControllerKind, SlidingGains
from sitl.control.attitude.pid import Pid
from sitl.control.attitude.smc import Smc
from sitl.dynamics import QuadParams

CONTROLLERS = {ControllerKind.ADTSM: Adtsm, ControllerKind.AQCSM: Aqcsm, ControllerKind.SMC: Smc,
               ControllerKind.ATSM: Atsm, ControllerKind.PID: Pid}


def make_attitude_controller(kind: ControllerKind | str, params: QuadParams,
                             sliding: SlidingGains | None = None) -> AttitudeController:
    """A fresh controller of ``kind`` with its default (thesis) design values, using nominal ``params``."""
    return CONTROLLERS[ControllerKind(kind)](params, sliding)
