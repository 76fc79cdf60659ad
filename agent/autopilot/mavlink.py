"""pymavlink backend for ArduPilot (ArduCopter) in GUIDED mode; the default.

What it does, following ArduPilot's documented GUIDED behaviour and what
was measured on ArduCopter SITL (shared/reference/ardupilot-guided-notes.md):

* It sends HEARTBEAT at 1 Hz as MAV_TYPE_ONBOARD_CONTROLLER (system id 255
  by default, so that ArduPilot's GCS failsafe watches the agent).
* ArduPilot streams only HEARTBEAT and SYS_STATUS by default, so on every
  (re)connection it asks for its messages with MAV_CMD_SET_MESSAGE_INTERVAL
  (and REQUEST_DATA_STREAM for older firmware), and asks again if position
  telemetry does not start.
* Every COMMAND_LONG is matched to its COMMAND_ACK by command id, with a time
  limit and retries (the confirmation field counts retries). A refusal
  raises :class:`CommandRefused` with the MAV_RESULT and the last STATUSTEXT.
* Arming is refused for tens of seconds after boot ("PreArm: Need Position
  Estimate"): :meth:`arm` waits for a position estimate, sets GUIDED (the RC
  mode channel may switch it back after boot, so the mode is confirmed from
  a fresh HEARTBEAT) and retries until accepted or the time limit, then
  surfaces the last PreArm text.
* NAV_TAKEOFF must follow arming within DISARM_DELAY (~10 s): takeoff is
  sent straight after arming by the agent.
* Targets go out as SET_POSITION_TARGET_GLOBAL_INT in
  MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: each vehicle's LOCAL_NED has its own EKF
  origin, so local targets cannot be shared between vehicles. A
  position target persists in GUIDED; a velocity-only one times out after
  GUID_TIMEOUT (3 s), so the agent streams targets at 10-20 Hz.
* The link is a small state machine (:class:`LinkState`) with one
  supervisor task that reconnects with exponential backoff.
* MAVLink 2 signing (``signing_key``, docs/signing.md): every packet out is
  signed; a packet in is dropped unless correctly signed and fresh (the
  vehicle's telemetry, once ArduPilot signs, is signed too). pymavlink's own
  check records a stream's timestamp *before* it verifies the signature, so
  one forged packet with a future timestamp would make every genuine one
  after it look replayed; :func:`check_signature` verifies first, as the C
  library's mavlink_signature_check does.

The socket is read with asyncio streams (non-blocking) and parsed by
pymavlink's MAVLink parser; nothing here blocks the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
import types

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from skynet.ardupilot import CopterMode, check_signed, mode_name, packet_timestamp, signing_timestamp_now

from .base import (BackendBase, CommandRefused, CommandTimeout, LatestFanout, LinkState, NotConnected, PhotoCaptured,
                   VehicleState)

log = logging.getLogger(__name__)


#: Messages and rates (Hz) requested on every connection.
DEFAULT_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 2.0,
}

_POS_HORIZ_ABS = mavlink.EKF_POS_HORIZ_ABS
_CONST_POS = mavlink.EKF_CONST_POS_MODE
_IGNORE_VEL = 0x38
_IGNORE_ACC = 0x1C0
_IGNORE_YAW = 0x400
_IGNORE_YAW_RATE = 0x800


@dataclasses.dataclass(frozen=True, slots=True)
class ReconnectPolicy:
    """Exponential backoff between reconnection attempts (s)."""

    first_s: float = 0.25
    factor: float = 2.0
    max_s: float = 5.0

    def delays(self):
        d = self.first_s
        while True:
            yield d
            d = min(d * self.factor, self.max_s)


def parse_url(url: str) -> tuple[str, str, int]:
    """``tcp:HOST:PORT`` or ``udpin:HOST:PORT`` -> (scheme, host, port)."""
    try:
        scheme, host, port = url.split(":")
        if scheme not in ("tcp", "udpin"):
            raise ValueError
        return scheme, host, int(port)
    except ValueError:
        raise ValueError(f"autopilot url {url!r}: expected tcp:HOST:PORT or udpin:HOST:PORT") from None


def check_signature(mav, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """pymavlink's ``MAVLink.check_signature`` replaced by the C library's check
    (skynet.ardupilot.check_signed: signature first, then the stream's
    timestamp), keeping pymavlink's signing state on ``mav.signing``."""
    sig = mav.signing
    buf = bytes(msgbuf)
    if check_signed(sig.secret_key, buf, src_system, src_component, sig.stream_timestamps,
                    sig.timestamp, max_streams=None) is not None:
        return False
    sig.timestamp = max(sig.timestamp, packet_timestamp(buf))
    return True


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, on_data, on_lost):
        self.on_data, self.on_lost = on_data, on_lost
        self.peer = None
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.peer = addr
        self.on_data(data)

    def connection_lost(self, exc):
        self.on_lost()


