"""The MAVSDK backend's PX4 flight: autopilot detection, AMSL setpoints, entering OFFBOARD, and
telling our mode changes from a pilot's or a failsafe's (the intention itself: :mod:`.px4_offboard`).

A mixin of :class:`.autopilot.MavsdkAutopilot` (it uses its ``_call``, ``_session``, ``_telemetry``,
``_px4``, ``_entering``, ``mode_events`` and ``state``)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw
from pymavlink.dialects.v20 import common as mavlink

from skynet.ardupilot import MavResult

from ..base import AutopilotKind, CommandRefused
from .px4_offboard import OFFBOARD, Intent

log = logging.getLogger("agent.autopilot.mavsdk_backend.autopilot")

CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
MSG_SET_POSITION_TARGET_GLOBAL_INT = "SET_POSITION_TARGET_GLOBAL_INT"


class Px4FlightMixin:
    """PX4 OFFBOARD flight for the MAVSDK backend."""

    @property
    def is_px4(self) -> bool:
        return self.autopilot_kind is AutopilotKind.PX4

    def _set_kind(self, kind: AutopilotKind) -> None:
        if kind is not self.autopilot_kind and kind is not AutopilotKind.UNKNOWN:
            log.info("autopilot is %s", kind.value)
            self.autopilot_kind = kind
            self._telemetry.is_px4 = kind is AutopilotKind.PX4

    def _note_mode(self, mode: str) -> None:
        """PX4 shows a new mode: queue it on mode_events as commanded or external (logged)."""
        ev = "external" if self._px4.on_mode(mode) else "commanded"
        with contextlib.suppress(asyncio.QueueFull):
            self.mode_events.put_nowait((mode, ev))
        if ev == "external":
            log.warning("mode changed to %s without our command", mode)

    def _home_amsl_m(self, command: int | str) -> float:
        st = self.state
        if st is None or st.home is None:
            raise CommandRefused(command, MavResult.TEMPORARILY_REJECTED, "home altitude unknown: PX4 needs AMSL")
        return float(st.home[2])

    async def _px4_target(self, lat_deg: float, lon_deg: float, alt_rel_m: float, yaw_rad: float | None) -> None:
        """A PX4 setpoint in AMSL (PX4 flies MAV_FRAME_GLOBAL_RELATIVE_ALT 2 (origin - home) too high), then
        OFFBOARD entered in the background when the agent means to fly targets and PX4 is elsewhere
        (one setpoint has gone out: PX4 requires one within COM_OF_LOSS_T)."""
        alt_amsl_m = float(alt_rel_m) + self._home_amsl_m(MSG_SET_POSITION_TARGET_GLOBAL_INT)
        sp = PositionGlobalYaw(float(lat_deg), float(lon_deg), alt_amsl_m, self._yaw_deg(yaw_rad),
                               PositionGlobalYaw.AltitudeType.AMSL)
        await self._call(MSG_SET_POSITION_TARGET_GLOBAL_INT,
                         lambda: self._session.plugins.offboard.set_position_global(sp))
        st = self.state
        busy = self._entering is not None and not self._entering.done()
        if st is not None and not busy and self._px4.should_enter(time.monotonic(), st.mode, st.armed,
                                                                  (lat_deg, lon_deg, alt_rel_m)):
            self._entering = asyncio.create_task(self._enter_offboard(), name="mavsdk-offboard-start")

    async def _enter_offboard(self) -> None:
        try:
            await self._call(CMD_DO_SET_MODE, lambda: self._session.plugins.offboard.start())
            log.info("OFFBOARD entered")
        except Exception as exc:  # refused (no setpoint yet, a failsafe): the next target tries again
            log.warning("OFFBOARD not entered: %s", exc)

    async def _px4_fly(self) -> None:
        """The agent's GUIDED on PX4: OFFBOARD at the current position, now."""
        st = self.state
        if st is None or not st.armed:
            raise CommandRefused(CMD_DO_SET_MODE, MavResult.UNSUPPORTED, "PX4 enters OFFBOARD armed, after takeoff")
        self._px4.commanded(Intent.FLY)
        await self._px4_target(st.lat_deg, st.lon_deg, st.alt_rel_m, st.att_rpy_rad[2])
        if st.mode != OFFBOARD:
            await self._call(CMD_DO_SET_MODE, lambda: self._session.plugins.offboard.start())

