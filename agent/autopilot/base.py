"""The one Autopilot protocol the agent flies through, with its state and errors.

Backends: :mod:`agent.autopilot.mavlink` (pymavlink, ArduPilot GUIDED; the
default) and :mod:`agent.autopilot.mavsdk_backend` (MAVSDK 4.x; the PX4 path).

Frames: positions are WGS84 (deg, deg) with altitude relative to the
vehicle's home (``rel_alt_m``) or above mean sea level (``alt_m``); velocity
NED (m/s); attitude roll, pitch, yaw (rad, yaw from north clockwise, as
MAVLink reports it). The agent converts to the site ENU frame with
:mod:`skynet.frames`.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import enum
import logging
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Generic, Protocol, TypeVar

from skynet.ardupilot import result_name

T = TypeVar("T")


log = logging.getLogger(__name__)


class LinkState(enum.Enum):
    """States of the autopilot link (STYLE 5: one place changes them)."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    CLOSED = "closed"


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleState:
    """One telemetry snapshot of the vehicle.

    ``t_mono_ns`` is the agent's monotonic clock when the position in it
    arrived (a state refreshed by, say, an EKF report keeps the time of its
    position: formation keeping compares positions with the reference of
    the moment they were measured). ``position_ok`` is true once the autopilot's estimator reports
    a usable position (ArduPilot: EKF using GPS). ``home`` is the home
    position (lat deg, lon deg, alt m AMSL) or None until known.
    """

    t_mono_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    rel_alt_m: float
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


@dataclasses.dataclass(frozen=True, slots=True)
class PhotoCaptured:
    """A camera's report of one capture (MAVLink CAMERA_IMAGE_CAPTURED)."""

    index: int
    t_utc_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    rel_alt_m: float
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


class BackendBase:
    """What both backends share: the telemetry fan-out, the photo events and
    waiting for a vehicle state. A backend sets ``state``, ``texts``,
    ``_tele`` (LatestFanout) and ``_photo_q`` and says how to wait for the
    next telemetry update (:meth:`_next_update`)."""

    state: VehicleState | None
    texts: list[str]
    _tele: LatestFanout[VehicleState]
    _photo_q: asyncio.Queue[PhotoCaptured]

    def telemetry(self) -> AsyncIterator[VehicleState]:
        return self._tele.subscribe()

    async def photos(self) -> AsyncIterator[PhotoCaptured]:
        while True:
            yield await self._photo_q.get()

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
                await asyncio.wait_for(self._next_update(), min(left, 0.25))

    async def wait_ready(self, timeout_s: float = 120.0) -> VehicleState:
        return await self._wait_state(lambda s: s.position_ok and s.home is not None, timeout_s,
                                      "position estimate and home")

    async def _arm_retrying(self, timeout_s: float, attempt: Callable[[], Awaitable[bool]],
                            command: int, fallback_text: Callable[[], str]) -> None:
        """Run attempt() (True once armed as wanted) until timeout_s, retrying
        refusals each second; then raise the last refusal, or a
        TEMPORARILY_REJECTED naming what went wrong."""
        deadline = time.monotonic() + timeout_s
        last: Exception | None = None
        while time.monotonic() < deadline:
            try:
                if await attempt():
                    return
            except (CommandRefused, CommandTimeout, TimeoutError, NotConnected) as exc:
                last = exc
                log.info("arming not yet possible: %s", exc)
                await asyncio.sleep(1.0)
        if isinstance(last, CommandRefused):
            raise last
        raise CommandRefused(command, 1, str(last) if last else fallback_text())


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
    """The link to the autopilot is down (it reconnects on its own)."""


class Autopilot(Protocol):
    """What the agent needs from a flight controller."""

    state: VehicleState | None
    link_state: LinkState

    async def connect(self, url: str, timeout_s: float = 10.0) -> None:
        """Open the link (and keep it: reconnect with backoff when it drops)."""

    async def wait_ready(self, timeout_s: float = 120.0) -> VehicleState:
        """Wait for telemetry and a position estimate."""

    async def arm(self, timeout_s: float = 60.0) -> None:
        """Switch to the guided mode and arm, retrying refusals until the limit."""

    async def takeoff(self, rel_alt_m: float) -> None:
        """Take off to ``rel_alt_m`` above home (returns once accepted)."""

    async def set_target(self, lat_deg: float, lon_deg: float, rel_alt_m: float,
                         vel_ned_mps: tuple[float, float, float] | None = None,
                         yaw_rad: float | None = None) -> None:
        """Stream a position (+ velocity feed-forward, + yaw) target."""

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
