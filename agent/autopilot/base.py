"""The one Autopilot protocol the agent flies through, with its state and errors.

Backends, one subpackage each on this template: :mod:`agent.autopilot.mavlink`
(pymavlink, ArduPilot GUIDED; the default) and
:mod:`agent.autopilot.mavsdk_backend` (MAVSDK 4.x; the PX4 path).

Frames: positions are WGS84 (deg, deg); every altitude is named by its datum:
``alt_amsl_m`` above mean sea level (SkyNet's wire datum, MAVLink's
GLOBAL_POSITION_INT.alt), ``alt_rel_m`` above the vehicle's home (its
relative_alt) and ``alt_ellipsoid_m`` above the WGS84 ellipsoid (GPS_RAW_INT's
alt_ellipsoid: reported only, never flown on). Velocity NED (m/s); attitude
roll, pitch, yaw (rad, yaw from north clockwise, as MAVLink reports it). The
agent converts to the site ENU frame with :mod:`skynet.frames`.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import enum
import logging
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, Generic, Protocol, TypeVar

from skynet.ardupilot import MavResult, result_name
from skynet.mcaplogging import TO_MCAP
from skynet.px4 import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
from skynet.supervision import GaveUp, Policy, Supervisor, backoff, supervise

T = TypeVar("T")

log = logging.getLogger(__name__)

#: STATUSTEXTs kept (newest last) for refusal messages.
TEXT_HISTORY = 20
#: Capture reports buffered until the agent reads them.
PHOTO_QUEUE_LEN = 1024
#: How often :meth:`BackendBase._wait_state` re-checks its predicate without an update (s).
STATE_POLL_S = 0.25
#: Arming refusals are retried this often until the caller's time limit (s).
ARM_RETRY_S = 1.0


class AutopilotKind(enum.Enum):
    """Which flight stack flies the vehicle (HEARTBEAT.autopilot): its modes, parameter names and
    the altitude datum of its commands differ."""

    UNKNOWN = "unknown"
    ARDUPILOT = "ardupilot"
    PX4 = "px4"

    @classmethod
    def of_heartbeat(cls, autopilot: int) -> AutopilotKind:
        """From HEARTBEAT.autopilot (MAV_AUTOPILOT)."""
        return {MAV_AUTOPILOT_ARDUPILOTMEGA: cls.ARDUPILOT, MAV_AUTOPILOT_PX4: cls.PX4}.get(int(autopilot), cls.UNKNOWN)


class LinkState(enum.Enum):
    """States of the autopilot link (STYLE 5: one place changes them)."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    #: the reconnection policy gave up; the backend's problems() says why
    GAVE_UP = "gave_up"
    CLOSED = "closed"


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleState:
    """One telemetry snapshot of the vehicle.

    ``t_mono_ns`` is the agent's monotonic clock when the position in it
    arrived (a state refreshed by, say, an EKF report keeps the time of its
    position: formation keeping compares positions with the reference of
    the moment they were measured). ``alt_amsl_m`` and ``alt_rel_m`` come from
    the autopilot's position estimate; ``alt_ellipsoid_m`` is the GPS
    receiver's height above the ellipsoid (NaN until reported), kept apart so
    that no one flies on it. ``position_ok`` is true once the autopilot's
    estimator reports a usable position (ArduPilot: EKF using GPS). ``home``
    is the home position (lat deg, lon deg, alt m AMSL) or None until known.
    """

    t_mono_ns: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    vel_ned_mps: tuple[float, float, float]
    att_rpy_rad: tuple[float, float, float]
    mode: str
    custom_mode: int
    armed: bool
    battery_pct: float
    battery_v: float
    position_ok: bool
    home: tuple[float, float, float] | None
    last_text: str = ""
    alt_ellipsoid_m: float = math.nan


