"""Attitude controllers, one law per file on the template :class:`AttitudeController` (base.py):
AQCSM (3.22, 3.30), AdTSM (3.35-3.44), first-order SMC (2.5), ATSM (3.42-3.43) and a cascaded PID like
ArduCopter's (the Solo's built-in controller, the thesis's baseline).

Inputs of every law: attitude (roll, pitch, yaw in rad, ZYX, see :mod:`sitl.dynamics`), body rates
(rad/s), the attitude setpoint (rad) and the step dt (s). Output: body torques (N m) about x_B, y_B, z_B.
"""

from sitl.control.attitude.adtsm import Adtsm, AdtsmGains
from sitl.control.attitude.aqcsm import Aqcsm, AqcsmGains
from sitl.control.attitude.atsm import Atsm, AtsmGains
from sitl.control.attitude.base import AttitudeController, ControllerKind, SlidingGains
from sitl.control.attitude.factory import CONTROLLERS, make_attitude_controller
from sitl.control.attitude.pid import Pid, PidGains
from sitl.control.attitude.smc import Smc, SmcGains

__all__ = ["CONTROLLERS", "Adtsm", "AdtsmGains", "Aqcsm", "AqcsmGains", "Atsm", "AtsmGains", "AttitudeController",
           "ControllerKind", "Pid", "PidGains", "SlidingGains", "Smc", "SmcGains", "make_attitude_controller"]
