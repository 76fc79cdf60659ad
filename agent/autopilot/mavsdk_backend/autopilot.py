"""MAVSDK 4.x backend (the native ctypes binding, ``mavsdk.asyncio``): the PX4 path.

It implements :class:`agent.autopilot.base.Autopilot` through MAVSDK's plugins
(:mod:`.connection`): ``telemetry`` (state, :mod:`.telemetry`), ``action`` (arm,
takeoff, land, RTL, LOITER hold), ``offboard`` (position targets, the default) or
``action.goto_location`` (``setpoints="goto"``), ``camera`` and ``param``.
``mavlink_direct`` fills the gaps those plugins leave against ArduPilot: the exact
HEARTBEAT custom_mode, and the camera protocol when the vehicle has no separate
MAVLink camera component (:mod:`.camera`).

Choices, and why:

* **Targets go through offboard**, ``set_position_global`` with
  ``AltitudeType.REL_HOME`` (the altitude above home, as the Autopilot protocol
  gives it): MAVSDK sends SET_POSITION_TARGET_GLOBAL_INT in
  MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (the pymavlink backend's message) and re-sends it
  itself at 20 Hz, so a call is cheap and needs no ACK round trip.
  ``action.goto_location`` is a MAV_CMD_DO_REPOSITION COMMAND_INT per target, with an
  ACK round trip (and a mode check) each time, and takes AMSL altitude, converted here
  with the home altitude (``alt_rel_m + home AMSL``). Offboard's global setpoint has
  no velocity field, so ``vel_ned_mps`` feed-forward is dropped (counted in
  ``stats["vel_ff_dropped"]``); yaw is always sent (the current yaw when none given).
  MAVSDK stops streaming on its own once a HEARTBEAT shows a mode other than GUIDED
  (MAVSDK's offboard_impl; it ignores such HEARTBEATs for 3 s after an
  ``offboard.start``), so LAND/RTL are not fought by old setpoints.
* **GUIDED** is entered by MAVSDK's own ArduPilot paths: ``action.takeoff`` switches
  to GUIDED (its FlightMode.OFFBOARD) before MAV_CMD_NAV_TAKEOFF; ``hold``/``set_mode``
  re-enter it with a setpoint at the current position and ``offboard.start``.
  :meth:`arm` therefore arms in whatever mode the vehicle is in. It is not switched
  to GUIDED before takeoff, because streaming a ground setpoint would cancel the
  takeoff.
* **Takeoff altitude**: against ArduPilot, MAVSDK keeps ``set_takeoff_altitude``
  locally and puts it into NAV_TAKEOFF param7 (relative to home).
* **PX4** (HEARTBEAT.autopilot) has no GUIDED: OFFBOARD with AMSL targets, left for hold, land
  and RTL; a mode we did not command is reported on ``mode_events`` (:mod:`.px4_flight`).
* **Refusals** are typed (:mod:`.errors`).
* **Streams**: every new link is asked for the telemetry rates (:mod:`.streams`);
  giving up on them is logged at ERROR and listed by :meth:`problems`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw
from pymavlink.dialects.v20 import common as mavlink

from skynet.ardupilot import MavResult

from ..base import AutopilotKind, BackendBase, CommandRefused, LinkState, NotConnected
from .camera import CMD_IMAGE_START_CAPTURE, SeenCaptures, ack_result, from_capture_info, from_image_captured
from .camera import start_capture_command
from .connection import Session, pump, to_mavsdk_url
from .errors import MavsdkCommandRefused
from .px4_flight import Px4FlightMixin
from .px4_offboard import Intent, OffboardIntent
from .streams import DEFAULT_RATES_HZ, LinkRequests
from .telemetry import NOT_A_VEHICLE, MavsdkTelemetry

log = logging.getLogger(__name__)

# MAV_CMD ids, so that refusals carry the same command numbers as the pymavlink backend.
CMD_ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CMD_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
CMD_LAND = mavlink.MAV_CMD_NAV_LAND
CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CMD_DO_REPOSITION = mavlink.MAV_CMD_DO_REPOSITION
MSG_SET_POSITION_TARGET_GLOBAL_INT = "SET_POSITION_TARGET_GLOBAL_INT"
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1

#: Time to see the armed flag after MAVSDK's arm returned (s).
ARM_CONFIRM_S = 3.0
#: Mode changes kept for the agent (newest dropped when full), as the pymavlink backend's
MODE_EVENTS_LEN = 64


class MavsdkAutopilot(Px4FlightMixin, BackendBase):
    """A vehicle reached through MAVSDK 4.x (see module docstring).

    ``system_id``/``component_id`` are ours (255/191, as the pymavlink backend, so that
    ArduPilot's GCS failsafe watches the agent); MAVSDK heartbeats as
    MAV_TYPE_ONBOARD_CONTROLLER. ``setpoints`` is "offboard" (default) or "goto".
    """

    def __init__(self, *, system_id: int = 255, component_id: int = 191, setpoints: str = "offboard",
                 rates_hz: dict[str, float] | None = None, command_timeout_s: float = 15.0,
                 route_log: bool = True) -> None:
        if setpoints not in ("offboard", "goto"):
            raise ValueError(f"setpoints {setpoints!r}: expected 'offboard' or 'goto'")
        super().__init__()
        self.system_id = system_id
        self.component_id = component_id
        self.setpoints = setpoints
        self.command_timeout_s = command_timeout_s
        self.link_state = LinkState.DISCONNECTED
        self.stats = {"vel_ff_dropped": 0, "reconnects": 0, "rates_failed": 0}
        self._url = ""
        self._session = Session(system_id, component_id, route_log)
        self._telemetry = MavsdkTelemetry()
        self._requests = LinkRequests(self._session, self._telemetry,
                                      dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz), self.stats,
                                      self._publish_state)
        self._tasks: list[asyncio.Task] = []
        self._tick = asyncio.Event()  # replaced on every publish; waiters hold the old one
        self._captures = SeenCaptures()
        self._camera_ids: list[int] = []
        self._closing = False
        self._px4 = OffboardIntent()
        self._entering: asyncio.Task | None = None
        self.mode_events: asyncio.Queue[tuple[str, str]] = asyncio.Queue(maxsize=MODE_EVENTS_LEN)

    # ------------------------------------------------------------------ link
    @property
    def is_ardupilot(self) -> bool:
        return self._session.is_ardupilot

    @property
    def ready_reason(self) -> str:
        """Which evidence made position_ok true."""
        return self._telemetry.ready_reason

    @property
    def _param(self):
        return self._session.plugins.param

    def problems(self) -> list[str]:
        return self._requests.problems()

    def _set_link(self, new: LinkState) -> None:
        if new is not self.link_state:
            log.info("autopilot link %s -> %s", self.link_state.value, new.value)
            self.link_state = new

    async def connect(self, url: str, timeout_s: float = 10.0) -> None:
        murl = to_mavsdk_url(url)
        self._url = url
        if self._session.mavsdk is None:
            self._set_link(LinkState.CONNECTING)
            try:
                await self._session.add_connection(murl)
            except NotConnected:
                self._set_link(LinkState.DISCONNECTED)
                raise
        if self._session.system is None:
            if not await self._session.find_autopilot(timeout_s):
                raise NotConnected(f"no autopilot on {url} ({murl}) within {timeout_s:.0f} s")
            self._telemetry.is_ardupilot = self.is_ardupilot
            self._set_kind(AutopilotKind.ARDUPILOT if self.is_ardupilot else AutopilotKind.PX4
                           if "PX4" in self._session.autopilot_name.upper() else AutopilotKind.UNKNOWN)
            self._start_tasks()
        self._set_link(LinkState.CONNECTED)

    def _start_tasks(self) -> None:
        p, tel = self._session.plugins, self._telemetry
        t = p.telemetry
        subs: list[tuple[str, Callable[[], AsyncIterator], Callable[[Any], bool]]] = [
            ("position", t.subscribe_position, tel.on_position),
            ("velocity", t.subscribe_velocity_ned, tel.on_velocity),
            ("attitude", t.subscribe_attitude_euler, tel.on_attitude),
            ("raw_gps", t.subscribe_raw_gps, tel.on_raw_gps),
            ("armed", t.subscribe_armed, tel.on_armed),
            ("flight_mode", t.subscribe_flight_mode, tel.on_flight_mode),
            ("battery", t.subscribe_battery, tel.on_battery),
            ("health", t.subscribe_health, tel.on_health),
            ("home", t.subscribe_home, tel.on_home),
            ("status_text", t.subscribe_status_text, self._on_text),
            ("heartbeat", lambda: p.direct.subscribe_message("HEARTBEAT"), self._on_heartbeat),
            ("capture_info", p.camera.subscribe_capture_info, self._on_capture_info),
            ("image_captured", lambda: p.direct.subscribe_message("CAMERA_IMAGE_CAPTURED"),
             self._on_image_captured),
            ("camera_list", p.camera.subscribe_camera_list, self._on_camera_list),
            ("connected", self._session.system.is_connected_state, self._on_connected),
        ]
        for name, gen, handler in subs:
            self._tasks.append(asyncio.create_task(pump(name, gen, handler, self._publish_state),
                                                   name=f"mavsdk-{name}"))
        self._requests.restart(self._url)

    # --------------------------------------------------------------- receive
    def _on_text(self, st) -> bool:
        text = st.text.rstrip("\x00")
        self._remember_text(text)
        return self._telemetry.on_text(text)

    def _on_heartbeat(self, msg) -> bool:
        if msg.component_id != AUTOPILOT_COMPONENT or msg.system_id != self._session.sysid():
            return False
        fields = json.loads(msg.fields_json)
        if "autopilot" in fields and fields.get("type") not in NOT_A_VEHICLE:
            self._set_kind(AutopilotKind.of_heartbeat(fields["autopilot"]))
        old = self._telemetry.fields["mode"]
        changed = self._telemetry.on_heartbeat(fields)
        new = self._telemetry.fields["mode"]
        if self.is_px4 and new != old:
            self._note_mode(new)
        self._tick_only()
        return changed

    def _on_connected(self, connected: bool) -> bool:
        if self._closing:
            return False
        if connected:
            if self.link_state is LinkState.DISCONNECTED:
                self.stats["reconnects"] += 1
                # ArduPilot forgets the intervals on a new link, and the vehicle may have rebooted
                self._telemetry.forget_evidence()
                self._requests.restart(self._url)
            self._set_link(LinkState.CONNECTED)
        else:
            self._set_link(LinkState.DISCONNECTED)
            log.warning("autopilot link %s lost; MAVSDK reconnects", self._url)
        return False

    def _tick_only(self) -> None:
        tick, self._tick = self._tick, asyncio.Event()
        tick.set()

    def _publish_state(self) -> None:
        self.state = self._telemetry.snapshot()
        self._tele.publish(self.state)
        self._tick_only()

    def _next_update(self):
        return self._tick.wait()

    # -------------------------------------------------------------- commands
    def _last_text(self) -> str:
        return self.texts[-1] if self.texts else ""

    async def _call(self, command: int | str, request: Callable[[], Awaitable]) -> Any:
        """Run one MAVSDK request (``request()`` makes its awaitable, once the link is known up);
        its error becomes CommandRefused/CommandTimeout/NotConnected."""
        if self._session.system is None or self.link_state is not LinkState.CONNECTED:
            raise NotConnected(f"autopilot link {self._url or '(none)'} is {self.link_state.value}")
        return await self._session.call(command, request, self.command_timeout_s, self._last_text)

    async def arm(self, timeout_s: float = 60.0, *, require_ready: bool = True) -> None:
        """Arm (in the vehicle's current mode; :meth:`takeoff` switches to GUIDED),
        retrying refusals until the limit, then raising the last one. With
        ``require_ready=False`` it asks without first waiting for a position estimate
        (the vehicle's PreArm checks then answer)."""
        async def attempt() -> None:
            if require_ready:
                await self.wait_ready(max(0.1, deadline - time.monotonic()))
            if self.state is None or not self.state.armed:
                await self._call(CMD_ARM, lambda: self._session.plugins.action.arm())
                await self._wait_state(lambda s: s.armed, ARM_CONFIRM_S, "armed")

        deadline = time.monotonic() + timeout_s
        await self._arm_retrying(timeout_s, attempt, CMD_ARM)

    async def takeoff(self, alt_rel_m: float) -> None:
        action = self._session.plugins.action if self._session.plugins else None
        if self.is_px4:
            self._px4.commanded(Intent.FLY)  # PX4 ends the takeoff in AUTO.LOITER: the first target enters OFFBOARD
        # PX4: PARAM_SET MIS_TAKEOFF_ALT (above home) then NAV_TAKEOFF param7 NaN; ArduPilot: param7 relative
        await self._call(CMD_TAKEOFF, lambda: action.set_takeoff_altitude(float(alt_rel_m)))
        await self._call(CMD_TAKEOFF, lambda: action.takeoff())

    def _yaw_deg(self, yaw_rad: float | None) -> float:
        if yaw_rad is not None:
            return math.degrees(yaw_rad)
        st = self.state
        return math.degrees(st.att_rpy_rad[2]) if st is not None else 0.0

    async def set_target(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                         vel_ned_mps: tuple[float, float, float] | None = None,
                         yaw_rad: float | None = None) -> None:
        if vel_ned_mps is not None:
            self.stats["vel_ff_dropped"] += 1
        if self.setpoints == "goto":
            await self._goto(lat_deg, lon_deg, alt_rel_m, yaw_rad)
            return
        if self.is_px4:
            await self._px4_target(lat_deg, lon_deg, alt_rel_m, yaw_rad)
            return
        sp = PositionGlobalYaw(float(lat_deg), float(lon_deg), float(alt_rel_m), self._yaw_deg(yaw_rad),
                               PositionGlobalYaw.AltitudeType.REL_HOME)
        await self._call(MSG_SET_POSITION_TARGET_GLOBAL_INT,
                         lambda: self._session.plugins.offboard.set_position_global(sp))

    async def _goto(self, lat_deg: float, lon_deg: float, alt_rel_m: float, yaw_rad: float | None) -> None:
        st = self.state
        if st is None or st.home is None:
            raise CommandRefused(CMD_DO_REPOSITION, MavResult.TEMPORARILY_REJECTED,
                                 "home altitude unknown: goto needs AMSL altitude")
        alt_amsl_m = float(alt_rel_m + st.home[2])
        yaw = math.degrees(yaw_rad) if yaw_rad is not None else math.nan  # NaN: keep heading
        await self._call(CMD_DO_REPOSITION, lambda: self._session.plugins.action.goto_location(
            float(lat_deg), float(lon_deg), alt_amsl_m, yaw))

    async def hold(self) -> None:
        """Hold here in GUIDED: a target at the current position (resuming is one more
        target). Outside GUIDED, enter it with offboard.start. PX4: AUTO.LOITER, until a target
        leaves the held position."""
        st = self.state
        if st is None:
            raise NotConnected("no telemetry yet")
        if self.is_px4:
            self._px4.commanded(Intent.HOLD, (st.lat_deg, st.lon_deg, st.alt_rel_m))
            await self._call(CMD_DO_SET_MODE, lambda: self._session.plugins.action.hold())
            return
        await self.set_target(st.lat_deg, st.lon_deg, st.alt_rel_m, None, st.att_rpy_rad[2])
        if self.setpoints == "offboard" and st.mode != "GUIDED":
            await self._call(CMD_DO_SET_MODE, lambda: self._session.plugins.offboard.start())

    async def set_mode(self, name: str, timeout_s: float = 3.0) -> None:
        """The modes MAVSDK can reach: GUIDED (armed only), LAND, RTL, LOITER."""
        if name == "GUIDED" and self.is_px4:
            await self._px4_fly()
            return
        if name == "GUIDED":
            if self.state is None or not self.state.armed:
                raise CommandRefused(CMD_DO_SET_MODE, MavResult.UNSUPPORTED,
                                     "MAVSDK enters GUIDED with takeoff when disarmed")
            await self.hold()
        elif name == "LAND":
            await self.land()
        elif name == "RTL":
            await self.rtl()
        elif name == "LOITER":
            await self._call(CMD_DO_SET_MODE, lambda: self._session.plugins.action.hold())
        else:
            raise CommandRefused(CMD_DO_SET_MODE, MavResult.UNSUPPORTED, f"mode {name} is not reachable through MAVSDK")
        if self.is_ardupilot:
            try:
                await self._wait_state(lambda s: s.mode == name, timeout_s, f"mode {name}")
            except TimeoutError:
                raise CommandRefused(CMD_DO_SET_MODE, MavResult.FAILED,
                                     f"mode still {self.state.mode} after asking {name}") from None

    async def land(self) -> None:
        if self.is_px4:
            self._px4.commanded(Intent.LAND)
        await self._call(CMD_LAND, lambda: self._session.plugins.action.land())

    async def rtl(self) -> None:
        if self.is_px4:
            self._px4.commanded(Intent.RTL)
        await self._call(CMD_DO_SET_MODE, lambda: self._session.plugins.action.return_to_launch())

    # ---------------------------------------------------------------- camera
    def _on_camera_list(self, cl) -> bool:
        self._camera_ids = [c.component_id for c in cl.cameras]
        log.info("MAVSDK cameras: %s", self._camera_ids)
        return False

    def _on_capture_info(self, ci) -> bool:
        ev = from_capture_info(ci)
        if self._captures.first_time(ev):
            self._put_photo(ev)
        return False

    def _on_image_captured(self, msg) -> bool:
        ev = from_image_captured(json.loads(msg.fields_json))
        if self._captures.first_time(ev):
            self._put_photo(ev)
        return False

    async def trigger_camera(self, index: int) -> None:
        """camera.take_photo when MAVSDK found a camera component; else MAV_CMD_IMAGE_START_CAPTURE
        to the autopilot through mavlink_direct (our SITL's camera answers as the autopilot)."""
        if self._camera_ids:
            await self._call(CMD_IMAGE_START_CAPTURE, lambda: self._session.plugins.camera.take_photo(self._camera_ids[0]))
            return
        self._require_system()
        cmd = start_capture_command(index, (self.system_id, self.component_id),
                                    (self._session.sysid(), AUTOPILOT_COMPONENT))
        ack = await self._call(CMD_IMAGE_START_CAPTURE, lambda: self._session.plugins.direct.send_command(cmd))
        result = ack_result(ack)
        if result != MavResult.ACCEPTED:
            raise CommandRefused(CMD_IMAGE_START_CAPTURE, result,
                                 "no MAVLink camera component; sent to the autopilot via mavlink_direct")

    def _require_system(self) -> None:
        if self._session.system is None:
            raise NotConnected(f"autopilot link {self._url or '(none)'} is {self.link_state.value}")

    # ----------------------------------------------------------------- param
    async def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> float:
        """Set a parameter (float, or int when the vehicle says it is an integer).

        MAVSDK waits for the PARAM_VALUE echo and retries; a name the vehicle does not
        have is never echoed (ArduPilot ignores it), which ends as :class:`CommandTimeout`."""
        param = self._session.plugins.param if self._session.plugins else None
        try:
            await self._call(f"PARAM_SET {name}", lambda: param.set_param_float(name, float(value)))
        except MavsdkCommandRefused as exc:
            if exc.mavsdk_result != "WRONG_TYPE":
                raise
            await self._call(f"PARAM_SET {name}", lambda: param.set_param_int(name, int(value)))
        return float(value)

    # ----------------------------------------------------------------- close
    async def close(self) -> None:
        self._closing = True
        if self._entering is not None:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._entering
        await self._requests.close()
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()
        await self._session.close()
        self._set_link(LinkState.CLOSED)