def blank_fields() -> dict[str, Any]:
    """A backend's VehicleState fields before any telemetry (all but ``t_mono_ns``)."""
    return dict(lat_deg=math.nan, lon_deg=math.nan, alt_amsl_m=math.nan, alt_rel_m=math.nan,
                vel_ned_mps=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0), mode="UNKNOWN", custom_mode=-1,
                armed=False, battery_pct=-1.0, battery_v=0.0, position_ok=False, home=None, last_text="",
                alt_ellipsoid_m=math.nan)


@dataclasses.dataclass(frozen=True, slots=True)
class PhotoCaptured:
    """A camera's report of one capture (MAVLink CAMERA_IMAGE_CAPTURED):
    where it was taken, ``alt_amsl_m`` above mean sea level and ``alt_rel_m``
    above home."""

    index: int
    t_utc_ns: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    quat_wxyz: tuple[float, float, float, float]
    file_url: str
    ok: bool


class LatestFanout(Generic[T]):
    """Hands each new item to every subscriber, keeping only the newest one a
    slow subscriber has not read yet (telemetry: a stale state is worthless)."""

    def __init__(self) -> None:
        self._subs: list[asyncio.Queue[T]] = []

    def publish(self, item: T) -> None:
        for q in self._subs:
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
            q.put_nowait(item)

    async def subscribe(self) -> AsyncIterator[T]:
        q: asyncio.Queue[T] = asyncio.Queue(maxsize=1)
        self._subs.append(q)
        try:
            while True:
                yield await q.get()
        finally:
            self._subs.remove(q)


class AutopilotError(Exception):
    """Base of every autopilot failure."""


class CommandRefused(AutopilotError):
    """The autopilot answered a command with a result other than ACCEPTED.

    Keeps the MAVLink command id, the MAV_RESULT code and the last
    STATUSTEXT the vehicle sent (e.g. "PreArm: Need Position Estimate")."""

    def __init__(self, command: int | str, result: int, text: str = "") -> None:
        self.command = command
        self.result = result
        self.text = text
        name = result_name(result)
        extra = f" ({text})" if text else ""
        super().__init__(f"command {command} refused: {name}{extra}")


class CommandTimeout(AutopilotError):
    """No acknowledgement arrived within the time limit, after retries."""

    def __init__(self, command: int | str, timeout_s: float) -> None:
        self.command = command
        super().__init__(f"command {command}: no acknowledgement within {timeout_s:.1f} s")


class NotConnected(AutopilotError):
    """The link to the autopilot is down (it reconnects on its own unless its policy gave up)."""


#: What an arming attempt may fail with and still be retried.
ARM_RETRY_ON = (CommandRefused, CommandTimeout, TimeoutError, NotConnected)


def until_deadline(deadline_mono_s: float, policy: Policy) -> Policy:
    """``policy``, giving up once its next try would start after ``deadline_mono_s`` (time.monotonic)."""

    def bounded(attempt: int, error: BaseException) -> float | None:
        delay = policy(attempt, error)
        if delay is None or time.monotonic() + delay >= deadline_mono_s:
            return None
        return delay

    return bounded