class MavlinkAutopilot(BackendBase):
    """An ArduCopter reached over MAVLink 2 (see module docstring)."""

    def __init__(self, *, source_system: int = 255, source_component: int = 191,
                 target_system: int | None = None, rates_hz: dict[int, float] | None = None,
                 ack_timeout_s: float = 1.0, retries: int = 3,
                 reconnect: ReconnectPolicy = ReconnectPolicy(),
                 signing_key: bytes | None = None) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._mav.robust_parsing = True
        if signing_key is not None:
            self._setup_signing(signing_key)
        self.target_system = target_system
        self.target_component = 1
        self.rates_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self.reconnect = reconnect
        self.link_state = LinkState.DISCONNECTED
        self.state: VehicleState | None = None
        self.texts: list[str] = []  # recent STATUSTEXTs, newest last
        self.mode_events: asyncio.Queue[tuple[str, str]] = asyncio.Queue(maxsize=64)
        self.stats = {"rx": 0, "tx": 0, "bad": 0, "reconnects": 0}
        self._url = ""
        self._writer = None
        self._udp: _UdpProtocol | None = None
        self._supervisor: asyncio.Task | None = None
        self._tasks: list[asyncio.Task] = []
        self._acks: dict[int, asyncio.Future] = {}
        self._cmd_locks: dict[int, asyncio.Lock] = {}
        self._params: dict[str, asyncio.Future] = {}
        self._hb_event = asyncio.Event()  # set on every autopilot HEARTBEAT
        self._connected = asyncio.Event()
        self._state_cond = asyncio.Condition()
        self._photo_q: asyncio.Queue[PhotoCaptured] = asyncio.Queue(maxsize=1024)
        self._tele: LatestFanout[VehicleState] = LatestFanout()
        self._commanded_mode: int | None = None
        self._t0 = time.monotonic()
        self._fields = dict(lat_deg=math.nan, lon_deg=math.nan, alt_m=math.nan, rel_alt_m=math.nan,
                            vel_ned_mps=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0), mode="UNKNOWN",
                            custom_mode=-1, armed=False, battery_pct=-1.0, battery_v=0.0,
                            position_ok=False, home=None, last_text="")
        self._have_gpos = False
        self._pos_t_mono_ns = 0
        self._ekf_ok = False
        self._origin_ok = False
        self._text_gps = False
        self._closing = False

    # ------------------------------------------------------------------ link
    def _setup_signing(self, key: bytes) -> None:
        if len(key) != 32:
            raise ValueError("MAVLink signing key must be 32 bytes")
        ts = signing_timestamp_now()
        self._mav.check_signature = types.MethodType(check_signature, self._mav)
        self._mav.signing.secret_key = key
        # reject every unsigned packet, but count it (pymavlink only counts with a callback)
        self._mav.signing.allow_unsigned_callback = lambda _mav, _msgid: False
        self._mav.signing.link_id = 0
        self._mav.signing.timestamp = ts
        self._mav.signing.sign_outgoing = True

    async def connect(self, url: str, timeout_s: float = 10.0) -> None:
        self._url = url
        parse_url(url)
        if self._supervisor is None:
            self._supervisor = asyncio.create_task(self._supervise(), name="mavlink-supervisor")
            self._tasks.append(asyncio.create_task(self._heartbeat_loop(), name="mavlink-heartbeat"))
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
            self._hb_event.clear()
            await self._hb_event.wait()

    def _set_link(self, new: LinkState) -> None:
        if new is not self.link_state:
            log.info("autopilot link %s -> %s", self.link_state.value, new.value)
            self.link_state = new
            if new is LinkState.CONNECTED:
                self._connected.set()
            else:
                self._connected.clear()

    async def _supervise(self) -> None:
        delays = self.reconnect.delays()
        scheme, host, port = parse_url(self._url)
        while not self._closing:
            self._set_link(LinkState.CONNECTING)
            lost = asyncio.Event()
            try:
                if scheme == "tcp":
                    reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), 5.0)
                    self._writer = writer
                else:
                    loop = asyncio.get_running_loop()
                    transport, proto = await loop.create_datagram_endpoint(
                        lambda: _UdpProtocol(self._feed, lost.set), local_addr=(host, port))
                    self._udp = proto
            except (OSError, TimeoutError) as exc:
                self._set_link(LinkState.DISCONNECTED)
                delay = next(delays)
                log.debug("autopilot connect %s failed (%s); retry in %.2f s", self._url, exc, delay)
                await asyncio.sleep(delay)
                continue
            self._set_link(LinkState.CONNECTED)
            delays = self.reconnect.delays()
            streams = asyncio.create_task(self._request_streams_until_flowing())
            try:
                if scheme == "tcp":
                    while True:
                        data = await reader.read(65536)
                        if not data:
                            break
                        self._feed(data)
                else:
                    await lost.wait()
            except (OSError, asyncio.IncompleteReadError):
                pass
            finally:
                streams.cancel()
                if self._writer is not None:
                    self._writer.close()
                    self._writer = None
                if self._udp is not None and self._udp.transport is not None:
                    self._udp.transport.close()
                    self._udp = None
            if self._closing:
                break
            self.stats["reconnects"] += 1
            self._set_link(LinkState.DISCONNECTED)
            log.warning("autopilot link %s lost; reconnecting", self._url)
            await asyncio.sleep(next(delays))
        self._set_link(LinkState.CLOSED)

    def _send(self, msg) -> None:
        if self.link_state is not LinkState.CONNECTED:
            raise NotConnected(f"autopilot link {self._url} is {self.link_state.value}")
        data = msg.pack(self._mav)
        self.stats["tx"] += 1
        if self._writer is not None:
            self._writer.write(data)
        elif self._udp is not None and self._udp.peer is not None:
            self._udp.transport.sendto(data, self._udp.peer)

    async def _heartbeat_loop(self) -> None:
        while True:
            with contextlib.suppress(NotConnected):
                self._send(self._mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                      mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                      mavlink.MAV_STATE_ACTIVE))
            await asyncio.sleep(1.0)

    async def _request_streams_until_flowing(self) -> None:
        """Ask for the streams now, and again while position telemetry is silent."""
        await self._connected.wait()
        for _ in range(20):
            self._have_gpos = False
            await self._wait_target_known()
            self._request_streams()
            await asyncio.sleep(2.0)
            if self._have_gpos:
                return

    async def _wait_target_known(self) -> None:
        while self.target_system is None:
            self._hb_event.clear()
            await self._hb_event.wait()

    def _request_streams(self) -> None:
        ts, tc = self.target_system, self.target_component
        with contextlib.suppress(NotConnected):
            # the old group request first (older firmware), then the per-message
            # intervals, which then override its rates
            self._send(self._mav.request_data_stream_encode(ts, tc, mavlink.MAV_DATA_STREAM_ALL, 10, 1))
            for msg_id, hz in self.rates_hz.items():
                self._send(self._mav.command_long_encode(ts, tc, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                         msg_id, 1e6 / hz, 0, 0, 0, 0, 0))

    # --------------------------------------------------------------- receive
    def _feed(self, data: bytes) -> None:
        try:
            msgs = self._mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.stats["bad"] += 1
            return
        changed = False
        for msg in msgs:
            self.stats["rx"] += 1
            try:
                changed |= self._handle(msg)
            except Exception:  # a malformed field must not kill the link
                self.stats["bad"] += 1
                log.exception("bad %s from autopilot", msg.get_type())
        if changed:
            self._publish_state()

    def _handle(self, msg) -> bool:
        t = msg.get_type()
        if t == "BAD_DATA":
            self.stats["bad"] += 1
            return False
        src = msg.get_srcSystem()
        if t == "HEARTBEAT":
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type in (
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                return False
            if self.target_system is None:
                self.target_system = src
            if src != self.target_system:
                return False
            self.target_component = msg.get_srcComponent()
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = mode_name(msg.custom_mode)
            old = self._fields["custom_mode"]
            if old != msg.custom_mode and old != -1:
                ev = "commanded" if msg.custom_mode == self._commanded_mode else "external"
                with contextlib.suppress(asyncio.QueueFull):
                    self.mode_events.put_nowait((mode, ev))
                if ev == "external":
                    log.warning("mode changed to %s without our command", mode)
            self._fields.update(armed=armed, mode=mode, custom_mode=msg.custom_mode)
            self._hb_event.set()
            return True
        if self.target_system is not None and src != self.target_system:
            return False
        if t == "COMMAND_ACK":
            fut = self._acks.get(msg.command)
            if fut is not None and not fut.done():
                if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    return False
                fut.set_result(msg.result)
            return False
        if t == "GLOBAL_POSITION_INT":
            self._have_gpos = True
            self._pos_t_mono_ns = time.monotonic_ns()
            self._fields.update(lat_deg=msg.lat / 1e7, lon_deg=msg.lon / 1e7, alt_m=msg.alt / 1e3,
                                rel_alt_m=msg.relative_alt / 1e3,
                                vel_ned_mps=(msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0))
        elif t == "ATTITUDE":
            self._fields["att_rpy_rad"] = (msg.roll, msg.pitch, msg.yaw)
            return False  # published with the next position
        elif t == "SYS_STATUS":
            self._fields.update(battery_pct=float(msg.battery_remaining),
                                battery_v=max(msg.voltage_battery, 0) / 1000.0)
            return False
        elif t == "EKF_STATUS_REPORT":
            self._ekf_ok = bool(msg.flags & _POS_HORIZ_ABS) and not (msg.flags & _CONST_POS)
        elif t == "GPS_GLOBAL_ORIGIN":
            self._origin_ok = True
        elif t == "HOME_POSITION":
            self._fields["home"] = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
        elif t == "STATUSTEXT":
            text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else str(msg.text)
            self.texts = (self.texts + [text])[-20:]
            self._fields["last_text"] = text
            if "using GPS" in text:
                self._text_gps = True
            log.info("autopilot: %s", text)
        elif t == "CAMERA_IMAGE_CAPTURED":
            ev = PhotoCaptured(index=msg.image_index, t_utc_ns=int(msg.time_utc) * 1000,
                               lat_deg=msg.lat / 1e7, lon_deg=msg.lon / 1e7, alt_m=msg.alt / 1e3,
                               rel_alt_m=msg.relative_alt / 1e3, quat_wxyz=tuple(msg.q),
                               file_url=_cstr(msg.file_url), ok=msg.capture_result == 1)
            try:
                self._photo_q.put_nowait(ev)
            except asyncio.QueueFull:
                log.error("photo event queue full; capture %d report dropped", ev.index)
            return False
        elif t == "PARAM_VALUE":
            name = _cstr(msg.param_id)
            fut = self._params.get(name)
            if fut is not None and not fut.done():
                fut.set_result(msg.param_value)
            return False
        else:
            return False
        pos_ok = self._have_gpos and (self._ekf_ok or self._origin_ok or self._text_gps)
        self._fields["position_ok"] = pos_ok
        return t == "GLOBAL_POSITION_INT" or t == "EKF_STATUS_REPORT"

    def _publish_state(self) -> None:
        self.state = VehicleState(t_mono_ns=self._pos_t_mono_ns or time.monotonic_ns(), **self._fields)
        self._tele.publish(self.state)

    def _next_update(self):
        self._hb_event.clear()
        return self._hb_event.wait()

    # -------------------------------------------------------------- commands
    async def command(self, cmd: int, *params: float, timeout_s: float | None = None,
                      retries: int | None = None, target_component: int | None = None) -> None:
        """COMMAND_LONG matched to its COMMAND_ACK; raise on refusal or silence."""
        p = list(params) + [0.0] * (7 - len(params))
        timeout_s = self.ack_timeout_s if timeout_s is None else timeout_s
        retries = self.retries if retries is None else retries
        lock = self._cmd_locks.setdefault(cmd, asyncio.Lock())
        async with lock:
            for attempt in range(retries + 1):
                fut = asyncio.get_running_loop().create_future()
                self._acks[cmd] = fut
                tc = self.target_component if target_component is None else target_component
                self._send(self._mav.command_long_encode(self.target_system or 1, tc, cmd, attempt, *p))
                try:
                    result = await asyncio.wait_for(fut, timeout_s)
                except TimeoutError:
                    continue
                finally:
                    self._acks.pop(cmd, None)
                if result == mavlink.MAV_RESULT_ACCEPTED:
                    return
                raise CommandRefused(cmd, result, self._prearm_text())
            raise CommandTimeout(cmd, timeout_s * (retries + 1))

    def _prearm_text(self) -> str:
        for text in reversed(self.texts[-5:]):
            return text
        return ""

    async def set_mode(self, name: str, timeout_s: float = 3.0) -> None:
        """Set an ArduCopter mode and confirm it from a fresh HEARTBEAT."""
        num = CopterMode[name]
        self._commanded_mode = num
        await self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, num)
        try:
            await self._wait_state(lambda s: s.custom_mode == num, timeout_s, f"mode {name}")
        except TimeoutError:
            raise CommandRefused(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_FAILED,
                                 f"mode still {self.state.mode if self.state else '?'} after asking {name}") from None

    async def arm(self, timeout_s: float = 60.0) -> None:
        async def attempt() -> bool:
            await self.wait_ready(max(0.1, deadline - time.monotonic()))
            if self.state.custom_mode != CopterMode.GUIDED:
                await self.set_mode("GUIDED")
            if not self.state.armed:
                await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                await self._wait_state(lambda s: s.armed, 3.0, "armed")
            return self.state.custom_mode == CopterMode.GUIDED and self.state.armed

        deadline = time.monotonic() + timeout_s
        await self._arm_retrying(timeout_s, attempt, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, self._prearm_text)

    async def takeoff(self, rel_alt_m: float) -> None:
        try:
            await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, rel_alt_m)
        except CommandRefused:
            # The RC mode channel may have switched the vehicle out of GUIDED under us.
            if self.state is not None and self.state.custom_mode != CopterMode.GUIDED and self.state.armed:
                await self.set_mode("GUIDED")
                await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, rel_alt_m)
            else:
                raise

    async def set_target(self, lat_deg: float, lon_deg: float, rel_alt_m: float,
                         vel_ned_mps: tuple[float, float, float] | None = None,
                         yaw_rad: float | None = None) -> None:
        mask = _IGNORE_ACC | _IGNORE_YAW_RATE
        vx = vy = vz = 0.0
        if vel_ned_mps is None:
            mask |= _IGNORE_VEL
        else:
            vx, vy, vz = vel_ned_mps
        if yaw_rad is None:
            mask |= _IGNORE_YAW
        self._send(self._mav.set_position_target_global_int_encode(
            int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF, self.target_system or 1,
            self.target_component, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
            int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(rel_alt_m),
            vx, vy, vz, 0.0, 0.0, 0.0, 0.0 if yaw_rad is None else float(yaw_rad), 0.0))

    async def hold(self) -> None:
        """Hold here: a position target at the current position (stays in GUIDED,
        so resuming is one more target; a position target persists)."""
        st = self.state
        if st is None:
            raise NotConnected("no telemetry yet")
        if st.custom_mode != CopterMode.GUIDED:
            await self.set_mode("GUIDED")
        await self.set_target(st.lat_deg, st.lon_deg, st.rel_alt_m, (0.0, 0.0, 0.0))

    async def land(self) -> None:
        self._commanded_mode = CopterMode.LAND
        try:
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
        # MAV_CMD_IMAGE_START_CAPTURE: param2 interval 0, param3 one image, param4 sequence number
        await self.command(mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, index)

    async def set_param(self, name: str, value: float, timeout_s: float = 2.0) -> float:
        """PARAM_SET and wait for the PARAM_VALUE echo; returns the value set."""
        for _ in range(self.retries + 1):
            fut = asyncio.get_running_loop().create_future()
            self._params[name] = fut
            self._send(self._mav.param_set_encode(self.target_system or 1, self.target_component,
                                                  name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32))
            try:
                return await asyncio.wait_for(fut, timeout_s)
            except TimeoutError:
                continue
            finally:
                self._params.pop(name, None)
        raise CommandTimeout(f"PARAM_SET {name}", timeout_s)

    async def close(self) -> None:
        self._closing = True
        for t in [self._supervisor, *self._tasks]:
            if t is not None:
                t.cancel()
        for t in [self._supervisor, *self._tasks]:
            if t is not None:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
        if self._writer is not None:
            self._writer.close()
        self._set_link(LinkState.CLOSED)


def _cstr(v) -> str:
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    return str(v).rstrip("\x00")
