"""The MAVLink 2 edge of the SITL: ArduCopter-compatible on TCP 127.0.0.1:5760+10*N (several clients at
once) and optional UDP outputs. One asyncio loop: a TCP server, UDP endpoints and the simulation pacer.

What a client sees (as on ArduCopter, see :mod:`sitl.vehicle` and the reference notes):

* HEARTBEAT (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, armed flag, custom_mode) and SYS_STATUS at
  1 Hz by default, nothing else until asked by REQUEST_DATA_STREAM or MAV_CMD_SET_MESSAGE_INTERVAL;
  rates are per link and reset on reconnect. STATUSTEXT, COMMAND_ACK and PARAM_VALUE go out as events.
* Commands: COMMAND_LONG and COMMAND_INT, answered by COMMAND_ACK on the link they came from; anything
  unknown gets MAV_RESULT_UNSUPPORTED. SET_MODE is acknowledged with command 11, as ArduPilot does.
* Frames: LOCAL_NED about home (each vehicle its own EKF origin; GPS_GLOBAL_ORIGIN and HOME_POSITION are
  sent when the EKF origin is set), WGS84 with AMSL altitude = home altitude + height.
* Garbage bytes are skipped by pymavlink's robust parser; the vehicle flies on.

Camera hook: ``vehicle.camera`` may hold an object implementing :class:`Camera`; then
MAV_CMD_IMAGE_START_CAPTURE and MAV_CMD_DO_DIGICAM_CONTROL are ACCEPTED and each capture emits
CAMERA_IMAGE_CAPTURED; without one they get MAV_RESULT_UNSUPPORTED.

MAVLink 2 signing (``signing_key``, ``skynet sitl --signing-key-file``; see :class:`Signing` and
docs/signing.md): with a key, every outgoing packet is signed, and an incoming packet is only handled
if it carries a valid signature with a fresh timestamp. Unsigned, MAVLink 1, wrongly keyed and replayed
packets are dropped silently (no COMMAND_ACK, no effect; an unsigned HEARTBEAT does not even count for
the GCS failsafe), except RADIO_STATUS and RADIO, which ArduPilot accepts unsigned. SETUP_SIGNING
installs a key (all-zero key and timestamp: signing off); once signing is on it must itself be signed.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import sys
import time
from typing import Protocol, runtime_checkable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from skynet.ardupilot import check_signed, packet_timestamp, signing_timestamp_now
from skynet.frames import enu_to_geodetic, geodetic_to_enu
from skynet.lifecycle import install_shutdown
from sitl.sim import GpsGrade
from sitl.vehicle import CopterMode, Event, MavResult, StatusText, Vehicle

M = mavlink2
TICK_WALL_S = 0.005            # pacer period (wall clock)
# Starved of CPU for up to this much wall time, the simulation catches up (a burst of steps,
# ~50 us each): the world does not pause for one vehicle while the others' go on, which in
# a loopback run would show up as formation error and lost separation no flight has. Beyond
# it (a machine that cannot keep up at all) simulated time falls behind instead of piling up.
MAX_BACKLOG_WALL_S = 1.0
WRITE_BUFFER_LIMIT = 1 << 20   # a client that does not read loses telemetry, not the vehicle


class EndpointError(Exception):
    """The endpoint could not start (e.g. the port is taken)."""


@dataclasses.dataclass(frozen=True, slots=True)
class CaptureResult:
    """What a camera returns for one image.

    ``file_path``: where the image was written (sent as CAMERA_IMAGE_CAPTURED.file_url).
    ``quat_xyzw``: the camera's orientation, the rotation from the camera frame (x right, y down, z along
    the optical axis) to local NED, as (x, y, z, w); sent in CAMERA_IMAGE_CAPTURED.q as (w, x, y, z)."""

    file_path: str
    quat_xyzw: tuple


@runtime_checkable
class Camera(Protocol):
    """A camera the SITL can trigger (implemented by sitl.camera's renderer).

    ``capture`` is called in a worker thread, once per image, with:
      index        image_index, 0, 1, 2 ... per vehicle
      t_ns         capture time, UTC nanoseconds (boot wall time + simulated time since boot)
      pos_enu_m    vehicle position (3,), m, in its home-relative ENU frame (z up = height above home)
      att_rpy_rad  vehicle attitude (3,), rad: roll, pitch, yaw, ZYX Euler angles of the FLU body in ENU
                   (yaw from east, counter-clockwise; heading = pi/2 - yaw; NED pitch = -pitch)
      lat_deg, lon_deg, alt_m   the same position in WGS84, alt_m AMSL (home altitude + height)
    It returns a :class:`CaptureResult` or raises (the capture is then reported with capture_result 0)."""

    def capture(self, index: int, t_ns: int, pos_enu_m: np.ndarray, att_rpy_rad: np.ndarray,
                lat_deg: float, lon_deg: float, alt_m: float) -> CaptureResult: ...


# REQUEST_DATA_STREAM groups (ArduPilot's GCS_MAVLink stream membership, reduced to what we send)
STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                               M.MAVLINK_MSG_ID_SYSTEM_TIME),
}
DEFAULT_RATES_HZ = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0}

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Telemetry:
    """Builds MAVLink messages from a vehicle's state (NED / WGS84 at this edge)."""

    def __init__(self, vehicle: Vehicle, boot_unix_s: float):
        self.v = vehicle
        self.mav = M.MAVLink(None, srcSystem=vehicle.cfg.sysid, srcComponent=1)
        self.boot_unix_s = boot_unix_s

    @property
    def unix_usec(self) -> int:
        return int((self.boot_unix_s + self.v.t_s) * 1e6)

    def geodetic(self, pos_enu):
        lat, lon, _ = enu_to_geodetic(np.asarray(pos_enu), self.v.home)
        return float(lat), float(lon), self.v.home.alt_m + float(pos_enu[2])

    def attitude_ned(self):
        r, p, y = self.v.sim.att_rpy_rad
        return r, -p, _wrap(math.pi / 2 - y)

    def build(self, msgid: int):
        v, mav, sim = self.v, self.mav, self.v.sim
        tb = v.time_boot_ms
        if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            if v.mode == CopterMode.GUIDED:
                base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
            if v.armed:
                base |= M.MAV_MODE_FLAG_SAFETY_ARMED
            status = M.MAV_STATE_ACTIVE if v.armed else (M.MAV_STATE_STANDBY if v.ekf_ready else M.MAV_STATE_BOOT)
            if v.gcs_failsafe:
                status = M.MAV_STATE_CRITICAL
            return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(v.mode), status)
        if msgid == M.MAVLINK_MSG_ID_SYS_STATUS:
            health = SENSORS if v.ekf_ready else SENSORS & ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)
            return mav.sys_status_encode(SENSORS, SENSORS, health, 200, int(sim.voltage_v * 1000),
                                         int(sim.current_a * 100), int(round(sim.soc * 100)), 0, 0, 0, 0, 0, 0)
        pos = sim.nav_pos_enu_m()
        ve, vn, vu = sim.vel_enu_mps
        if msgid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self.geodetic(pos)
            hdg = int(round(math.degrees(math.pi / 2 - sim.att_rpy_rad[2]) % 360 * 100)) % 36000
            return mav.global_position_int_encode(tb, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                  int(round(alt * 1000)), int(round(pos[2] * 1000)),
                                                  int(round(vn * 100)), int(round(ve * 100)), int(round(-vu * 100)), hdg)
        if msgid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.local_position_ned_encode(tb, pos[1], pos[0], -pos[2], vn, ve, -vu)
        if msgid == M.MAVLINK_MSG_ID_ATTITUDE:
            r, p, y = self.attitude_ned()
            wp, wq, wr = sim.rates_pqr_radps
            return mav.attitude_encode(tb, r, p, y, wp, -wq, -wr)
        if msgid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt = self.geodetic(pos)
            frac = v.t_s / max(v.cfg.ekf_delay_s, 1e-9)
            rtk = sim.cfg.gps == GpsGrade.RTK
            fix = (6 if rtk else 3) if v.ekf_ready else (3 if frac > 0.5 else 0)
            gs = math.hypot(ve, vn)
            cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) % 36000 if gs > 0.2 else 0
            return mav.gps_raw_int_encode(self.unix_usec, fix, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                          int(round(alt * 1000)), 3 if rtk else 120, 5 if rtk else 200,
                                          int(round(gs * 100)), cog, 18 if fix else 4)
        if msgid == M.MAVLINK_MSG_ID_VFR_HUD:
            heading = int(round(math.degrees(math.pi / 2 - sim.att_rpy_rad[2]))) % 360
            thr = int(round(100 * sum(sim.motor_thrust_n) / (4 * sim.true.motor_max_n)))
            return mav.vfr_hud_encode(math.hypot(ve, vn), math.hypot(ve, vn), heading, thr,
                                      v.home.alt_m + pos[2], vu)
        if msgid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            volts = [min(int(sim.voltage_v * 1000), 65534)] + [65535] * 9
            energy_hj = int(sim.energy_used_wh * 36)
            return mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts,
                                             int(sim.current_a * 100), int(v.mah_used), energy_hj,
                                             int(round(sim.soc * 100)))
        if msgid == M.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            flags = (M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT)
            if v.ekf_ready:
                flags |= (M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS
                          | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)
            else:
                flags |= M.EKF_CONST_POS_MODE
            return mav.ekf_status_report_encode(flags, 0.05, 0.02, 0.02, 0.03, 0.0)
        if msgid == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return mav.system_time_encode(self.unix_usec, tb)
        if msgid == M.MAVLINK_MSG_ID_HOME_POSITION:
            if not v.home_set:
                return None
            h = v.home
            return mav.home_position_encode(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)),
                                            int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                            0.0, 0.0, 0.0, self.unix_usec)
        if msgid == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            if not v.home_set:
                return None
            h = v.home
            return mav.gps_global_origin_encode(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)),
                                                int(round(h.alt_m * 1000)), self.unix_usec)
        if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
            version = (4 << 24) | (7 << 16) | (0 << 8) | 0  # looks like ArduCopter 4.7.0-dev
            return mav.autopilot_version_encode(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                v.cfg.sysid)
        return None


