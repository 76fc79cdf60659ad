"""MAVSDK telemetry samples folded into VehicleState fields.

Altitude datums: MAVSDK's ``Position.absolute_altitude_m`` is AMSL (from
GLOBAL_POSITION_INT.alt) and ``relative_altitude_m`` above home; the home's
``absolute_altitude_m`` is AMSL; ``RawGps.altitude_ellipsoid_m`` (from
GPS_RAW_INT.alt_ellipsoid) is above the WGS84 ellipsoid and is only reported
as ``alt_ellipsoid_m``.

position_ok: MAVSDK's health (global position + home ok; from SYS_STATUS
sensor bits or a 3D GPS fix with >= 8 satellites) or, for ArduPilot,
evidence the EKF uses GPS: the GPS global origin is known, or STATUSTEXT said
"using GPS". (Against real ArduCopter the MAVSDK health flags were seen never
to turn true.)

Modes: until the first HEARTBEAT gives the exact custom_mode (through
mavlink_direct), MAVSDK's FlightMode is named with its ArduCopter equivalent
or, for PX4, with PX4's name (AUTO.LOITER for MAVSDK's HOLD; skynet.px4).
"""

from __future__ import annotations

import math
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from skynet.ardupilot import mode_name
from skynet.px4 import mode_label

from ..base import VehicleState, blank_fields

#: MAVSDK FlightMode names -> ArduCopter mode names (MAVSDK's own mapping, reversed).
ARDUCOPTER_NAME = {"OFFBOARD": "GUIDED", "HOLD": "LOITER", "RETURN_TO_LAUNCH": "RTL", "LAND": "LAND",
                   "STABILIZED": "STABILIZE", "MANUAL": "STABILIZE", "MISSION": "AUTO",
                   "ALTCTL": "ALT_HOLD", "POSCTL": "POSHOLD", "ACRO": "ACRO", "FOLLOW_ME": "FOLLOW"}
#: MAVSDK FlightMode names -> PX4 mode names (skynet.px4.Px4Mode labels).
PX4_NAME = {"HOLD": "AUTO.LOITER", "RETURN_TO_LAUNCH": "AUTO.RTL", "LAND": "AUTO.LAND", "TAKEOFF": "AUTO.TAKEOFF",
            "MISSION": "AUTO.MISSION", "STABILIZED": "STABILIZED"}
#: HEARTBEATs of these MAV_TYPEs come from ground stations and companions, not the vehicle.
NOT_A_VEHICLE = (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
#: The STATUSTEXT ArduPilot's EKF sends once it uses GPS.
TEXT_USING_GPS = "using GPS"


def _finite_or(value: float, default: float) -> float:
    return float(value) if math.isfinite(value) else default


class MavsdkTelemetry:
    """The VehicleState fields of one vehicle, updated sample by sample.

    Each ``on_*`` returns True when the sample should publish a new state.
    ``is_ardupilot`` is set once the autopilot is known; ``ready_reason``
    names the evidence that made position_ok true."""

    def __init__(self) -> None:
        self.fields: dict[str, Any] = blank_fields()
        self.is_ardupilot = False
        self.is_px4 = False
        self.ready_reason = ""
        self.origin_ok = False
        self._have_pos = False
        self._health_ok = False
        self._text_gps = False
        self._hb_mode = False  # custom_mode known from a HEARTBEAT
        self._pos_t_mono_ns = 0  # when the newest position arrived

    def snapshot(self) -> VehicleState:
        """The state now; ``t_mono_ns`` is when its position arrived (VehicleState)."""
        return VehicleState(t_mono_ns=self._pos_t_mono_ns or time.monotonic_ns(), **self.fields)

    def forget_evidence(self) -> None:
        """A new link: the vehicle may have rebooted, so gather the EKF evidence again."""
        self.origin_ok = self._text_gps = False

    def on_position(self, p) -> bool:
        self._have_pos = True
        self._pos_t_mono_ns = time.monotonic_ns()
        self.fields.update(lat_deg=p.latitude_deg, lon_deg=p.longitude_deg, alt_amsl_m=p.absolute_altitude_m,
                           alt_rel_m=p.relative_altitude_m)
        self.update_position_ok()
        return True

    def on_velocity(self, v) -> bool:
        self.fields["vel_ned_mps"] = (v.north_m_s, v.east_m_s, v.down_m_s)
        return False  # published with the next position

    def on_attitude(self, e) -> bool:
        self.fields["att_rpy_rad"] = (math.radians(e.roll_deg), math.radians(e.pitch_deg), math.radians(e.yaw_deg))
        return False

    def on_raw_gps(self, g) -> bool:
        # GPS_RAW_INT.alt_ellipsoid is an extension field: 0 when the vehicle leaves it out
        h = g.altitude_ellipsoid_m
        self.fields["alt_ellipsoid_m"] = float(h) if h and math.isfinite(h) else math.nan
        return False

    def on_armed(self, armed: bool) -> bool:
        changed = self.fields["armed"] != bool(armed)
        self.fields["armed"] = bool(armed)
        return changed

    def on_flight_mode(self, fm) -> bool:
        if self._hb_mode and (self.is_ardupilot or self.is_px4):
            return False  # the HEARTBEAT's custom_mode names the mode exactly
        name = fm.name
        if self.is_ardupilot:
            name = ARDUCOPTER_NAME.get(name, name)
        elif self.is_px4:
            name = PX4_NAME.get(name, name)
        changed = self.fields["mode"] != name
        self.fields["mode"] = name
        return changed

    def on_heartbeat(self, f: dict[str, Any]) -> bool:
        """The autopilot's HEARTBEAT fields (mavlink_direct's JSON, decoded)."""
        if f.get("type") in NOT_A_VEHICLE or f.get("autopilot") == mavlink.MAV_AUTOPILOT_INVALID:
            return False
        cm = int(f.get("custom_mode", -1))
        name = mode_name(cm) if self.is_ardupilot else mode_label(cm) if self.is_px4 else self.fields["mode"]
        changed = cm != self.fields["custom_mode"] or name != self.fields["mode"]
        self._hb_mode = True
        self.fields.update(custom_mode=cm, mode=name,
                           armed=bool(int(f.get("base_mode", 0)) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
        return changed

    def on_battery(self, b) -> bool:
        self.fields.update(battery_pct=_finite_or(b.remaining_percent, -1.0), battery_v=_finite_or(b.voltage_v, 0.0))
        return False

    def on_health(self, h) -> bool:
        self._health_ok = bool(h.is_global_position_ok and h.is_home_position_ok)
        return self.update_position_ok()

    def on_home(self, h) -> bool:
        home = (h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
        if any(math.isnan(v) for v in home):
            return False
        changed = self.fields["home"] != home
        self.fields["home"] = home
        self.update_position_ok()
        return changed

    def on_text(self, text: str) -> bool:
        self.fields["last_text"] = text
        if TEXT_USING_GPS in text:
            self._text_gps = True
        return self.update_position_ok()

    def on_origin(self) -> bool:
        """The GPS global origin answered: the EKF has one."""
        self.origin_ok = True
        return self.update_position_ok()

    def update_position_ok(self) -> bool:
        reasons = []
        if self._health_ok:
            reasons.append("mavsdk health")
        if self.origin_ok:
            reasons.append("gps global origin")
        if self._text_gps:
            reasons.append("statustext using GPS")
        ok = self._have_pos and bool(reasons)
        changed = ok != self.fields["position_ok"]
        self.fields["position_ok"] = ok
        self.ready_reason = ", ".join(reasons) if ok else ""
        return changed