class BackendBase:
    """What both backends share: the telemetry fan-out, the photo events,
    waiting for a vehicle state and the arming retries. A backend keeps
    ``state`` and ``texts`` current, publishes each new state on ``_tele``,
    puts capture reports on ``_photo_q`` and says how to wait for the next
    telemetry update (:meth:`_next_update`). ``arm_policy`` spaces the
    arming retries (the time limit is arm()'s)."""

    def __init__(self, arm_policy: Policy | None = None) -> None:
        self.state: VehicleState | None = None
        #: the flight stack, known from the vehicle's first HEARTBEAT
        self.autopilot_kind = AutopilotKind.UNKNOWN
        self.texts: list[str] = []  # recent STATUSTEXTs, newest last
        self.arm_policy: Policy = backoff(ARM_RETRY_S, 1.0, ARM_RETRY_S) if arm_policy is None else arm_policy
        self._tele: LatestFanout[VehicleState] = LatestFanout()
        self._photo_q: asyncio.Queue[PhotoCaptured] = asyncio.Queue(maxsize=PHOTO_QUEUE_LEN)

    def telemetry(self) -> AsyncIterator[VehicleState]:
        return self._tele.subscribe()

    def _remember_text(self, text: str) -> None:
        """Keep a STATUSTEXT (the newest TEXT_HISTORY) and log it."""
        self.texts = (self.texts + [text])[-TEXT_HISTORY:]
        log.info("autopilot: %s", text, extra=TO_MCAP)  # STATUSTEXT: to the MCAP's /log too

    def _put_photo(self, ev: PhotoCaptured) -> None:
        try:
            self._photo_q.put_nowait(ev)
        except asyncio.QueueFull:
            log.error("photo event queue full; capture %d report dropped", ev.index)

    async def photos(self) -> AsyncIterator[PhotoCaptured]:
        while True:
            yield await self._photo_q.get()

    def problems(self) -> list[str]:
        """One line per failure the agent's status should show (empty when all is well)."""
        return []

    def _next_update(self) -> Awaitable[object]:
        raise NotImplementedError

    async def _wait_state(self, pred: Callable[[VehicleState], bool], timeout_s: float,
                          what: str) -> VehicleState:
        """The first state satisfying pred, or TimeoutError naming what and the last STATUSTEXT."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.state
            if st is not None and pred(st):
                return st
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{what} not reached within {timeout_s:.0f} s"
                                   + (f" (last text: {self.texts[-1]})" if self.texts else ""))
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._next_update(), min(left, STATE_POLL_S))

    async def wait_ready(self, timeout_s: float = 120.0) -> VehicleState:
        return await self._wait_state(lambda s: s.position_ok and s.home is not None, timeout_s,
                                      "position estimate and home")

    async def _arm_retrying(self, timeout_s: float, attempt: Callable[[], Awaitable[None]], command: int) -> None:
        """Run attempt() (returns once armed as wanted, raises one of ARM_RETRY_ON
        otherwise) under :attr:`arm_policy` until timeout_s; then raise the last
        refusal, or a TEMPORARILY_REJECTED naming what went wrong."""
        sup = Supervisor("arming", until_deadline(time.monotonic() + timeout_s, self.arm_policy))
        try:
            await supervise(sup, attempt, retry_on=ARM_RETRY_ON, log=log)
        except GaveUp as exc:
            last = exc.__cause__
            if isinstance(last, CommandRefused):
                raise last from None
            raise CommandRefused(command, MavResult.TEMPORARILY_REJECTED, str(last)) from None


class Autopilot(Protocol):
    """What the agent needs from a flight controller."""

    state: VehicleState | None
    link_state: LinkState

    async def connect(self, url: str, timeout_s: float = 10.0) -> None:
        """Open the link (and keep it: reconnect under the backend's policy when it drops)."""

    def problems(self) -> list[str]:
        """The link's (or telemetry's) failures for the agent's status; empty when all is well."""

    async def wait_ready(self, timeout_s: float = 120.0) -> VehicleState:
        """Wait for telemetry and a position estimate."""

    async def arm(self, timeout_s: float = 60.0) -> None:
        """Switch to the guided mode and arm, retrying refusals until the limit."""

    async def takeoff(self, alt_rel_m: float) -> None:
        """Take off to ``alt_rel_m`` above home (returns once accepted)."""

    async def set_target(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                         vel_ned_mps: tuple[float, float, float] | None = None,
                         yaw_rad: float | None = None) -> None:
        """Stream a position (+ velocity feed-forward, + yaw) target, ``alt_rel_m`` above home."""

    async def hold(self) -> None:
        """Stop and hold the current position."""

    async def land(self) -> None:
        """Land where it is."""

    async def rtl(self) -> None:
        """Return to launch."""

    async def trigger_camera(self, index: int) -> None:
        """Take one photo; its report arrives on :meth:`photos`."""

    def photos(self) -> AsyncIterator[PhotoCaptured]:
        """Photo-captured events."""

    def telemetry(self) -> AsyncIterator[VehicleState]:
        """Every new VehicleState."""

    async def close(self) -> None:
        """Close the link for good."""