STREAMABLE = {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
              M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_GPS_RAW_INT,
              M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
              M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN}


# ArduPilot's accept_unsigned_callback accept list (libraries/GCS_MAVLink/GCS_Signing.cpp)
UNSIGNED_OK = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})


class Signing:
    """MAVLink 2 signing state of the vehicle, shared by all its links, done the way ArduPilot does it.

    ArduPilot (libraries/GCS_MAVLink/GCS_Signing.cpp with the C library's ``mavlink_signature_check``
    in mavlink_helpers.h):

    * one key for all channels; a channel's outgoing packets are signed with ``link_id`` = channel
      number and a timestamp that starts 60 s after the stored one, is raised to GPS time at GPS
      lock, increments per packet and is raised to any newer timestamp received;
    * an incoming packet is accepted if its SHA-256 signature (first 48 bits) over key + header +
      payload + CRC + link id + timestamp matches, and its timestamp is newer than the last one of
      its (link id, sysid, compid) stream, or, for a stream not seen before, no more than 60 s
      behind our timestamp; at most 16 streams are tracked;
    * anything else (unsigned, MAVLink 1, bad signature, replay) is dropped by the parser before
      any handler sees it, unless ``accept_unsigned_callback`` allows it: RADIO_STATUS and RADIO on
      every channel, and everything on channel 0 (SERIAL0, "assumed secure: USB"). So a signing
      autopilot does not ACK, and does not act on, an unsigned COMMAND_LONG;
    * SETUP_SIGNING stores key and timestamp and applies them at once on all channels; an all-zero
      key with a zero timestamp disables signing.

    Differences: our TCP links stand for the companion's serial port (TELEM, not channel 0), so the
    USB exemption is not emulated and every link enforces signing. A key from SETUP_SIGNING lives
    until the process exits (ArduPilot keeps it in FRAM). The outgoing timestamp starts at the
    wall clock (what ArduPilot's GPS lock gives it), as our GPS has a fix from boot.
    """

    def __init__(self, key: bytes | None = None) -> None:
        self.key: bytes | None = None
        self.timestamp = 0
        self.streams: dict[tuple[int, int, int], int] = {}
        self.counts = {"accepted": 0, "unsigned": 0, "bad_signature": 0, "replay": 0, "no_streams": 0,
                       "unsigned_allowed": 0}
        if key is not None:
            self.install(key, 0)

    @property
    def active(self) -> bool:
        return self.key is not None

    def install(self, key: bytes, initial_timestamp: int) -> None:
        """Apply a key (as SETUP_SIGNING does); all-zero key and zero timestamp switch signing off."""
        key = bytes(key)
        if len(key) != 32:
            raise ValueError("MAVLink signing key must be 32 bytes")
        if initial_timestamp == 0 and not any(key):
            self.key = None
            return
        self.key = key
        self.timestamp = max(self.timestamp, int(initial_timestamp), signing_timestamp_now())
        self.streams.clear()

    def configure(self, enc, link_id: int) -> None:
        """Set up (or tear down) outgoing signing on a link's encoder."""
        if self.key is None:
            enc.signing.secret_key = None
            enc.signing.sign_outgoing = False
            return
        enc.signing.secret_key = self.key
        enc.signing.link_id = link_id & 0xFF
        # a new link starts at the current time, so a peer with a good clock accepts the new stream
        enc.signing.timestamp = max(enc.signing.timestamp, self.timestamp, signing_timestamp_now())
        enc.signing.sign_outgoing = True

    def accept(self, msg, enc=None) -> bool:
        """Whether an incoming packet may be handled; counts why not. ``enc``: the link's encoder,
        whose timestamp is raised to the accepted one (as mavlink_signature_check does)."""
        if self.key is None:
            return True
        hdr = msg.get_header()
        buf = bytes(msg.get_msgbuf())
        signed = buf[:1] == bytes([M.PROTOCOL_MARKER_V2]) and hdr.incompat_flags & M.MAVLINK_IFLAG_SIGNED
        if signed:
            reason = self._check(buf, hdr.srcSystem, hdr.srcComponent)
            if reason is None:
                self.counts["accepted"] += 1
                if enc is not None:
                    enc.signing.timestamp = max(enc.signing.timestamp, self.timestamp)
                return True
        else:
            reason = "unsigned"
        if hdr.msgId in UNSIGNED_OK:
            self.counts["unsigned_allowed"] += 1
            return True
        self.counts[reason] += 1
        return False

    def _check(self, buf: bytes, sysid: int, compid: int) -> str | None:
        """mavlink_signature_check: the signature first, then the stream's timestamp."""
        reason = check_signed(self.key, buf, sysid, compid, self.streams,
                              max(self.timestamp, signing_timestamp_now()))
        if reason is None:
            self.timestamp = max(self.timestamp, packet_timestamp(buf))
        return reason


