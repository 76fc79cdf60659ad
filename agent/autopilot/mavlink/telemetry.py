"""ArduPilot's MAVLink telemetry folded into VehicleState fields, and the streams we ask for.

Units on the wire (MAVLink common.xml): lat/lon in 1e-7 deg, altitudes in mm,
velocities in cm/s, battery voltage in mV. Altitude datums:
GLOBAL_POSITION_INT.alt is AMSL and .relative_alt is above home (the EKF's
estimate: what the vehicle flies on); HOME_POSITION.altitude is AMSL;
GPS_RAW_INT.alt_ellipsoid is the receiver's height above the WGS84
ellipsoid, reported as ``alt_ellipsoid_m`` and never used as the altitude.

``position_ok`` needs a GLOBAL_POSITION_INT and evidence that the EKF uses
GPS: EKF_STATUS_REPORT with an absolute horizontal position and not in
constant-position mode, a GPS_GLOBAL_ORIGIN, or a STATUSTEXT "... using GPS".
"""

from __future__ import annotations

import math
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from skynet.ardupilot import mode_name

from ..base import PhotoCaptured, VehicleState, blank_fields

#: Messages and rates (Hz) requested on every connection: what :class:`TelemetryDecoder` reads, no more
#: (every message streamed costs the board a parse). Position at the default [flight] state_rate_hz, so
#: that each UavState carries a fresh fix.
DEFAULT_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 25.0,
    # at GLOBAL_POSITION_INT's rate: messages of one interval go out together (one bucket in
    # ArduPilot, one grid in our SITL), one read and one wake-up of the agent for both
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 25.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}

DEGE7_PER_DEG = 1e7
MM_PER_M = 1000.0
CM_PER_M = 100.0
MV_PER_V = 1000.0
NS_PER_US = 1000
#: CAMERA_IMAGE_CAPTURED.capture_result of a successful capture.
CAPTURE_OK = 1
#: The STATUSTEXT ArduPilot's EKF sends once it uses GPS ("EKF3 IMU0 is using GPS").
TEXT_USING_GPS = "using GPS"


def cstr(v: Any) -> str:
    """A MAVLink char[] field as text, without its NUL padding."""
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    return str(v).rstrip("\x00")


def photo_captured(msg) -> PhotoCaptured:
    """CAMERA_IMAGE_CAPTURED (alt AMSL, relative_alt above home) as a PhotoCaptured."""
    return PhotoCaptured(index=msg.image_index, t_utc_ns=int(msg.time_utc) * NS_PER_US,
                         lat_deg=msg.lat / DEGE7_PER_DEG, lon_deg=msg.lon / DEGE7_PER_DEG,
                         alt_amsl_m=msg.alt / MM_PER_M, alt_rel_m=msg.relative_alt / MM_PER_M,
                         quat_wxyz=tuple(msg.q), file_url=cstr(msg.file_url), ok=msg.capture_result == CAPTURE_OK)


class TelemetryDecoder:
    """The VehicleState fields of one vehicle, updated message by message.

    :meth:`heartbeat` and :meth:`decode` return True when a new state should be
    published: on a HEARTBEAT, a new position or a new EKF verdict (attitude,
    battery and the rest ride along with the next one)."""

    def __init__(self) -> None:
        self.fields: dict[str, Any] = blank_fields()
        self.have_gpos = False  # a GLOBAL_POSITION_INT since the last reset (stream requests check it)
        self.pos_t_mono_ns = 0
        self._ekf_ok = False
        self._origin_ok = False
        self._text_gps = False
        self._decoders = {
            "GLOBAL_POSITION_INT": self._global_position,
            "ATTITUDE": self._attitude,
            "SYS_STATUS": self._sys_status,
            "GPS_RAW_INT": self._gps_raw,
            "EKF_STATUS_REPORT": self._ekf_status,
            "GPS_GLOBAL_ORIGIN": self._gps_origin,
            "HOME_POSITION": self._home,
        }

    def heartbeat(self, msg) -> None:
        """The vehicle's HEARTBEAT: armed flag and ArduCopter mode."""
        self.fields.update(armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                           mode=mode_name(msg.custom_mode), custom_mode=msg.custom_mode)

    def text(self, text: str) -> None:
        """A STATUSTEXT (ArduPilot names the EKF's GPS use in one)."""
        self.fields["last_text"] = text
        if TEXT_USING_GPS in text:
            self._text_gps = True
        self._update_position_ok()

    def decode(self, msg) -> bool:
        """Fold one telemetry message in; True when a new state should be published."""
        decoder = self._decoders.get(msg.get_type())
        if decoder is None:
            return False
        publish = decoder(msg)
        self._update_position_ok()
        return publish

    def _update_position_ok(self) -> None:
        self.fields["position_ok"] = self.have_gpos and (self._ekf_ok or self._origin_ok or self._text_gps)

    def snapshot(self) -> VehicleState:
        return VehicleState(t_mono_ns=self.pos_t_mono_ns or time.monotonic_ns(), **self.fields)

    # each returns True when the message should publish a state
    def _global_position(self, msg) -> bool:
        self.have_gpos = True
        self.pos_t_mono_ns = time.monotonic_ns()
        self.fields.update(lat_deg=msg.lat / DEGE7_PER_DEG, lon_deg=msg.lon / DEGE7_PER_DEG,
                           alt_amsl_m=msg.alt / MM_PER_M, alt_rel_m=msg.relative_alt / MM_PER_M,
                           vel_ned_mps=(msg.vx / CM_PER_M, msg.vy / CM_PER_M, msg.vz / CM_PER_M))
        return True

    def _attitude(self, msg) -> bool:
        self.fields["att_rpy_rad"] = (msg.roll, msg.pitch, msg.yaw)
        return False

    def _sys_status(self, msg) -> bool:
        self.fields.update(battery_pct=float(msg.battery_remaining),
                           battery_v=max(msg.voltage_battery, 0) / MV_PER_V)
        return False

    def _gps_raw(self, msg) -> bool:
        # alt_ellipsoid is a MAVLink 2 extension: 0 when the sender leaves it out
        self.fields["alt_ellipsoid_m"] = msg.alt_ellipsoid / MM_PER_M if msg.alt_ellipsoid else math.nan
        return False

    def _ekf_status(self, msg) -> bool:
        self._ekf_ok = bool(msg.flags & mavlink.EKF_POS_HORIZ_ABS) and not (msg.flags & mavlink.EKF_CONST_POS_MODE)
        return True

    def _gps_origin(self, msg) -> bool:
        self._origin_ok = True
        return False

    def _home(self, msg) -> bool:
        self.fields["home"] = (msg.latitude / DEGE7_PER_DEG, msg.longitude / DEGE7_PER_DEG, msg.altitude / MM_PER_M)
        return False
