"""ArduCopter's GCS failsafe (https://ardupilot.org/copter/docs/gcs-failsafe.html; the action enum as in
ArduCopter/events.cpp): triggered after FS_GCS_TIMEOUT seconds without a GCS HEARTBEAT, only once a GCS
has been seen and only when armed and flying; cleared by the next HEARTBEAT."""

from __future__ import annotations

import enum

from skynet.ardupilot import CopterMode


class GcsFailsafeAction(enum.IntEnum):
    """FS_GCS_ENABLE."""

    DISABLED = 0
    RTL = 1
    CONTINUE_MISSION = 2     # the old "continue mission in AUTO": RTL outside AUTO
    SMART_RTL = 3            # SmartRTL or RTL (here RTL)
    SMART_RTL_OR_LAND = 4    # SmartRTL or LAND (here LAND)
    LAND = 5
    AUTO_DO_LAND_START = 6   # DO_LAND_START or RTL (here RTL)
    BRAKE_OR_LAND = 7        # BRAKE or LAND (here BRAKE)


MODE_OF_ACTION = {GcsFailsafeAction.RTL: CopterMode.RTL, GcsFailsafeAction.CONTINUE_MISSION: CopterMode.RTL,
                  GcsFailsafeAction.SMART_RTL: CopterMode.RTL, GcsFailsafeAction.AUTO_DO_LAND_START: CopterMode.RTL,
                  GcsFailsafeAction.SMART_RTL_OR_LAND: CopterMode.LAND, GcsFailsafeAction.LAND: CopterMode.LAND,
                  GcsFailsafeAction.BRAKE_OR_LAND: CopterMode.BRAKE}


def mode_of_action(fs_gcs_enable: int) -> CopterMode:
    """The mode the failsafe switches to for an FS_GCS_ENABLE value (RTL for one we do not know)."""
    try:
        return MODE_OF_ACTION.get(GcsFailsafeAction(fs_gcs_enable), CopterMode.RTL)
    except ValueError:
        return CopterMode.RTL


class FailsafeChange(enum.Enum):
    NONE = "none"
    TRIGGERED = "triggered"
    CLEARED = "cleared"


class GcsFailsafe:
    """The failsafe's state: when the last GCS HEARTBEAT came (simulated s) and whether it is active."""

    def __init__(self) -> None:
        self.last_heartbeat_s: float | None = None
        self.active = False

    def heartbeat(self, t_s: float) -> None:
        self.last_heartbeat_s = t_s

    def reset(self) -> None:
        """On disarm: a later silence may trigger it again."""
        self.active = False

    def update(self, t_s: float, fs_gcs_enable: int, timeout_s: float, engaged: bool) -> FailsafeChange:
        """Check at simulated time ``t_s``; ``engaged``: armed, flying and taken off."""
        if self.last_heartbeat_s is None or fs_gcs_enable == GcsFailsafeAction.DISABLED:
            return FailsafeChange.NONE
        if t_s - self.last_heartbeat_s <= timeout_s:
            if self.active:
                self.active = False
                return FailsafeChange.CLEARED
            return FailsafeChange.NONE
        if self.active or not engaged:
            return FailsafeChange.NONE
        self.active = True
        return FailsafeChange.TRIGGERED
