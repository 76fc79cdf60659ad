"""MAVSDK's result enums turned into the backend family's typed errors.

MAVSDK reports its own result enums (ActionResult, OffboardResult, ...), not
the MAV_RESULT: :class:`MavsdkCommandRefused` keeps the enum's name and maps
it to the nearest MAV_RESULT (MAVSDK folds DENIED and TEMPORARILY_REJECTED
into COMMAND_DENIED, so both become DENIED). The text is the enum name plus
the last STATUSTEXT (e.g. "COMMAND_DENIED; PreArm: Need Position Estimate").
TIMEOUT becomes :class:`CommandTimeout`; NO_SYSTEM/CONNECTION_ERROR
:class:`NotConnected`.
"""

from __future__ import annotations

from mavsdk import MavsdkError

from skynet.ardupilot import MavResult

from ..base import AutopilotError, CommandRefused, CommandTimeout, NotConnected

#: MAVSDK result names -> nearest MAV_RESULT.
MAV_RESULT_OF = {
    "BUSY": MavResult.TEMPORARILY_REJECTED,
    **dict.fromkeys(("COMMAND_DENIED", "COMMAND_DENIED_LANDED_STATE_UNKNOWN", "COMMAND_DENIED_NOT_LANDED", "DENIED",
                     "NO_SETPOINT_SET", "PARAMETER_ERROR", "INVALID_ARGUMENT", "WRONG_ARGUMENT", "CAMERA_ID_INVALID",
                     "WRONG_TYPE", "DOES_NOT_EXIST", "VALUE_OUT_OF_RANGE", "PERMISSION_DENIED"), MavResult.DENIED),
    **dict.fromkeys(("UNSUPPORTED", "PROTOCOL_UNSUPPORTED", "ACTION_UNSUPPORTED", "UNAVAILABLE",
                     "VTOL_TRANSITION_SUPPORT_UNKNOWN", "NO_VTOL_TRANSITION_SUPPORT"), MavResult.UNSUPPORTED),
    **dict.fromkeys(("FAILED", "ERROR", "UNKNOWN", "INVALID_MESSAGE", "INVALID_FIELD"), MavResult.FAILED),
    "IN_PROGRESS": MavResult.IN_PROGRESS,
}
#: MAVSDK results meaning its own retries ran out.
TIMEOUT_RESULTS = frozenset({"TIMEOUT"})
#: MAVSDK results meaning the link or the vehicle is gone.
LINK_DOWN_RESULTS = frozenset({"NO_SYSTEM", "CONNECTION_ERROR"})


class MavsdkCommandRefused(CommandRefused):
    """A refusal reported by MAVSDK: ``mavsdk_result`` is its result enum's name."""

    def __init__(self, command: int | str, result: int, text: str, mavsdk_result: str) -> None:
        self.mavsdk_result = mavsdk_result
        super().__init__(command, result, text)


def translate(exc: MavsdkError, command: int | str, elapsed_s: float, last_text: str) -> AutopilotError:
    """The backend error for MAVSDK's ``exc`` on ``command`` (which ran ``elapsed_s``)."""
    result = getattr(exc, "result", None)
    name = getattr(result, "name", str(result))
    if name in TIMEOUT_RESULTS:
        return CommandTimeout(command, elapsed_s)
    if name in LINK_DOWN_RESULTS:
        return NotConnected(f"{getattr(exc, 'origin', command)}: {name}")
    text = name + (f"; {last_text}" if last_text else "")
    return MavsdkCommandRefused(command, MAV_RESULT_OF.get(name, MavResult.FAILED), text, name)
