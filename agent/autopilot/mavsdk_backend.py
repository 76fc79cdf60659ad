"""MAVSDK 4.x backend (the native ctypes binding, ``mavsdk.asyncio``): the PX4 path.

It implements :class:`agent.autopilot.base.Autopilot` through MAVSDK's plugins:
``telemetry`` (state), ``action`` (arm, takeoff, land, RTL, LOITER hold), ``offboard``
(position targets, the default) or ``action.goto_location`` (``setpoints="goto"``),
``camera`` and ``param``. ``mavlink_direct`` fills the gaps those plugins leave
against ArduPilot: the exact HEARTBEAT custom_mode, and the camera protocol when the
vehicle has no separate MAVLink camera component (our SITL's camera answers as the
autopilot, which MAVSDK's camera plugin does not look at).

Choices, and why:

* **Targets go through offboard**, ``set_position_global`` with
  ``AltitudeType.REL_HOME``: MAVSDK sends SET_POSITION_TARGET_GLOBAL_INT in
  MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (the pymavlink backend's message) and re-sends it
  itself at 20 Hz, so a call is cheap and needs no ACK round trip.
  ``action.goto_location`` is a MAV_CMD_DO_REPOSITION COMMAND_INT per target, with an
  ACK round trip (and a mode check) each time, and takes AMSL altitude, converted here
  with the home altitude (``rel_alt_m + home AMSL``). Offboard's global setpoint has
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
* **Refusals**: MAVSDK reports its own result enums (ActionResult, ...), not the
  MAV_RESULT; :class:`MavsdkCommandRefused` keeps the enum's name and maps it to the
  nearest MAV_RESULT (MAVSDK folds DENIED and TEMPORARILY_REJECTED into
  COMMAND_DENIED, so both become 2). The text is the enum name plus the last
  STATUSTEXT (e.g. "COMMAND_DENIED; PreArm: Need Position Estimate").
  TIMEOUT raises :class:`CommandTimeout`; NO_SYSTEM/CONNECTION_ERROR raise
  :class:`NotConnected`.
* **position_ok**: MAVSDK's health (global position + home ok; from SYS_STATUS
  sensor bits or a 3D GPS fix with >= 8 satellites) or, for ArduPilot, evidence the
  EKF uses GPS: the GPS global origin is known, or STATUSTEXT said "using GPS".
  (Against real ArduCopter the MAVSDK health flags were seen never to turn true.)
* **Streams**: ArduPilot sends only HEARTBEAT/SYS_STATUS by default; MAVSDK does
  not ask for the rest by itself, so the ``telemetry.set_rate_*`` calls ask
  (MAV_CMD_SET_MESSAGE_INTERVAL) on connection and after every reconnection.
* **Blocking**: every MAVSDK call that may block runs in the default executor
  (``mavsdk.asyncio`` does that); subscriptions arrive on MAVSDK's thread and are
  handed to the loop with ``call_soon_threadsafe`` by ``mavsdk.asyncio``. A blocking
  call cannot be cancelled, and one still blocked when ``Mavsdk.destroy()`` runs
  never returns (its thread then blocks interpreter exit), so :meth:`close` waits
  for the requests in flight (MAVSDK times them out itself) before destroying.

URLs: ``tcp:HOST:PORT`` -> ``tcpout://HOST:PORT``, ``udpin:HOST:PORT`` ->
``udpin://HOST:PORT``; a URL already in MAVSDK's form (``scheme://...``) is passed on.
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

from .base import (BackendBase, CommandRefused, CommandTimeout, LatestFanout, LinkState, NotConnected, PhotoCaptured,
                   VehicleState)
from skynet.ardupilot import MavResult, mode_name

log = logging.getLogger(__name__)
_mavsdk_log = logging.getLogger("mavsdk")

# MAV_CMD ids, so that refusals carry the same command numbers as the pymavlink backend.
CMD_ARM = 400
CMD_TAKEOFF = 22
CMD_LAND = 21
CMD_DO_SET_MODE = 176
CMD_DO_REPOSITION = 192
CMD_IMAGE_START_CAPTURE = 2000
CMD_SET_MESSAGE_INTERVAL = 511
MSG_SET_POSITION_TARGET_GLOBAL_INT = "SET_POSITION_TARGET_GLOBAL_INT"

#: MAVSDK result names -> nearest MAV_RESULT (skynet.ardupilot.MavResult).
_MAV_RESULT = {
    "BUSY": MavResult.TEMPORARILY_REJECTED, "COMMAND_DENIED": MavResult.DENIED, "COMMAND_DENIED_LANDED_STATE_UNKNOWN": MavResult.DENIED,
    "COMMAND_DENIED_NOT_LANDED": MavResult.DENIED, "DENIED": MavResult.DENIED, "NO_SETPOINT_SET": MavResult.DENIED, "PARAMETER_ERROR": MavResult.DENIED,
    "INVALID_ARGUMENT": MavResult.DENIED, "WRONG_ARGUMENT": MavResult.DENIED, "CAMERA_ID_INVALID": MavResult.DENIED, "WRONG_TYPE": MavResult.DENIED,
    "DOES_NOT_EXIST": MavResult.DENIED, "VALUE_OUT_OF_RANGE": MavResult.DENIED, "PERMISSION_DENIED": MavResult.DENIED,
    "UNSUPPORTED": MavResult.UNSUPPORTED, "PROTOCOL_UNSUPPORTED": MavResult.UNSUPPORTED, "ACTION_UNSUPPORTED": MavResult.UNSUPPORTED, "UNAVAILABLE": MavResult.UNSUPPORTED,
    "VTOL_TRANSITION_SUPPORT_UNKNOWN": MavResult.UNSUPPORTED, "NO_VTOL_TRANSITION_SUPPORT": MavResult.UNSUPPORTED,
    "FAILED": MavResult.FAILED, "ERROR": MavResult.FAILED, "UNKNOWN": MavResult.FAILED, "INVALID_MESSAGE": MavResult.FAILED, "INVALID_FIELD": MavResult.FAILED,
    "IN_PROGRESS": MavResult.IN_PROGRESS,
}
_TIMEOUTS = {"TIMEOUT"}
_LINK_DOWN = {"NO_SYSTEM", "CONNECTION_ERROR"}

#: MAVSDK FlightMode names -> ArduCopter mode names (MAVSDK's own mapping, reversed),
#: used until the first HEARTBEAT gives the exact custom_mode.
_ARDUCOPTER_NAME = {"OFFBOARD": "GUIDED", "HOLD": "LOITER", "RETURN_TO_LAUNCH": "RTL", "LAND": "LAND",
                    "STABILIZED": "STABILIZE", "MANUAL": "STABILIZE", "MISSION": "AUTO",
                    "ALTCTL": "ALT_HOLD", "POSCTL": "POSHOLD", "ACRO": "ACRO", "FOLLOW_ME": "FOLLOW"}

#: Telemetry rates (Hz) asked for on every connection (telemetry.set_rate_<name>).
DEFAULT_RATES_HZ = {"position": 20.0, "attitude_euler": 20.0, "velocity_ned": 20.0, "gps_info": 2.0,
                    "battery": 1.0, "home": 0.5}


class MavsdkCommandRefused(CommandRefused):
    """A refusal reported by MAVSDK: ``mavsdk_result`` is its result enum's name."""

    def __init__(self, command: int | str, result: int, text: str, mavsdk_result: str) -> None:
        self.mavsdk_result = mavsdk_result
        super().__init__(command, result, text)


