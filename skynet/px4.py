"""PX4's flight modes on MAVLink, shared by the agent and the SITL's PX4 dialect.

HEARTBEAT.custom_mode = main << 16 | sub << 24 (PX4's px4_custom_mode union, measured on PX4 v1.15:
/work/shared/reference/px4-offboard-notes.md section 1); MAV_CMD_DO_SET_MODE takes
param1 = base mode (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2 = main, param3 = sub.
"""

from __future__ import annotations

import enum

#: HEARTBEAT.autopilot values (MAV_AUTOPILOT)
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
#: custom_mode bit positions of the main and the sub mode
MAIN_SHIFT, SUB_SHIFT = 16, 24
BYTE = 0xFF


class Px4Main(enum.IntEnum):
    """PX4_CUSTOM_MAIN_MODE."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class Px4AutoSub(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class Px4Mode(enum.Enum):
    """A PX4 mode as (main, sub); its name is PX4's (AUTO.LOITER is MAVSDK's HOLD)."""

    MANUAL = (Px4Main.MANUAL, 0)
    ALTCTL = (Px4Main.ALTCTL, 0)
    POSCTL = (Px4Main.POSCTL, 0)
    ACRO = (Px4Main.ACRO, 0)
    OFFBOARD = (Px4Main.OFFBOARD, 0)
    STABILIZED = (Px4Main.STABILIZED, 0)
    AUTO_TAKEOFF = (Px4Main.AUTO, Px4AutoSub.TAKEOFF)
    AUTO_LOITER = (Px4Main.AUTO, Px4AutoSub.LOITER)
    AUTO_MISSION = (Px4Main.AUTO, Px4AutoSub.MISSION)
    AUTO_RTL = (Px4Main.AUTO, Px4AutoSub.RTL)
    AUTO_LAND = (Px4Main.AUTO, Px4AutoSub.LAND)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (int(main) << MAIN_SHIFT) | (int(sub) << SUB_SHIFT)

    @property
    def label(self) -> str:
        """PX4's name: OFFBOARD, AUTO.LOITER, ..."""
        return self.name.replace("_", ".", 1) if self.name.startswith("AUTO_") else self.name

    @classmethod
    def of(cls, main: int, sub: int) -> Px4Mode | None:
        """The mode of a (main, sub) pair; a non-AUTO main ignores sub; None if unknown."""
        sub = int(sub) if int(main) == Px4Main.AUTO else 0
        for m in cls:
            if (int(m.value[0]), int(m.value[1])) == (int(main), sub):
                return m
        return None

    @classmethod
    def of_custom_mode(cls, custom_mode: int) -> Px4Mode | None:
        return cls.of((custom_mode >> MAIN_SHIFT) & BYTE, (custom_mode >> SUB_SHIFT) & BYTE)


def mode_label(custom_mode: int) -> str:
    """PX4's name of a HEARTBEAT custom_mode, or PX4_<hex> for one we do not know."""
    m = Px4Mode.of_custom_mode(custom_mode)
    return m.label if m is not None else f"PX4_{custom_mode:#010x}"


class Px4OffboardLossAction(enum.IntEnum):
    """COM_OBL_RC_ACT: what PX4 does when offboard setpoints stop for COM_OF_LOSS_T."""

    POSITION = 0
    ALTITUDE = 1
    MANUAL = 2
    RETURN = 3
    LAND = 4
    HOLD = 5
    TERMINATE = 6
    DISARM = 7


class Px4DataLinkLossAction(enum.IntEnum):
    """NAV_DLL_ACT: what PX4 does when the data link is silent for COM_DL_LOSS_T."""

    DISABLED = 0
    HOLD = 1
    RETURN = 2
    LAND = 3
    TERMINATE = 5
    DISARM = 6