class Link:
    """One client: its own parser, sequence numbers and message rates (reset per connection)."""

    def __init__(self, name: str, send, sysid: int, now_s: float, signing: Signing | None = None,
                 link_id: int = 0):
        self.name = name
        self._send = send
        self.link_id = link_id
        self.enc = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if signing is not None:
            signing.configure(self.enc, link_id)
        self.parser = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser.robust_parsing = True
        self.interval_s = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
        self.due_s = {mid: now_s for mid in self.interval_s}
        self.closed = False
        self.bad_bytes = 0

    def send(self, msg) -> None:
        if msg is None or self.closed:
            return
        try:
            self._send(msg.pack(self.enc))
        except (OSError, RuntimeError):
            self.closed = True

    def set_rate(self, msgid: int, hz: float, now_s: float) -> None:
        if hz <= 0:
            self.interval_s.pop(msgid, None)
            self.due_s.pop(msgid, None)
        else:
            self.interval_s[msgid] = 1.0 / hz
            self.due_s[msgid] = now_s

    def feed(self, data: bytes) -> list:
        """Parse bytes; garbage is counted and skipped."""
        out = []
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises assorted errors on corrupt frames; never fatal
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            self.bad_bytes += len(data)
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_bytes += 1
            else:
                out.append(m)
        return out


