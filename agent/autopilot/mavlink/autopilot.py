"""pymavlink backend for ArduPilot (ArduCopter) in GUIDED mode; the default.

What it does, following ArduPilot's documented GUIDED behaviour and what
was measured on ArduCopter SITL (shared/reference/ardupilot-guided-notes.md):

* It sends HEARTBEAT at 1 Hz as MAV_TYPE_ONBOARD_CONTROLLER (system id 255
  by default, so that ArduPilot's GCS failsafe watches the agent); the link
  (:mod:`.link`) reconnects under a supervision policy and may sign.
* ArduPilot streams only HEARTBEAT and SYS_STATUS by default, so on every
  (re)connection it asks for its messages with MAV_CMD_SET_MESSAGE_INTERVAL
  and asks again while position telemetry does not start, adding
  REQUEST_DATA_STREAM from the second request on, for firmware without
  SET_MESSAGE_INTERVAL (:mod:`.telemetry` decodes it). Not on the first:
  its ALL group streams every message of every group, most of them unused.
* Every COMMAND_LONG is matched to its COMMAND_ACK (:mod:`.commands`).
* Arming is refused for tens of seconds after boot ("PreArm: Need Position
  Estimate"): :meth:`arm` waits for a position estimate, sets GUIDED (the RC
  mode channel may switch it back after boot, so the mode is confirmed from
  a fresh HEARTBEAT) and retries until accepted or the time limit, then
  surfaces the last PreArm text.
* NAV_TAKEOFF must follow arming within DISARM_DELAY (~10 s): takeoff is
  sent straight after arming by the agent. Its altitude is above home.
* Targets go out as SET_POSITION_TARGET_GLOBAL_INT with the altitude above
  home (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT). A position target persists in
  GUIDED; a velocity-only one times out after GUID_TIMEOUT (3 s), so the
  agent streams targets at 10-20 Hz.

The socket is read with asyncio streams (non-blocking) and parsed by
pymavlink's MAVLink parser; nothing here blocks the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from skynet.ardupilot import CopterMode, MavResult
from skynet.supervision import GaveUp, Policy, Supervisor, backoff, supervise

from ... import cpu
from ..base import AutopilotKind, BackendBase, CommandRefused, LinkState, NotConnected
from .commands import MS_PER_S, Exchanges, position_target
from .link import MavlinkLink, enable_signing
from .telemetry import DEFAULT_RATES_HZ, TelemetryDecoder, cstr, photo_captured

log = logging.getLogger(__name__)

#: Whom commands address until the vehicle's HEARTBEAT names its system and component
#: (system 1, MAV_COMP_ID_AUTOPILOT1: ArduPilot's defaults).
DEFAULT_TARGET_SYSTEM = 1
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1
#: Streams are asked for again if no GLOBAL_POSITION_INT came this long after asking (s) ...
STREAM_CHECK_S = 2.0
#: ... up to this many requests per connection.
STREAM_REQUESTS = 20
#: REQUEST_DATA_STREAM(ALL) rate (Hz) for firmware without SET_MESSAGE_INTERVAL, and its start flag.
LEGACY_STREAM_RATE_HZ = 10
START_STREAM = 1
US_PER_S = 1e6
#: Time to see the armed flag in a HEARTBEAT after ARM was accepted (s).
ARM_CONFIRM_S = 3.0
#: Mode changes remembered for the agent (commanded or external).
MODE_EVENTS_LEN = 64


def stream_policy() -> Policy:
    """Ask for the streams again at once, STREAM_REQUESTS times in all per connection."""
    return backoff(first_s=0.0, factor=1.0, max_s=0.0, max_attempts=STREAM_REQUESTS - 1)


class MavlinkAutopilot(BackendBase):
    """An ArduCopter reached over MAVLink 2 (see module docstring).

    ``reconnect`` is the link's policy (default: back off to 5 s, never give
    up); ``signing_key`` (32 bytes) signs every packet and rejects unsigned ones;
    ``peer`` ("HOST:PORT") pins the vehicle's address on a ``udpin:`` link (see .link)."""

    def __init__(self, *, source_system: int = 255, source_component: int = 191,
                 target_system: int | None = None, rates_hz: dict[int, float] | None = None,
                 ack_timeout_s: float = 1.0, retries: int = 3, reconnect: Policy | None = None,
                 signing_key: bytes | None = None, peer: str | None = None) -> None:
        super().__init__()
        self._mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._mav.robust_parsing = True
        if signing_key is not None:
            enable_signing(self._mav, signing_key)
        self.target_system = target_system
        self.target_component = AUTOPILOT_COMPONENT
        self.rates_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self.stream_policy = stream_policy()
        self.mode_events: asyncio.Queue[tuple[str, str]] = asyncio.Queue(maxsize=MODE_EVENTS_LEN)
        self.stats = {"rx": 0, "tx": 0, "bad": 0, "reconnects": 0, "foreign": 0}
        self._link = MavlinkLink(self._mav, on_data=self._feed, on_state=self._link_changed,
                                 reconnect=reconnect, stats=self.stats, peer=peer, on_datagram=self._feed_datagram)
        self._exchanges = Exchanges(self._mav, self._send, self._target, self._last_text,
                                    ack_timeout_s=ack_timeout_s, retries=retries)
        self._decoder = TelemetryDecoder()
        self._streams: Supervisor | None = None
        self._streams_task: asyncio.Task | None = None
        self._hb_event = asyncio.Event()  # set on every autopilot HEARTBEAT and link state change
        self._commanded_mode: int | None = None
        self._t0 = time.monotonic()

    # ------------------------------------------------------------------ link
    @property
    def link_state(self) -> LinkState:
        return self._link.state

    def problems(self) -> list[str]:
        lines = [self._link.problem(), self._streams.describe() if self._streams is not None else ""]
        return [line for line in lines if line]

    async def connect(self, url: str, timeout_s: float = 10.0) -> None:
        self._link.start(url)
        try:
            await asyncio.wait_for(self._wait_heartbeat(), timeout_s)
        except TimeoutError:
            sig = self._mav.signing
            why = ""
            if sig.secret_key is not None and sig.reject_count:
                why = (f" ({sig.reject_count} packets failed the MAVLink signature check: wrong key, or the "
                       f"autopilot does not sign)")
            raise NotConnected(f"no autopilot heartbeat on {url} within {timeout_s:.0f} s{why}") from None

    async def _wait_heartbeat(self) -> None:
        while self.state is None or self.link_state is not LinkState.CONNECTED:
            if self.link_state is LinkState.GAVE_UP:
                raise NotConnected(self._link.problem())
            self._hb_event.clear()
            await self._hb_event.wait()

    def _link_changed(self, state: LinkState) -> None:
        if self._streams_task is not None:
            self._streams_task.cancel()
            self._streams_task = None
        if state is LinkState.CONNECTED:
            self._streams_task = asyncio.create_task(self._request_streams_until_flowing(), name="mavlink-streams")
        self._hb_event.set()

    def _send(self, msg) -> None:
        self._link.send(msg)

    def _target(self) -> tuple[int, int]:
        return (self.target_system or DEFAULT_TARGET_SYSTEM, self.target_component)

    async def _request_streams_until_flowing(self) -> None:
        """Ask for the streams now, and again while position telemetry is silent."""
        asked = 0

        async def ask() -> None:
            nonlocal asked
            self._decoder.have_gpos = False
            await self._wait_target_known()
            self._request_streams(legacy=asked > 0)
            asked += 1
            await asyncio.sleep(STREAM_CHECK_S)
            if not self._decoder.have_gpos:
                raise TimeoutError(f"no GLOBAL_POSITION_INT within {STREAM_CHECK_S:.0f} s of asking")

        self._streams = Supervisor(f"telemetry streams on {self._link.url}", self.stream_policy)
        with contextlib.suppress(GaveUp):  # logged at ERROR; problems() reports it
            await supervise(self._streams, ask, retry_on=(TimeoutError,), log=log)

    async def _wait_target_known(self) -> None:
        while self.target_system is None:
            self._hb_event.clear()
            await self._hb_event.wait()

    def _request_streams(self, legacy: bool = False) -> None:
        """Ask for :attr:`rates_hz` by MAV_CMD_SET_MESSAGE_INTERVAL; ``legacy``: first the
        REQUEST_DATA_STREAM(ALL) of firmware without it (the intervals then override its rates)."""
        ts, tc = self.target_system, self.target_component
        with contextlib.suppress(NotConnected):
            if legacy:
                self._send(self._mav.request_data_stream_encode(ts, tc, mavlink.MAV_DATA_STREAM_ALL,
                                                                LEGACY_STREAM_RATE_HZ, START_STREAM))
            for msg_id, hz in self.rates_hz.items():
                self._send(self._mav.command_long_encode(ts, tc, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                         msg_id, US_PER_S / hz, 0, 0, 0, 0, 0))

    # --------------------------------------------------------------- receive
    def _feed_datagram(self, data: bytes) -> bool:
        """One UDP datagram, parsed on its own: a partial packet left by the one
        before (junk from anyone) must not swallow the start of this one."""
        self._mav.buf, self._mav.buf_index = bytearray(), 0
        self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        return self._feed(data)

    def _feed(self, data: bytes) -> bool:
        """Parse and route ``data``; whether it held an authentic packet of the vehicle
        (parsed, so signed correctly when signing is on, and from its system id)."""
        t0 = cpu.now_ns()
        try:
            return self._route(data)
        finally:
            cpu.SECTIONS.add("mavlink", t0)

    def _route(self, data: bytes) -> bool:
        try:
            msgs = self._mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.stats["bad"] += 1
            return False
        changed = authentic = False
        for msg in msgs:
            self.stats["rx"] += 1
            # until the system is known, the first vehicle HEARTBEAT names it (in _heartbeat)
            authentic |= msg.get_type() != "BAD_DATA" and (
                msg.get_srcSystem() == self.target_system
                or (self.target_system is None and self._is_vehicle_heartbeat(msg)))
            try:
                changed |= self._handle(msg)
            except Exception:  # a malformed field must not kill the link
                self.stats["bad"] += 1
                log.exception("bad %s from autopilot", msg.get_type())
        if changed:
            self.state = self._decoder.snapshot()
            self._tele.publish(self.state)
        return authentic

    def _handle(self, msg) -> bool:
        """Route one message; True when a new VehicleState should be published."""
        t = msg.get_type()
        if t == "BAD_DATA":
            self.stats["bad"] += 1
            return False
        if t == "HEARTBEAT":
            return self._heartbeat(msg)
        if self.target_system is not None and msg.get_srcSystem() != self.target_system:
            return False
        if t == "COMMAND_ACK":
            self._exchanges.on_command_ack(msg)
        elif t == "PARAM_VALUE":
            self._exchanges.on_param_value(msg)
        elif t == "STATUSTEXT":
            text = cstr(msg.text)
            self._remember_text(text)
            self._decoder.text(text)
        elif t == "CAMERA_IMAGE_CAPTURED":
            self._put_photo(photo_captured(msg))
        else:
            return self._decoder.decode(msg)
        return False

    @staticmethod
    def _is_vehicle_heartbeat(msg) -> bool:
        """A HEARTBEAT of an autopilot (not of a GCS or another companion)."""
        return msg.get_type() == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and \
            msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)

    def _heartbeat(self, msg) -> bool:
        """The vehicle's HEARTBEAT (not a GCS's or another companion's): its ids, mode and armed flag."""
        if not self._is_vehicle_heartbeat(msg):
            return False
        src = msg.get_srcSystem()
        if self.target_system is None:
            self.target_system = src
        if src != self.target_system:
            return False
        self.target_component = msg.get_srcComponent()
        kind = AutopilotKind.of_heartbeat(msg.autopilot)
        if kind is not self.autopilot_kind:
            log.info("autopilot is %s (HEARTBEAT.autopilot %d)", kind.value, msg.autopilot)
            self.autopilot_kind = kind
        old = self._decoder.fields["custom_mode"]
        self._decoder.heartbeat(msg)
        if old != msg.custom_mode and old != -1:
            mode = self._decoder.fields["mode"]
            ev = "commanded" if msg.custom_mode == self._commanded_mode else "external"
            with contextlib.suppress(asyncio.QueueFull):
                self.mode_events.put_nowait((mode, ev))
            if ev == "external":
                log.warning("mode changed to %s without our command", mode)
        self._hb_event.set()
        return True

    def _next_update(self):
        self._hb_event.clear()
        return self._hb_event.wait()

    # -------------------------------------------------------------- commands
    async def command(self, cmd: int, *params: float, timeout_s: float | None = None,
                      retries: int | None = None, target_component: int | None = None) -> None:
        """COMMAND_LONG matched to its COMMAND_ACK; raise on refusal or silence."""
        await self._exchanges.command(cmd, *params, timeout_s=timeout_s, retries=retries,
                                      target_component=target_component)

    def _last_text(self) -> str:
        return self.texts[-1] if self.texts else ""

    async def set_mode(self, name: str, timeout_s: float = 3.0) -> None:
        """Set an ArduCopter mode and confirm it from a fresh HEARTBEAT."""
        num = CopterMode[name]
        self._commanded_mode = num
        await self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, num)
        try:
            await self._wait_state(lambda s: s.custom_mode == num, timeout_s, f"mode {name}")
        except TimeoutError:
            raise CommandRefused(mavlink.MAV_CMD_DO_SET_MODE, MavResult.FAILED,
                                 f"mode still {self.state.mode if self.state else '?'} after asking {name}") from None

    async def arm(self, timeout_s: float = 60.0) -> None:
        if self.autopilot_kind is AutopilotKind.PX4:
            # PX4 has no GUIDED: its OFFBOARD rules are flown by the mavsdk backend
            raise CommandRefused(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, MavResult.UNSUPPORTED,
                                 "the pymavlink backend flies ArduPilot GUIDED; for PX4 use backend 'mavsdk'")

        async def attempt() -> None:
            st = await self.wait_ready(max(0.1, deadline - time.monotonic()))
            if st.custom_mode != CopterMode.GUIDED:
                await self.set_mode("GUIDED")
            if not self.state.armed:
                await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                await self._wait_state(lambda s: s.armed, ARM_CONFIRM_S, "armed")
            st = self.state
            if st.custom_mode != CopterMode.GUIDED or not st.armed:
                raise CommandRefused(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, MavResult.TEMPORARILY_REJECTED,
                                     f"mode {st.mode}, armed {st.armed} after arming in GUIDED")

        deadline = time.monotonic() + timeout_s
        await self._arm_retrying(timeout_s, attempt, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)

    async def _nav_takeoff(self, alt_rel_m: float) -> None:
        # param1 pitch 0, param4 yaw NaN (keep heading), lat/lon NaN (here), param7 altitude above home
        await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_rel_m)

    async def takeoff(self, alt_rel_m: float) -> None:
        try:
            await self._nav_takeoff(alt_rel_m)
        except CommandRefused:
            # The RC mode channel may have switched the vehicle out of GUIDED under us.
            if self.state is not None and self.state.custom_mode != CopterMode.GUIDED and self.state.armed:
                await self.set_mode("GUIDED")
                await self._nav_takeoff(alt_rel_m)
            else:
                raise

    async def set_target(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                         vel_ned_mps: tuple[float, float, float] | None = None,
                         yaw_rad: float | None = None) -> None:
        time_boot_ms = int((time.monotonic() - self._t0) * MS_PER_S)
        self._send(position_target(self._mav, time_boot_ms, self._target(), lat_deg, lon_deg, alt_rel_m,
                                   vel_ned_mps, yaw_rad))

    async def hold(self) -> None:
        """Hold here: a position target at the current position (stays in GUIDED,
        so resuming is one more target; a position target persists)."""
        st = self.state
        if st is None:
            raise NotConnected("no telemetry yet")
        if st.custom_mode != CopterMode.GUIDED:
            await self.set_mode("GUIDED")
        await self.set_target(st.lat_deg, st.lon_deg, st.alt_rel_m, (0.0, 0.0, 0.0))

    async def land(self) -> None:
        self._commanded_mode = CopterMode.LAND
        try:
            # param4 yaw NaN (keep heading), lat/lon 0 (here)
            await self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, 0, 0, 0)
        except CommandRefused:
            await self.set_mode("LAND")

    async def rtl(self) -> None:
        self._commanded_mode = CopterMode.RTL
        try:
            await self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        except CommandRefused:
            await self.set_mode("RTL")

    async def trigger_camera(self, index: int) -> None:
        # param1 every camera, param2 interval 0, param3 one image, param4 our sequence number
        await self.command(mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, index)

    async def set_param(self, name: str, value: float, timeout_s: float = 2.0) -> float:
        """PARAM_SET and wait for the PARAM_VALUE echo; returns the value set."""
        return await self._exchanges.set_param(name, value, timeout_s)

    async def close(self) -> None:
        await self._link.close()
