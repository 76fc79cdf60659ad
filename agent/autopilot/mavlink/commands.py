"""MAVLink request/answer exchanges with the autopilot, and the position target message.

* COMMAND_LONG matched to its COMMAND_ACK by command id, with a time limit
  per try and a number of retransmissions (the confirmation field counts
  them, as the MAVLink command protocol asks). IN_PROGRESS acks are not an
  answer. A refusal raises :class:`CommandRefused` with the MAV_RESULT and
  the last STATUSTEXT.
* PARAM_SET matched to its PARAM_VALUE echo by name.
* SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: the
  altitude is above home (``alt_rel_m``). Each vehicle's LOCAL_NED has its
  own EKF origin, so local targets could not be shared between vehicles.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from skynet.ardupilot import (TYPEMASK_ACCEL_IGNORE, TYPEMASK_VELOCITY_IGNORE, TYPEMASK_YAW_IGNORE,
                              TYPEMASK_YAW_RATE_IGNORE, MavResult)

from ..base import CommandRefused, CommandTimeout
from .telemetry import DEGE7_PER_DEG, cstr

#: COMMAND_LONG carries seven float parameters.
COMMAND_LONG_PARAMS = 7
#: The frame of our position targets: lat/lon WGS84, altitude above home.
TARGET_FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: SET_POSITION_TARGET type_mask bits (set = ignore that field), from skynet.ardupilot.
IGNORE_VEL = TYPEMASK_VELOCITY_IGNORE
IGNORE_ACC = TYPEMASK_ACCEL_IGNORE
IGNORE_YAW = TYPEMASK_YAW_IGNORE
IGNORE_YAW_RATE = TYPEMASK_YAW_RATE_IGNORE
#: time_boot_ms is a uint32 of milliseconds.
MS_PER_S = 1000
UINT32_MASK = 0xFFFFFFFF


def position_target(mav, time_boot_ms: int, target: tuple[int, int], lat_deg: float, lon_deg: float,
                    alt_rel_m: float, vel_ned_mps: tuple[float, float, float] | None, yaw_rad: float | None):
    """SET_POSITION_TARGET_GLOBAL_INT to (lat, lon, ``alt_rel_m`` above home), with the
    velocity feed-forward (NED m/s) and yaw (rad from north) when given."""
    mask = IGNORE_ACC | IGNORE_YAW_RATE
    vx = vy = vz = 0.0
    if vel_ned_mps is None:
        mask |= IGNORE_VEL
    else:
        vx, vy, vz = vel_ned_mps
    if yaw_rad is None:
        mask |= IGNORE_YAW
    return mav.set_position_target_global_int_encode(
        time_boot_ms & UINT32_MASK, target[0], target[1], TARGET_FRAME, mask,
        int(round(lat_deg * DEGE7_PER_DEG)), int(round(lon_deg * DEGE7_PER_DEG)), float(alt_rel_m),
        vx, vy, vz, 0.0, 0.0, 0.0, 0.0 if yaw_rad is None else float(yaw_rad), 0.0)


class Exchanges:
    """Requests that wait for the autopilot's answer.

    ``send`` sends one message (raising NotConnected when the link is down);
    ``target`` gives the (system, component) to address; ``last_text`` the
    latest STATUSTEXT, quoted in refusals. The receive side calls
    :meth:`on_command_ack` and :meth:`on_param_value`."""

    def __init__(self, mav, send: Callable[[object], None], target: Callable[[], tuple[int, int]],
                 last_text: Callable[[], str], *, ack_timeout_s: float, retries: int) -> None:
        self._mav = mav
        self._send = send
        self._target = target
        self._last_text = last_text
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self._acks: dict[int, asyncio.Future] = {}
        self._cmd_locks: dict[int, asyncio.Lock] = {}
        self._params: dict[str, asyncio.Future] = {}

    def on_command_ack(self, msg) -> None:
        fut = self._acks.get(msg.command)
        if fut is not None and not fut.done() and msg.result != MavResult.IN_PROGRESS:
            fut.set_result(msg.result)

    def on_param_value(self, msg) -> None:
        fut = self._params.get(cstr(msg.param_id))
        if fut is not None and not fut.done():
            fut.set_result(msg.param_value)

    async def command(self, cmd: int, *params: float, timeout_s: float | None = None,
                      retries: int | None = None, target_component: int | None = None) -> None:
        """COMMAND_LONG matched to its COMMAND_ACK; raise on refusal or silence."""
        p = list(params) + [0.0] * (COMMAND_LONG_PARAMS - len(params))
        timeout_s = self.ack_timeout_s if timeout_s is None else timeout_s
        retries = self.retries if retries is None else retries
        async with self._cmd_locks.setdefault(cmd, asyncio.Lock()):
            for confirmation in range(retries + 1):
                fut = asyncio.get_running_loop().create_future()
                self._acks[cmd] = fut
                ts, tc = self._target()
                tc = tc if target_component is None else target_component
                self._send(self._mav.command_long_encode(ts, tc, cmd, confirmation, *p))
                try:
                    result = await asyncio.wait_for(fut, timeout_s)
                except TimeoutError:
                    continue
                finally:
                    self._acks.pop(cmd, None)
                if result == MavResult.ACCEPTED:
                    return
                raise CommandRefused(cmd, result, self._last_text())
            raise CommandTimeout(cmd, timeout_s * (retries + 1))

    async def set_param(self, name: str, value: float, timeout_s: float) -> float:
        """PARAM_SET and wait for the PARAM_VALUE echo; returns the value set."""
        for _ in range(self.retries + 1):
            fut = asyncio.get_running_loop().create_future()
            self._params[name] = fut
            ts, tc = self._target()
            self._send(self._mav.param_set_encode(ts, tc, name.encode(), float(value),
                                                  mavlink.MAV_PARAM_TYPE_REAL32))
            try:
                return await asyncio.wait_for(fut, timeout_s)
            except TimeoutError:
                continue
            finally:
                self._params.pop(name, None)
        raise CommandTimeout(f"PARAM_SET {name}", timeout_s)
