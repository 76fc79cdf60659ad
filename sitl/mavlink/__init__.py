"""The MAVLink 2 edge of the SITL: ArduCopter-compatible on TCP 127.0.0.1:5760+10*N (several clients at
once) and optional UDP outputs. One asyncio loop: a TCP server, UDP endpoints and the simulation pacer
(:mod:`sitl.pacer`).

What a client sees (as on ArduCopter, see :mod:`sitl.vehicle` and the reference notes):

* HEARTBEAT (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, armed flag, custom_mode) and SYS_STATUS at
  1 Hz by default, nothing else until asked by REQUEST_DATA_STREAM or MAV_CMD_SET_MESSAGE_INTERVAL;
  rates are per link and reset on reconnect (:mod:`.streams`). STATUSTEXT, COMMAND_ACK and PARAM_VALUE
  go out as events.
* Commands (:mod:`.commands`): COMMAND_LONG and COMMAND_INT, answered by COMMAND_ACK on the link they
  came from; anything unknown gets MAV_RESULT_UNSUPPORTED. SET_MODE is acknowledged with command 11, as
  ArduPilot does. Position targets: :mod:`.targets`.
* Missions (:mod:`.mission_protocol`): the mission protocol for mission, fence and rally, as
  ArduCopter's MissionItemProtocol answers it; AUTO and the fence are :mod:`sitl.auto` and :mod:`sitl.fence`.
* Frames (:mod:`.telemetry`): LOCAL_NED about home (each vehicle its own EKF origin; GPS_GLOBAL_ORIGIN
  and HOME_POSITION are sent when the EKF origin is set), WGS84 with AMSL altitude = home AMSL + height,
  and GPS_RAW_INT.alt_ellipsoid = AMSL + the geoid separation N.
* Garbage bytes are skipped by pymavlink's robust parser; the vehicle flies on.
* Toward a ground station (ArduCopter 4.6.2 only): MAVFTP is refused with a NAK (:mod:`.ftp`), the log
  list is empty (:mod:`.logs`), parameters are typed and stored in their type (:mod:`.params`),
  SYS_STATUS carries AP's health bits and battery (:mod:`.sys_status`), the GCS streams come on request
  (:mod:`.gcs_telemetry`), the motor test is answered (:mod:`.motor_test`), every FAILED or DENIED ACK
  follows a STATUSTEXT saying why (:mod:`.refusals`), and a mode change sends a HEARTBEAT at once.

Camera hook (:mod:`.camera_trigger`): ``vehicle.camera`` may hold an object implementing
:class:`TriggeredCamera`; then MAV_CMD_IMAGE_START_CAPTURE and MAV_CMD_DO_DIGICAM_CONTROL are ACCEPTED
and each capture emits CAMERA_IMAGE_CAPTURED; without one they get MAV_RESULT_UNSUPPORTED.

MAVLink 2 signing (``signing_key``, ``skynet sitl --signing-key-file``; see :class:`Signing` and
docs/signing.md): with a key, every outgoing packet is signed, and an incoming packet is only handled
if it carries a valid signature with a fresh timestamp. Unsigned, MAVLink 1, wrongly keyed and replayed
packets are dropped silently (no COMMAND_ACK, no effect; an unsigned HEARTBEAT does not even count for
the GCS failsafe), except RADIO_STATUS and RADIO, which ArduPilot accepts unsigned. SETUP_SIGNING
installs a key (all-zero key and timestamp: signing off); once signing is on it must itself be signed.
"""

from sitl.mavlink.camera_trigger import CameraTrigger, CaptureResult, TriggeredCamera
from sitl.mavlink.commands import FORCE_ARM_DISARM_MAGIC, CommandHandler
from sitl.mavlink.endpoint import Endpoint, EndpointError, serve
from sitl.mavlink.link import DEFAULT_RATES_HZ, Link
from sitl.mavlink.signing import UNSIGNED_OK, Signing
from sitl.mavlink.streams import STREAMABLE, STREAMS
from sitl.mavlink.telemetry import Telemetry

__all__ = ["CameraTrigger", "CaptureResult", "CommandHandler", "DEFAULT_RATES_HZ", "Endpoint", "EndpointError",
           "FORCE_ARM_DISARM_MAGIC", "Link", "STREAMABLE", "STREAMS", "Signing", "Telemetry", "TriggeredCamera",
           "UNSIGNED_OK", "serve"]
