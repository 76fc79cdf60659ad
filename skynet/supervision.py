"""Supervision policies: whether and when to try again after a failure.

After Skybrush's flockwave-conn: a retry loop never decides for itself. It
asks a policy function ``policy(attempt, error) -> delay_s | None`` (attempt
counts from 1 for the first failure): a number is the delay before the next
try, None gives up. :func:`supervise` runs one piece of work under a policy;
its :class:`Supervisor` holds the state (running, retrying, gave up) with the
last error, which a process publishes in its status. Giving up is logged as
an ERROR and raised as :class:`GaveUp`, never silent.

Used by every retry loop of SkyNet: the autopilot link, the RCU's connection
to the gateway, the photo forwarder and the camera.
"""

from __future__ import annotations

import asyncio
import dataclasses
import enum
import logging
import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

T = TypeVar("T")

#: policy(attempt, error) -> the delay in seconds before the next try, or None to give up.
Policy = Callable[[int, BaseException], float | None]


class GaveUp(RuntimeError):
    """A supervised task failed and its policy gave up; ``__cause__`` is the last error."""


_MAX_EXPONENT = 64   # 2 ** 64 times any first delay is beyond any cap


def backoff(first_s: float = 0.25, factor: float = 2.0, max_s: float = 5.0,
            max_attempts: int | None = None) -> Policy:
    """Exponential backoff: ``first_s``, ``first_s·factor``, ... capped at
    ``max_s``; gives up after ``max_attempts`` failures (None: never)."""
    if first_s < 0 or factor < 1 or max_s < first_s:
        raise ValueError(f"backoff: need 0 <= first_s <= max_s and factor >= 1, got "
                         f"first_s={first_s} factor={factor} max_s={max_s}")

    def policy(attempt: int, error: BaseException) -> float | None:
        if max_attempts is not None and attempt > max_attempts:
            return None
        # the exponent is capped: factor ** 1024 overflows a float after hours of failures
        return min(first_s * factor ** min(attempt - 1, _MAX_EXPONENT), max_s)

    return policy


def never() -> Policy:
    """Do not retry: the first failure gives up."""
    return lambda attempt, error: None


class SupervisorState(enum.Enum):
    RUNNING = "running"
    RETRYING = "retrying"
    GAVE_UP = "gave_up"
    DONE = "done"


@dataclasses.dataclass(slots=True)
class Supervisor:
    """The state of one supervised piece of work, for status and logs."""

    name: str
    policy: Policy
    #: a run that lasted this long (s) before failing was healthy: the attempt count restarts
    healthy_after_s: float = 30.0
    state: SupervisorState = SupervisorState.RUNNING
    attempts: int = 0
    failures: int = 0
    last_error: str = ""

    @property
    def failed(self) -> bool:
        return self.state in (SupervisorState.RETRYING, SupervisorState.GAVE_UP)

    def describe(self) -> str:
        """One line for a status message, empty when all is well."""
        if self.state is SupervisorState.GAVE_UP:
            return f"{self.name} gave up after {self.attempts} failures: {self.last_error}"
        if self.state is SupervisorState.RETRYING:
            return f"{self.name} retrying (failure {self.attempts}): {self.last_error}"
        return ""

    def failure(self, error: BaseException, ran_s: float) -> float | None:
        """Record a failure after a run of ``ran_s`` seconds; the delay before the next try, or None."""
        if ran_s >= self.healthy_after_s:
            self.attempts = 0
        self.attempts += 1
        self.failures += 1
        self.last_error = f"{type(error).__name__}: {error}"
        delay = self.policy(self.attempts, error)
        self.state = SupervisorState.GAVE_UP if delay is None else SupervisorState.RETRYING
        return delay


async def supervise(sup: Supervisor, work: Callable[[], Awaitable[T]], *,
                    retry_on: tuple[type[BaseException], ...] = (Exception,),
                    log: logging.Logger | None = None,
                    on_change: Callable[[Supervisor], None] | None = None) -> T:
    """Run ``work()`` until it returns, retrying a failure in ``retry_on`` after
    the delay ``sup.policy`` gives. Returns work's result; raises GaveUp (from
    the last error) when the policy gives up. Other exceptions and
    cancellation pass through untouched."""
    log = log or logging.getLogger(__name__)
    while True:
        started = time.monotonic()
        sup.state = SupervisorState.RUNNING
        try:
            result = await work()
        except retry_on as exc:
            delay = sup.failure(exc, time.monotonic() - started)
            if on_change is not None:
                on_change(sup)
            if delay is None:
                log.error("%s: giving up after %d failures: %s", sup.name, sup.attempts, sup.last_error)
                raise GaveUp(sup.describe()) from exc
            log.warning("%s failed (%s); retrying in %.2f s", sup.name, sup.last_error, delay)
            await asyncio.sleep(delay)
            continue
        sup.state = SupervisorState.DONE
        if on_change is not None:
            on_change(sup)
        return result