def to_mavsdk_url(url: str) -> str:
    """``tcp:HOST:PORT`` -> ``tcpout://HOST:PORT``; ``udpin:HOST:PORT`` -> ``udpin://HOST:PORT``."""
    if "://" in url:
        return url
    try:
        scheme, host, port = url.split(":")
        int(port)
    except ValueError:
        scheme = ""
    if scheme == "tcp":
        return f"tcpout://{host}:{port}"
    if scheme == "udpin":
        return f"udpin://{host}:{port}"
    raise ValueError(f"autopilot url {url!r}: expected tcp:HOST:PORT, udpin:HOST:PORT or a MAVSDK url")


_NOISY = ("Sending message failed", "Connect error")


def _route_mavsdk_log() -> None:
    """Send MAVSDK's own log lines to Python logging (process-wide, as MAVSDK's is)."""
    from mavsdk import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING,
              LogLevel.ERROR: logging.ERROR}

    def on_log(level, message, file, line):  # MAVSDK's thread; logging is thread-safe
        lvl = levels.get(level, logging.INFO)
        if message.startswith(_NOISY):  # repeated at every send while the link is down
            lvl = logging.DEBUG
        _mavsdk_log.log(lvl, "%s (%s:%s)", message, file, line)
        return True  # suppress MAVSDK's own printing

    log_subscribe(on_log)


