"""What the backend asks of every new MAVSDK link: telemetry rates, and the EKF's GPS origin.

ArduPilot sends only HEARTBEAT/SYS_STATUS by default and forgets requested
intervals on a new link; MAVSDK does not ask for the rest by itself, so the
``telemetry.set_rate_*`` calls ask (MAV_CMD_SET_MESSAGE_INTERVAL) on connection
and after every reconnection, retried under ``rates_policy``: giving up is
logged at ERROR and listed by :meth:`LinkRequests.problems`. Against
ArduPilot the GPS global origin is polled too (under ``origin_policy``): once
known, the EKF uses GPS (one piece of position_ok evidence among three, so
not finding it is logged at INFO only).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable

from skynet.supervision import GaveUp, Policy, Supervisor, backoff, supervise

from ..base import AutopilotError
from .connection import Session
from .telemetry import MavsdkTelemetry

log = logging.getLogger(__name__)

#: Telemetry rates (Hz) asked for on every connection (telemetry.set_rate_<name>).
DEFAULT_RATES_HZ = {"position": 20.0, "attitude_euler": 20.0, "velocity_ned": 20.0, "gps_info": 2.0,
                    "battery": 1.0, "home": 0.5}
#: Rates are asked for again each RATES_RETRY_S until accepted, RATES_TRIES times per connection.
RATES_RETRY_S = 1.0
RATES_TRIES = 30
#: The GPS global origin is polled each ORIGIN_POLL_S, ORIGIN_POLLS times per connection,
#: each poll waiting ORIGIN_TIMEOUT_S for the answer.
ORIGIN_POLL_S = 1.0
ORIGIN_POLLS = 30
ORIGIN_TIMEOUT_S = 5.0


def rates_policy() -> Policy:
    return backoff(RATES_RETRY_S, 1.0, RATES_RETRY_S, max_attempts=RATES_TRIES - 1)


def origin_policy() -> Policy:
    return backoff(ORIGIN_POLL_S, 1.0, ORIGIN_POLL_S, max_attempts=ORIGIN_POLLS - 1)


class RatesNotAccepted(AutopilotError):
    """The vehicle did not accept some telemetry rates (it may still be booting)."""


class LinkRequests:
    """The rate requests and origin polls of the current link; :meth:`restart` on each new one.

    ``on_change`` is called when an answer changed the state (publish it);
    ``stats["rates_failed"]`` counts refused rate requests."""

    def __init__(self, session: Session, telemetry: MavsdkTelemetry, rates_hz: dict[str, float],
                 stats: dict[str, int], on_change: Callable[[], None]) -> None:
        self.rates_hz = rates_hz
        self.rates_policy = rates_policy()
        self.origin_policy = origin_policy()
        self._session = session
        self._telemetry = telemetry
        self._stats = stats
        self._on_change = on_change
        self._rates: Supervisor | None = None
        self._tasks: list[asyncio.Task] = []

    def problems(self) -> list[str]:
        d = self._rates.describe() if self._rates is not None else ""
        return [d] if d else []

    def restart(self, url: str) -> None:
        """Ask the (new) link for the rates and poll its EKF origin, from the start."""
        self.cancel()
        self._rates = Supervisor(f"MAVSDK telemetry rates on {url}", self.rates_policy)
        self._tasks = [asyncio.create_task(self._ask_rates(self._rates), name="mavsdk-rates")]
        if self._session.is_ardupilot:
            self._tasks.append(asyncio.create_task(self._poll_origin(), name="mavsdk-origin"))

    def cancel(self) -> list[asyncio.Task]:
        """Cancel the running requests; the cancelled tasks."""
        tasks, self._tasks = self._tasks, []
        for task in tasks:
            task.cancel()
        return tasks

    async def close(self) -> None:
        for task in self.cancel():
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task

    async def _ask_rates(self, sup: Supervisor) -> None:
        pending = dict(self.rates_hz)
        tel = self._session.plugins.telemetry

        async def attempt() -> None:
            for name, hz in list(pending.items()):
                try:
                    await asyncio.shield(self._session.requests.track(getattr(tel, f"set_rate_{name}")(hz)))
                    pending.pop(name)
                except Exception as exc:  # MAVSDK TelemetryError: the vehicle may be booting
                    self._stats["rates_failed"] += 1
                    log.debug("set_rate_%s(%s): %s", name, hz, exc)
            if pending:
                raise RatesNotAccepted(f"rates not accepted: {sorted(pending)}")

        with contextlib.suppress(GaveUp):  # logged at ERROR; problems() reports it
            await supervise(sup, attempt, retry_on=(RatesNotAccepted,), log=log)

    async def _poll_origin(self) -> None:
        tel = self._session.plugins.telemetry
        attempt = 0
        while True:
            try:
                await asyncio.wait_for(asyncio.shield(self._session.requests.track(tel.get_gps_global_origin())),
                                       ORIGIN_TIMEOUT_S)
            except Exception as exc:  # not known yet (EKF has no GPS), or unsupported
                attempt += 1
                delay = self.origin_policy(attempt, exc)
                if delay is None:
                    log.info("GPS global origin unknown after %d polls (%s)", attempt, exc)
                    return
                log.debug("gps global origin: %s", exc)
                await asyncio.sleep(delay)
                continue
            if self._telemetry.on_origin():
                self._on_change()
            return
