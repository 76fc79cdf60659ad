"""Attitude controllers (thesis 3.3-3.5 and baselines) and the position loop around them.

Pure numpy/math: no I/O, no asyncio. See :mod:`sitl.control.attitude` and :mod:`sitl.control.position`.
"""

from sitl.control.attitude import CONTROLLERS, AttitudeController, ControllerKind, make_attitude_controller
from sitl.control.position import PositionController, PositionGains

__all__ = ["CONTROLLERS", "AttitudeController", "ControllerKind", "make_attitude_controller",
           "PositionController", "PositionGains"]