class MavsdkAutopilot(BackendBase):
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
        self.system_id = system_id
        self.component_id = component_id
        self.setpoints = setpoints
        self.rates_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self.command_timeout_s = command_timeout_s
        self.route_log = route_log
        self.link_state = LinkState.DISCONNECTED
        self.state: VehicleState | None = None
        self.texts: list[str] = []  # recent STATUSTEXTs, newest last
        self.ready_reason = ""  # which evidence made position_ok true
        self.stats = {"vel_ff_dropped": 0, "reconnects": 0, "rates_failed": 0}
        self._url = ""
        self._mavsdk = None
        self._system = None
        self._tel = self._action = self._offboard = self._param = self._camera = self._direct = None
        self._autopilot_name = ""
        self._tasks: list[asyncio.Task] = []
        self._inflight: set[asyncio.Future] = set()  # MAVSDK requests whose thread has not returned
        self._tick = asyncio.Event()  # replaced on every publish; waiters hold the old one
        self._tele: LatestFanout[VehicleState] = LatestFanout()
        self._photo_q: asyncio.Queue[PhotoCaptured] = asyncio.Queue(maxsize=1024)
        self._photo_seen: list[tuple[int, int]] = []
        self._camera_ids: list[int] = []
        self._rates_wanted = asyncio.Event()
        self._fields: dict[str, Any] = dict(
            lat_deg=math.nan, lon_deg=math.nan, alt_m=math.nan, rel_alt_m=math.nan,
            vel_ned_mps=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0), mode="UNKNOWN", custom_mode=-1,
            armed=False, battery_pct=-1.0, battery_v=0.0, position_ok=False, home=None, last_text="")
        self._have_pos = False
        self._health_ok = False
        self._origin_ok = False
        self._text_gps = False
        self._hb_mode = False  # custom_mode known from a HEARTBEAT
        self._closing = False

    # ------------------------------------------------------------------ link
    def _set_link(self, new: LinkState) -> None:
        if new is not self.link_state:
            log.info("autopilot link %s -> %s", self.link_state.value, new.value)
            self.link_state = new

    async def connect(self, url: str, timeout_s: float = 10.0) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError

        murl = to_mavsdk_url(url)
        self._url = url
        if self._mavsdk is None:
            if self.route_log:
                _route_mavsdk_log()
            cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
            cfg.system_id = self.system_id
            cfg.component_id = self.component_id
            self._mavsdk = Mavsdk(cfg)
            self._set_link(LinkState.CONNECTING)
            try:
                await self._mavsdk.add_any_connection(murl)
            except MavsdkConnectionError as exc:
                self._set_link(LinkState.DISCONNECTED)
                raise NotConnected(f"MAVSDK could not open {murl}: {exc}") from exc
        if self._system is None:
            system = await self._mavsdk.first_autopilot(timeout_s)
            if system is None:
                raise NotConnected(f"no autopilot on {url} ({murl}) within {timeout_s:.0f} s")
            self._system = system
            self._autopilot_name = (await system.autopilot_type()).name
            self._make_plugins(system)
            self._start_tasks()
        self._set_link(LinkState.CONNECTED)

    def _make_plugins(self, system) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.camera import CameraAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._tel = TelemetryAsync(system)
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._param = ParamAsync(system)
        self._camera = CameraAsync(system)
        self._direct = MavlinkDirectAsync(system)

    @property
    def is_ardupilot(self) -> bool:
        return "ARDU" in self._autopilot_name.upper()

    def _start_tasks(self) -> None:
        t = self._tel
        subs: list[tuple[str, Callable[[], AsyncIterator], Callable[[Any], bool]]] = [
            ("position", t.subscribe_position, self._on_position),
            ("velocity", t.subscribe_velocity_ned, self._on_velocity),
            ("attitude", t.subscribe_attitude_euler, self._on_attitude),
            ("armed", t.subscribe_armed, self._on_armed),
            ("flight_mode", t.subscribe_flight_mode, self._on_flight_mode),
            ("battery", t.subscribe_battery, self._on_battery),
            ("health", t.subscribe_health, self._on_health),
            ("home", t.subscribe_home, self._on_home),
            ("status_text", t.subscribe_status_text, self._on_text),
            ("heartbeat", lambda: self._direct.subscribe_message("HEARTBEAT"), self._on_heartbeat),
            ("capture_info", self._camera.subscribe_capture_info, self._on_capture_info),
            ("image_captured", lambda: self._direct.subscribe_message("CAMERA_IMAGE_CAPTURED"),
             self._on_image_captured),
            ("camera_list", self._camera.subscribe_camera_list, self._on_camera_list),
            ("connected", self._system.is_connected_state, self._on_connected),
        ]
        for name, gen, handler in subs:
            self._tasks.append(asyncio.create_task(self._pump(name, gen, handler), name=f"mavsdk-{name}"))
        self._rates_wanted.set()
        self._tasks.append(asyncio.create_task(self._rates_loop(), name="mavsdk-rates"))

    async def _pump(self, name: str, gen: Callable[[], AsyncIterator], handler: Callable[[Any], bool]) -> None:
        """Feed one MAVSDK subscription into the state; a bad sample is logged, not fatal."""
        agen = gen()
        try:
            async for item in agen:
                try:
                    if handler(item):
                        self._publish_state()
                except Exception:
                    log.exception("bad MAVSDK %s sample", name)
        finally:
            with contextlib.suppress(Exception):
                await agen.aclose()

    async def _rates_loop(self) -> None:
        """Ask for the telemetry rates, and poll the EKF origin; start over on each new link."""
        while not self._closing:
            await self._rates_wanted.wait()
            self._rates_wanted.clear()
            pending = dict(self.rates_hz)
            for _ in range(30):
                if self._rates_wanted.is_set():
                    break  # a new link came up meanwhile: ask it everything
                for name, hz in list(pending.items()):
                    try:
                        await asyncio.shield(self._track(getattr(self._tel, f"set_rate_{name}")(hz)))
                        pending.pop(name)
                    except Exception as exc:  # MAVSDK TelemetryError: the vehicle may be booting
                        self.stats["rates_failed"] += 1
                        log.debug("set_rate_%s(%s): %s", name, hz, exc)
                if self.is_ardupilot and not self._origin_ok:
                    await self._poll_origin()
                if not pending and (self._origin_ok or not self.is_ardupilot):
                    break
                await asyncio.sleep(1.0)
            if pending and not self._rates_wanted.is_set():
                log.warning("MAVSDK: rates not accepted: %s", sorted(pending))

    async def _poll_origin(self) -> None:
        try:
            await asyncio.wait_for(asyncio.shield(self._track(self._tel.get_gps_global_origin())), 5.0)
        except Exception as exc:  # not known yet (EKF has no GPS), or unsupported
            log.debug("gps global origin: %s", exc)
            return
        self._origin_ok = True
        if self._update_position_ok():
            self._publish_state()

    # --------------------------------------------------------------- receive
    def _on_position(self, p) -> bool:
        self._have_pos = True
        self._fields.update(lat_deg=p.latitude_deg, lon_deg=p.longitude_deg, alt_m=p.absolute_altitude_m,
                            rel_alt_m=p.relative_altitude_m)
        self._update_position_ok()
        return True

    def _on_velocity(self, v) -> bool:
        self._fields["vel_ned_mps"] = (v.north_m_s, v.east_m_s, v.down_m_s)
        return False  # published with the next position

    def _on_attitude(self, e) -> bool:
        self._fields["att_rpy_rad"] = (math.radians(e.roll_deg), math.radians(e.pitch_deg),
                                       math.radians(e.yaw_deg))
        return False

    def _on_armed(self, armed: bool) -> bool:
        changed = self._fields["armed"] != bool(armed)
        self._fields["armed"] = bool(armed)
        return changed

    def _on_flight_mode(self, fm) -> bool:
        if self._hb_mode and self.is_ardupilot:
            return False  # the HEARTBEAT's custom_mode names the ArduCopter mode exactly
        name = fm.name
        if self.is_ardupilot:
            name = _ARDUCOPTER_NAME.get(name, name)
        changed = self._fields["mode"] != name
        self._fields["mode"] = name
        return changed

    def _on_heartbeat(self, msg) -> bool:
        if msg.component_id != 1 or (self._system is not None and msg.system_id != self._sysid()):
            return False
        f = json.loads(msg.fields_json)
        if f.get("type") in (6, 18) or f.get("autopilot") == 8:  # GCS, onboard controller, INVALID
            return False
        cm = int(f.get("custom_mode", -1))
        name = mode_name(cm) if self.is_ardupilot else self._fields["mode"]
        changed = cm != self._fields["custom_mode"] or name != self._fields["mode"]
        self._hb_mode = True
        self._fields.update(custom_mode=cm, mode=name,
                            armed=bool(int(f.get("base_mode", 0)) & 0x80))
        self._tick_only()
        return changed

    def _sysid(self) -> int:
        if not hasattr(self, "_sysid_cache"):
            self._sysid_cache = self._system._system.get_system_id()
        return self._sysid_cache

    def _on_battery(self, b) -> bool:
        pct = b.remaining_percent
        self._fields.update(battery_pct=float(pct) if pct == pct else -1.0,
                            battery_v=float(b.voltage_v) if b.voltage_v == b.voltage_v else 0.0)
        return False

    def _on_health(self, h) -> bool:
        self._health_ok = bool(h.is_global_position_ok and h.is_home_position_ok)
        return self._update_position_ok()

    def _on_home(self, h) -> bool:
        home = (h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
        if any(math.isnan(v) for v in home):
            return False
        changed = self._fields["home"] != home
        self._fields["home"] = home
        self._update_position_ok()
        return changed

    def _on_text(self, st) -> bool:
        text = st.text.rstrip("\x00")
        self.texts = (self.texts + [text])[-20:]
        self._fields["last_text"] = text
        if "using GPS" in text:
            self._text_gps = True
        log.info("autopilot: %s", text)
        return self._update_position_ok()

    def _on_connected(self, connected: bool) -> bool:
        if self._closing:
            return False
        if connected:
            if self.link_state is LinkState.DISCONNECTED:
                self.stats["reconnects"] += 1
                # ArduPilot forgets the intervals on a new link, and the vehicle may have rebooted:
                # ask again, and gather the EKF evidence again
                self._origin_ok = self._text_gps = False
                self._rates_wanted.set()
            self._set_link(LinkState.CONNECTED)
        else:
            self._set_link(LinkState.DISCONNECTED)
            log.warning("autopilot link %s lost; MAVSDK reconnects", self._url)
        return False

    def _update_position_ok(self) -> bool:
        reasons = []
        if self._health_ok:
            reasons.append("mavsdk health")
        if self._origin_ok:
            reasons.append("gps global origin")
        if self._text_gps:
            reasons.append("statustext using GPS")
        ok = self._have_pos and bool(reasons)
        changed = ok != self._fields["position_ok"]
        self._fields["position_ok"] = ok
        self.ready_reason = ", ".join(reasons) if ok else ""
        return changed

    def _tick_only(self) -> None:
        tick, self._tick = self._tick, asyncio.Event()
        tick.set()

    def _publish_state(self) -> None:
        self.state = VehicleState(t_mono_ns=time.monotonic_ns(), **self._fields)
        self._tele.publish(self.state)
        self._tick_only()

    def _next_update(self):
        return self._tick.wait()

    # -------------------------------------------------------------- commands
    def _require_link(self) -> None:
        if self._system is None or self.link_state is not LinkState.CONNECTED:
            raise NotConnected(f"autopilot link {self._url or '(none)'} is {self.link_state.value}")

    def _track(self, aw: Awaitable) -> asyncio.Future:
        """Run a MAVSDK request as its own task, kept until its executor thread returns.

        Cancelling the caller does not stop a blocking MAVSDK call, and a call still
        blocked when ``Mavsdk.destroy()`` runs never returns (its thread then blocks
        interpreter exit): :meth:`close` waits for these first."""
        fut = asyncio.ensure_future(aw)
        self._inflight.add(fut)
        fut.add_done_callback(self._inflight.discard)
        fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # retrieved: no warning
        return fut

    async def _call(self, command: int | str, request: Callable[[], Awaitable]) -> Any:
        """Run one MAVSDK request (``request()`` makes its awaitable, once the link is known up);
        its error becomes CommandRefused/CommandTimeout/NotConnected."""
        from mavsdk import MavsdkError

        self._require_link()
        t0 = time.monotonic()
        try:
            return await asyncio.wait_for(asyncio.shield(self._track(request())), self.command_timeout_s)
        except TimeoutError:
            raise CommandTimeout(command, self.command_timeout_s) from None
        except MavsdkError as exc:
            result = getattr(exc, "result", None)
            name = getattr(result, "name", str(result))
            if name in _TIMEOUTS:  # MAVSDK's own retries ran out
                raise CommandTimeout(command, time.monotonic() - t0) from exc
            if name in _LINK_DOWN:
                raise NotConnected(f"{getattr(exc, 'origin', command)}: {name}") from exc
            text = name + (f"; {self.texts[-1]}" if self.texts else "")
            raise MavsdkCommandRefused(command, _MAV_RESULT.get(name, MavResult.FAILED), text, name) from exc

    async def arm(self, timeout_s: float = 60.0, *, require_ready: bool = True) -> None:
        """Arm (in the vehicle's current mode; :meth:`takeoff` switches to GUIDED),
        retrying refusals until the limit, then raising the last one. With
        ``require_ready=False`` it asks without first waiting for a position estimate
        (the vehicle's PreArm checks then answer)."""
        async def attempt() -> bool:
            if require_ready:
                await self.wait_ready(max(0.1, deadline - time.monotonic()))
            if self.state is None or not self.state.armed:
                await self._call(CMD_ARM, lambda: self._action.arm())
                await self._wait_state(lambda s: s.armed, 3.0, "armed")
            return True

        deadline = time.monotonic() + timeout_s
        await self._arm_retrying(timeout_s, attempt, CMD_ARM, lambda: self.texts[-1] if self.texts else "")

    async def takeoff(self, rel_alt_m: float) -> None:
        await self._call(CMD_TAKEOFF, lambda: self._action.set_takeoff_altitude(float(rel_alt_m)))
        await self._call(CMD_TAKEOFF, lambda: self._action.takeoff())

    def _yaw_deg(self, yaw_rad: float | None) -> float:
        if yaw_rad is not None:
            return math.degrees(yaw_rad)
        st = self.state
        return math.degrees(st.att_rpy_rad[2]) if st is not None else 0.0

    async def set_target(self, lat_deg: float, lon_deg: float, rel_alt_m: float,
                         vel_ned_mps: tuple[float, float, float] | None = None,
                         yaw_rad: float | None = None) -> None:
        if vel_ned_mps is not None:
            self.stats["vel_ff_dropped"] += 1
        if self.setpoints == "goto":
            await self._goto(lat_deg, lon_deg, rel_alt_m, yaw_rad)
            return
        from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw

        sp = PositionGlobalYaw(float(lat_deg), float(lon_deg), float(rel_alt_m), self._yaw_deg(yaw_rad),
                               PositionGlobalYaw.AltitudeType.REL_HOME)
        await self._call(MSG_SET_POSITION_TARGET_GLOBAL_INT, lambda: self._offboard.set_position_global(sp))

    async def _goto(self, lat_deg: float, lon_deg: float, rel_alt_m: float, yaw_rad: float | None) -> None:
        st = self.state
        if st is None or st.home is None:
            raise CommandRefused(CMD_DO_REPOSITION, 1, "home altitude unknown: goto needs AMSL altitude")
        yaw = math.degrees(yaw_rad) if yaw_rad is not None else math.nan  # NaN: keep heading
        await self._call(CMD_DO_REPOSITION, lambda: self._action.goto_location(float(lat_deg), float(lon_deg),
                         float(rel_alt_m + st.home[2]), yaw))

    async def hold(self) -> None:
        """Hold here in GUIDED: a target at the current position (resuming is one more
        target). Outside GUIDED, enter it with offboard.start."""
        st = self.state
        if st is None:
            raise NotConnected("no telemetry yet")
        await self.set_target(st.lat_deg, st.lon_deg, st.rel_alt_m, None, st.att_rpy_rad[2])
        if self.setpoints == "offboard" and st.mode != "GUIDED":
            await self._call(CMD_DO_SET_MODE, lambda: self._offboard.start())

    async def set_mode(self, name: str, timeout_s: float = 3.0) -> None:
        """The modes MAVSDK can reach: GUIDED (armed only), LAND, RTL, LOITER."""
        if name == "GUIDED":
            if self.state is None or not self.state.armed:
                raise CommandRefused(CMD_DO_SET_MODE, 3, "MAVSDK enters GUIDED with takeoff when disarmed")
            await self.hold()
        elif name == "LAND":
            await self.land()
        elif name == "RTL":
            await self.rtl()
        elif name == "LOITER":
            await self._call(CMD_DO_SET_MODE, lambda: self._action.hold())
        else:
            raise CommandRefused(CMD_DO_SET_MODE, 3, f"mode {name} is not reachable through MAVSDK")
        if self.is_ardupilot:
            try:
                await self._wait_state(lambda s: s.mode == name, timeout_s, f"mode {name}")
            except TimeoutError:
                raise CommandRefused(CMD_DO_SET_MODE, 4, f"mode still {self.state.mode} after asking {name}") from None

    async def land(self) -> None:
        await self._call(CMD_LAND, lambda: self._action.land())

    async def rtl(self) -> None:
        await self._call(CMD_DO_SET_MODE, lambda: self._action.return_to_launch())

    # ---------------------------------------------------------------- camera
    def _on_camera_list(self, cl) -> bool:
        self._camera_ids = [c.component_id for c in cl.cameras]
        log.info("MAVSDK cameras: %s", self._camera_ids)
        return False

    def _put_photo(self, ev: PhotoCaptured) -> None:
        key = (ev.index, ev.t_utc_ns)
        if key in self._photo_seen:  # the camera plugin and mavlink_direct both saw it
            return
        self._photo_seen = (self._photo_seen + [key])[-64:]
        try:
            self._photo_q.put_nowait(ev)
        except asyncio.QueueFull:
            log.error("photo event queue full; capture %d report dropped", ev.index)

    def _on_capture_info(self, ci) -> bool:
        p, q = ci.position, ci.attitude_quaternion
        self._put_photo(PhotoCaptured(index=ci.index, t_utc_ns=int(ci.time_utc_us) * 1000,
                                      lat_deg=p.latitude_deg, lon_deg=p.longitude_deg,
                                      alt_m=p.absolute_altitude_m, rel_alt_m=p.relative_altitude_m,
                                      quat_wxyz=(q.w, q.x, q.y, q.z), file_url=ci.file_url,
                                      ok=bool(ci.is_success)))
        return False

    def _on_image_captured(self, msg) -> bool:
        f = json.loads(msg.fields_json)
        url = f.get("file_url", "")
        if isinstance(url, list):
            url = bytes(int(c) for c in url).split(b"\x00")[0].decode("utf-8", "replace")
        self._put_photo(PhotoCaptured(index=int(f["image_index"]), t_utc_ns=int(f["time_utc"]) * 1000,
                                      lat_deg=f["lat"] / 1e7, lon_deg=f["lon"] / 1e7, alt_m=f["alt"] / 1e3,
                                      rel_alt_m=f["relative_alt"] / 1e3, quat_wxyz=tuple(f["q"]),
                                      file_url=str(url).rstrip("\x00"), ok=int(f["capture_result"]) == 1))
        return False

    async def trigger_camera(self, index: int) -> None:
        """camera.take_photo when MAVSDK found a camera component; else MAV_CMD_IMAGE_START_CAPTURE
        to the autopilot through mavlink_direct (our SITL's camera answers as the autopilot)."""
        if self._camera_ids:
            await self._call(CMD_IMAGE_START_CAPTURE, lambda: self._camera.take_photo(self._camera_ids[0]))
            return
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        fields = {"target_system": self._sysid(), "target_component": 1, "command": CMD_IMAGE_START_CAPTURE,
                  "confirmation": 0, "param1": 0, "param2": 0, "param3": 1, "param4": int(index),
                  "param5": 0, "param6": 0, "param7": 0}
        cmd = MavlinkMessage("COMMAND_LONG", self.system_id, self.component_id, self._sysid(), 1,
                             json.dumps(fields))
        ack = await self._call(CMD_IMAGE_START_CAPTURE, lambda: self._direct.send_command(cmd))
        result = int(json.loads(ack.fields_json).get("result", 4)) if ack is not None and ack.fields_json else 4
        if result != 0:
            raise CommandRefused(CMD_IMAGE_START_CAPTURE, result,
                                 "no MAVLink camera component; sent to the autopilot via mavlink_direct")

    # ----------------------------------------------------------------- param
    async def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> float:
        """Set a parameter (float, or int when the vehicle says it is an integer).

        MAVSDK waits for the PARAM_VALUE echo and retries; a name the vehicle does not
        have is never echoed (ArduPilot ignores it), which ends as :class:`CommandTimeout`."""
        try:
            await self._call(f"PARAM_SET {name}", lambda: self._param.set_param_float(name, float(value)))
        except CommandRefused as exc:
            if getattr(exc, "mavsdk_result", "") != "WRONG_TYPE":
                raise
            await self._call(f"PARAM_SET {name}", lambda: self._param.set_param_int(name, int(value)))
        return float(value)

    # ----------------------------------------------------------------- close
    async def close(self) -> None:
        self._closing = True
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()
        if self._inflight:  # MAVSDK times its commands out itself, within seconds
            _, stuck = await asyncio.wait(set(self._inflight), timeout=30.0)
            if stuck:
                log.error("closing MAVSDK with %d requests still blocked", len(stuck))
        if self._mavsdk is not None:
            mv, self._mavsdk = self._mavsdk, None
            # destroy() joins MAVSDK's threads: not on the loop
            await asyncio.get_running_loop().run_in_executor(None, mv.destroy)
        self._system = None
        self._set_link(LinkState.CLOSED)