class Endpoint:
    """Serves one vehicle; :meth:`run` until :meth:`stop`."""

    def __init__(self, vehicle: Vehicle, port: int, instance: int = 0, speedup: float = 1.0,
                 outs: list[str] | None = None, host: str = "127.0.0.1", signing_key: bytes | None = None,
                 truth=None):
        self.v = vehicle
        self.truth = truth  # sitl.truth.TruthLog or None
        self.signing = Signing(signing_key)
        self._next_link_id = 1  # ArduPilot: link_id = channel number; 0 is its (exempt) USB channel
        self.port = port
        self.host = host
        self.instance = instance
        self.speedup = float(speedup)
        self.outs = list(outs or [])
        self.links: list[Link] = []
        self.tel = Telemetry(vehicle, time.time())
        self.stop_event = asyncio.Event()
        self._capture_index = 0
        self._pending_captures: list[float] = []
        self._capture_interval = 0.0
        self.steps_run = 0

    def stop(self) -> None:
        self.stop_event.set()

    # -- links ---------------------------------------------------------------------------------------
    async def _tcp_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        def send(b: bytes) -> None:
            if writer.transport.get_write_buffer_size() < WRITE_BUFFER_LIMIT:
                writer.write(b)

        link = Link(f"tcp:{writer.get_extra_info('peername')}", send, self.v.cfg.sysid, self.v.t_s,
                    self.signing, self._new_link_id())
        self.links.append(link)
        try:
            while not self.stop_event.is_set():
                data = await reader.read(4096)
                if not data:
                    break
                for msg in link.feed(data):
                    self.handle(link, msg)
        except (ConnectionError, OSError):
            pass
        finally:
            link.closed = True
            self.links.remove(link)
            writer.close()

    async def _udp_out(self, url: str) -> None:
        kind, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if kind != "udp" or not host or not port.isdigit():
            raise EndpointError(f"--out {url!r} is not udp:HOST:PORT")
        loop = asyncio.get_running_loop()
        endpoint = self

        class Proto(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                for msg in link.feed(data):
                    endpoint.handle(link, msg)

        transport, _ = await loop.create_datagram_endpoint(Proto, remote_addr=(host, int(port)))
        link = Link(f"udp:{host}:{port}", transport.sendto, self.v.cfg.sysid, self.v.t_s, self.signing,
                    self._new_link_id())
        self.links.append(link)

    def _new_link_id(self) -> int:
        lid = self._next_link_id
        self._next_link_id = self._next_link_id % 255 + 1
        return lid

    def broadcast(self, msg) -> None:
        for link in list(self.links):
            link.send(msg)

    # -- inbound -------------------------------------------------------------------------------------
    def handle(self, link: Link, msg) -> None:
        """Dispatch one message from ``link`` (dropped unless its signature passes, when signing)."""
        v = self.v
        if not self.signing.accept(msg, link.enc):
            return
        t = msg.get_type()
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, v.cfg.sysid):
            return
        if t == "SETUP_SIGNING":
            self._setup_signing(msg)
        elif t == "HEARTBEAT":
            if msg.get_srcSystem() != v.cfg.sysid:  # not our own echo (a UDP loop)
                v.gcs_heartbeat()
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            result = self.command(link, msg)
            if result is not None:
                link.send(link.enc.command_ack_encode(msg.command, int(result), 0, 0, msg.get_srcSystem(),
                                                      msg.get_srcComponent()))
        elif t == "SET_MODE":
            result = v.set_mode(msg.custom_mode)
            link.send(link.enc.command_ack_encode(M.MAVLINK_MSG_ID_SET_MODE, int(result), 0, 0,
                                                  msg.get_srcSystem(), msg.get_srcComponent()))
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._target_local(msg)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self._target_global(msg)
        elif t == "REQUEST_DATA_STREAM":
            ids = [i for ids in STREAMS.values() for i in ids] if msg.req_stream_id == M.MAV_DATA_STREAM_ALL \
                else STREAMS.get(msg.req_stream_id, ())
            hz = float(msg.req_message_rate) if msg.start_stop else 0.0
            for mid in ids:
                link.set_rate(mid, hz, v.t_s)
        elif t == "PARAM_REQUEST_LIST":
            names = sorted(v.params)
            for i, name in enumerate(names):
                link.send(self._param_value(link, name, i, len(names)))
        elif t == "PARAM_REQUEST_READ":
            names = sorted(v.params)
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = pid.rstrip("\x00") if msg.param_index < 0 else (names[msg.param_index]
                                                                    if msg.param_index < len(names) else "")
            if name in v.params:
                link.send(self._param_value(link, name, names.index(name), len(names)))
        elif t == "PARAM_SET":
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = pid.rstrip("\x00")
            if v.set_param(name, float(msg.param_value)):
                names = sorted(v.params)
                for lk in list(self.links):
                    lk.send(self._param_value(lk, name, names.index(name), len(names)))
        elif t == "TIMESYNC" and msg.tc1 == 0:
            link.send(link.enc.timesync_encode(int(v.t_s * 1e9), msg.ts1))

    def _setup_signing(self, msg) -> None:
        """SETUP_SIGNING: install the key on all links at once (no reply, as in ArduPilot)."""
        try:
            self.signing.install(bytes(msg.secret_key), int(msg.initial_timestamp))
        except ValueError:
            return
        for lk in list(self.links):
            self.signing.configure(lk.enc, lk.link_id)

    def _param_value(self, link: Link, name: str, index: int, count: int):
        return link.enc.param_value_encode(name.encode(), float(self.v.params[name]), M.MAV_PARAM_TYPE_REAL32,
                                           count, index)

    def command(self, link: Link, msg) -> MavResult | None:
        """Execute a COMMAND_LONG / COMMAND_INT; returns the ACK result."""
        v = self.v
        c = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_LONG":
            p += [msg.param5, msg.param6, msg.param7]
        else:
            p += [msg.x, msg.y, msg.z]
        if c == M.MAV_CMD_DO_SET_MODE:
            return v.set_mode(int(p[1]))
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(round(p[1])) == 21196
            return v.arm(force) if p[0] >= 0.5 else v.disarm(force)
        if c == M.MAV_CMD_NAV_TAKEOFF:
            return v.takeoff(float(p[6]))
        if c == M.MAV_CMD_NAV_LAND:
            return v.land()
        if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return v.rtl()
        if c == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(msg, p)
        if c == M.MAV_CMD_CONDITION_YAW:
            return v.condition_yaw(p[0], p[1], int(p[2]), p[3] >= 0.5)
        if c == M.MAV_CMD_DO_CHANGE_SPEED:
            return v.change_speed(int(p[0]), float(p[1]))
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = int(p[0]), p[1]
            if mid not in STREAMABLE:
                return MavResult.FAILED
            if us == 0:
                link.set_rate(mid, DEFAULT_RATES_HZ.get(mid, 0.0), v.t_s)
            else:
                link.set_rate(mid, 0.0 if us < 0 else 1e6 / us, v.t_s)
            return MavResult.ACCEPTED
        if c == M.MAV_CMD_REQUEST_MESSAGE or c == M.MAV_CMD_GET_HOME_POSITION:
            mid = int(p[0]) if c == M.MAV_CMD_REQUEST_MESSAGE else M.MAVLINK_MSG_ID_HOME_POSITION
            out = self.tel.build(mid)
            if out is None:
                return MavResult.FAILED
            self._ack_then(link, msg, out)
            return None
        if c == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack_then(link, msg, self.tel.build(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
            return None
        if c == M.MAV_CMD_IMAGE_START_CAPTURE:
            if v.camera is None:
                return MavResult.UNSUPPORTED
            total = max(1, int(p[2]))
            self._capture_interval = max(float(p[1]), 0.0)
            self._pending_captures = [v.t_s + i * self._capture_interval for i in range(total)]
            return MavResult.ACCEPTED
        if c == M.MAV_CMD_IMAGE_STOP_CAPTURE:
            if v.camera is None:
                return MavResult.UNSUPPORTED
            self._pending_captures = []
            return MavResult.ACCEPTED
        if c == M.MAV_CMD_DO_DIGICAM_CONTROL:
            if v.camera is None:
                return MavResult.UNSUPPORTED
            if p[4] >= 0.5:  # param5 "shoot"
                self._pending_captures.append(v.t_s)
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def _reposition(self, msg, p: list) -> MavResult:
        """MAV_CMD_DO_REPOSITION (what MAVSDK's goto_location sends): a GUIDED position target; with
        MAV_DO_REPOSITION_FLAGS_CHANGE_MODE it switches to GUIDED first, as ArduCopter does."""
        v = self.v
        if not (v.armed and v.sim.flying):
            return MavResult.FAILED
        if v.mode != CopterMode.GUIDED:
            if not int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                return MavResult.FAILED
            v.set_mode(CopterMode.GUIDED)
        if msg.get_type() == "COMMAND_INT":
            lat, lon, alt = msg.x / 1e7, msg.y / 1e7, float(msg.z)
            relative = msg.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        else:
            lat, lon, alt = float(p[4]), float(p[5]), float(p[6])
            relative = True
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
            return MavResult.FAILED
        height = alt if relative else alt - v.home.alt_m
        enu = geodetic_to_enu(lat, lon, v.home.alt_m + height, v.home)
        yaw = None if not math.isfinite(p[3]) else math.pi / 2 - math.radians(p[3])
        if p[0] > 0:
            v.change_speed(1, float(p[0]))
        v.set_target((float(enu[0]), float(enu[1]), height), None, yaw, None)
        return MavResult.ACCEPTED

    def _ack_then(self, link: Link, cmd, out) -> None:
        link.send(link.enc.command_ack_encode(cmd.command, int(MavResult.ACCEPTED), 0, 0, cmd.get_srcSystem(),
                                              cmd.get_srcComponent()))
        link.send(out)

    # -- position targets (type_mask bits: 0-2 position, 3-5 velocity, 10 yaw, 11 yaw rate ignored) ----
    def _apply_target(self, pos_enu, vel_enu, mask: int, yaw_ned: float, yaw_rate_ned: float) -> None:
        use_pos = (mask & 0x7) != 0x7
        use_vel = (mask & 0x38) != 0x38
        yaw = None if mask & 0x400 else math.pi / 2 - float(yaw_ned)
        rate = None if mask & 0x800 else -float(yaw_rate_ned)
        self.v.set_target(pos_enu if use_pos else None, vel_enu if use_vel else None, yaw, rate)

    def _target_local(self, msg) -> None:
        sim = self.v.sim
        n, e, d = msg.x, msg.y, msg.z
        vn, ve, vd = msg.vx, msg.vy, msg.vz
        frame = msg.coordinate_frame
        here = sim.nav_pos_enu_m()
        if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            # rotated by the vehicle's heading, offsets from the current position
            h = math.pi / 2 - sim.att_rpy_rad[2]
            c, s = math.cos(h), math.sin(h)
            n, e = c * n - s * e, s * n + c * e
            vn, ve = c * vn - s * ve, s * vn + c * ve
            pos = (here[0] + e, here[1] + n, here[2] - d)
        elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            pos = (here[0] + e, here[1] + n, here[2] - d)
        elif frame == M.MAV_FRAME_LOCAL_NED:
            pos = (e, n, -d)
        else:
            return
        self._apply_target(pos, (ve, vn, -vd), msg.type_mask, msg.yaw, msg.yaw_rate)

    def _target_global(self, msg) -> None:
        v = self.v
        frame = msg.coordinate_frame
        if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            height = float(msg.alt)
        elif frame in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL):
            height = float(msg.alt) - v.home.alt_m
        else:
            return
        pos = None
        if (msg.type_mask & 0x7) != 0x7:
            enu = geodetic_to_enu(msg.lat_int / 1e7, msg.lon_int / 1e7, v.home.alt_m + height, v.home)
            pos = (float(enu[0]), float(enu[1]), height)
        self._apply_target(pos if pos is not None else (0.0, 0.0, 0.0), (msg.vy, msg.vx, -msg.vz),
                           msg.type_mask, msg.yaw, msg.yaw_rate)

    # -- outbound ------------------------------------------------------------------------------------
    def _drain_outbox(self) -> None:
        v = self.v
        while v.outbox:
            item = v.outbox.popleft()
            if isinstance(item, StatusText):
                self.broadcast(self.tel.mav.statustext_encode(int(item.severity), item.text.encode()[:50]))
            elif item is Event.HOME_SET:
                self.broadcast(self.tel.build(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
                self.broadcast(self.tel.build(M.MAVLINK_MSG_ID_HOME_POSITION))

    def _send_due(self) -> None:
        now = self.v.t_s
        cache: dict = {}
        for link in list(self.links):
            for mid, interval in list(link.interval_s.items()):
                due = link.due_s.get(mid, now)
                if now + 1e-9 >= due:
                    if mid not in cache:
                        cache[mid] = self.tel.build(mid)
                    link.send(cache[mid])
                    # keep the phase; skip missed slots instead of bursting
                    link.due_s[mid] = due + interval if due + interval > now else now + interval

    def _captures(self) -> None:
        v = self.v
        if not self._pending_captures or v.camera is None:
            return
        due = [t for t in self._pending_captures if t <= v.t_s]
        if not due:
            return
        self._pending_captures = [t for t in self._pending_captures if t > v.t_s]
        for _ in due:
            self._start_capture()

    def _start_capture(self) -> None:
        v, sim = self.v, self.v.sim
        index = self._capture_index
        self._capture_index += 1
        pos = np.array(sim.nav_pos_enu_m())
        att = np.array(sim.att_rpy_rad)
        lat, lon, alt = self.tel.geodetic(pos)
        t_ns = int((self.tel.boot_unix_s + v.t_s) * 1e9)
        tb = v.time_boot_ms
        loop = asyncio.get_running_loop()

        def done(fut: asyncio.Future) -> None:
            try:
                res = fut.result()
                url, q, ok = res.file_path, (res.quat_xyzw[3], *res.quat_xyzw[:3]), 1
            except Exception as exc:  # a renderer failure is reported, not fatal
                url, q, ok = "", (1.0, 0.0, 0.0, 0.0), 0
                v.outbox.append(StatusText(4, f"Camera: capture failed: {exc}"[:50]))
            self.broadcast(self.tel.mav.camera_image_captured_encode(
                tb, t_ns // 1000, 1, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                int(round(pos[2] * 1000)), [float(x) for x in q], index, ok, url.encode()[:205]))

        fut = loop.run_in_executor(None, v.camera.capture, index, t_ns, pos, att, lat, lon, alt)
        fut.add_done_callback(done)

    # -- main loop -----------------------------------------------------------------------------------
    async def _pace(self) -> None:
        v = self.v
        dt = v.sim.dt_s
        wall0 = time.monotonic()
        sim0 = v.t_s
        max_backlog_sim_s = MAX_BACKLOG_WALL_S * self.speedup
        while not self.stop_event.is_set():
            target = sim0 + (time.monotonic() - wall0) * self.speedup
            if target - v.t_s > max_backlog_sim_s:
                # starved for longer than we catch up: let simulated time fall behind
                sim0 = v.t_s + max_backlog_sim_s
                wall0 = time.monotonic()
                target = sim0
            n = int((target - v.t_s) / dt)
            # advance in telemetry-sized slices so rates and events stay on time
            while n > 0:
                k = min(n, 8)
                v.advance(k * dt)
                self.steps_run += k
                n -= k
                self._drain_outbox()
                self._captures()
                self._send_due()
                if self.truth is not None:
                    # stamped with the wall time this sim time stands for (after a
                    # starved moment the steps run in a burst, not at their times)
                    mono_of_sim = wall0 + (v.t_s - sim0) / self.speedup
                    self.truth.sample(v, time.time_ns() - int((time.monotonic() - mono_of_sim) * 1e9))
            await asyncio.sleep(TICK_WALL_S)

    async def run(self, ready=None) -> None:
        try:
            server = await asyncio.start_server(self._tcp_client, self.host, self.port, reuse_address=True)
        except OSError as exc:
            raise EndpointError(f"cannot listen on tcp:{self.host}:{self.port}: {exc.strerror or exc}") from exc
        for url in self.outs:
            await self._udp_out(url)
        self.port = server.sockets[0].getsockname()[1]
        if ready is not None:
            ready(self)
        pacer = asyncio.create_task(self._pace())
        try:
            await self.stop_event.wait()
        finally:
            pacer.cancel()
            server.close()
            for link in list(self.links):
                link.closed = True
            try:
                await asyncio.wait_for(server.wait_closed(), 1.0)
            except (asyncio.TimeoutError, Exception):
                pass


def serve(vehicle: Vehicle, port: int, instance: int = 0, speedup: float = 1.0, outs: list[str] | None = None,
          signing_key: bytes | None = None, truth=None) -> int:
    """Run the endpoint until SIGTERM/SIGINT; prints the ready line. Returns the exit code.
    ``truth`` (sitl.truth.TruthLog) is sampled as the simulation runs and closed at the end."""

    async def main() -> None:
        ep = Endpoint(vehicle, port, instance, speedup, outs, signing_key=signing_key, truth=truth)
        install_shutdown(on_first=ep.stop, forced_exit_code=130)

        def ready(e: Endpoint) -> None:
            print(f"sitl {instance} ready tcp:{e.host}:{e.port}", flush=True)

        await ep.run(ready)

    try:
        asyncio.run(main())
    finally:
        if truth is not None:
            truth.close()
    sys.stdout.flush()
    return 0
