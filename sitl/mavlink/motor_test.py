"""MAV_CMD_DO_MOTOR_TEST as ArduCopter answers it (Copter::mavlink_motor_test_start and
mavlink_motor_control_check): refused with FAILED and "Motor Test: vehicle not landed" in the air;
on the ground ACCEPTED with "starting motor test", the tested outputs show the requested PWM in
SERVO_OUTPUT_RAW for the timeout, then "finished motor test". The simulated motors do not spin: the
test is the answer and the outputs a ground station sees. Times are simulated seconds.
"""

from __future__ import annotations

import enum

from skynet.ardupilot import MavResult, Severity
from sitl.vehicle import StatusText, Vehicle

#: PWM range of a motor output (MOT_PWM_MIN, MOT_PWM_MAX), us
PWM_MIN_US, PWM_MAX_US = 1000, 2000
PERCENT = 100.0
#: ArduCopter caps a motor test's timeout, s
MAX_TIMEOUT_S = 600.0
#: The motors of a quad
MOTORS = 4


class ThrottleType(enum.IntEnum):
    """MOTOR_TEST_THROTTLE_TYPE."""

    PERCENT = 0
    PWM = 1
    PILOT = 2
    COMPASS_CAL = 3


class MotorTest:
    """The running motor test of one vehicle (none until :meth:`start`)."""

    def __init__(self, vehicle: Vehicle):
        self.v = vehicle
        self.pwm: dict[int, int] = {}
        self.until_s: float | None = None

    def start(self, motor: float, throttle_type: float, throttle: float, timeout_s: float,
              count: float) -> MavResult:
        """param1 motor (1-based), param2 throttle type, param3 throttle, param4 timeout, param5 motor count."""
        v = self.v
        if v.sim.flying and not v.sim.on_ground:
            v.outbox.append(StatusText(Severity.CRITICAL, "Motor Test: vehicle not landed"))
            return MavResult.FAILED
        first = max(int(motor), 1)
        n = max(int(count), 1)
        kind = int(throttle_type)
        if kind == ThrottleType.PWM:
            pwm = int(throttle)
        elif kind == ThrottleType.PERCENT:
            pwm = int(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * min(max(throttle, 0.0), PERCENT) / PERCENT)
        else:
            pwm = PWM_MIN_US
        if self.until_s is None:
            v.outbox.append(StatusText(Severity.INFO, "starting motor test"))
        self.pwm = {m: pwm for m in range(first, min(first + n, MOTORS + 1))}
        self.until_s = v.t_s + min(max(timeout_s, 0.0), MAX_TIMEOUT_S)
        return MavResult.ACCEPTED

    def poll(self) -> None:
        """End the test when its timeout has passed."""
        if self.until_s is not None and self.v.t_s >= self.until_s:
            self.until_s = None
            self.pwm = {}
            self.v.outbox.append(StatusText(Severity.INFO, "finished motor test"))
