"""The agent's UavStatus (``skynet/{site}/uav/{id}/status``, 1-2 Hz, reliable).

Its ``health`` text is "ok", or every current problem joined by "; ": the
failsafe rules' reasons, a capture stopped by a full photo queue, and the
supervised tasks that are retrying or gave up (skynet.lifecycle
``Lifecycle.problems()``, e.g. "forwarder retrying (failure 3): OSError: ...").
"""

from __future__ import annotations

from collections.abc import Iterable

from skynet import messages

from .forwarder import Forwarder, PhotoQueue
from .photos import Photos
from .policy import FlightPolicy

HEALTH_MAX_CHARS = 256  # UavStatus.health length limit (wire schema)
STARTING = "starting"


def health_text(failsafe_reasons: Iterable[str], photo_note: str, problems: Iterable[str]) -> str:
    """The health line: "ok" or the problems, most urgent (failsafe) first, cut to the wire limit."""
    notes = [*failsafe_reasons, *([photo_note] if photo_note else []), *problems]
    return ("; ".join(notes) if notes else "ok")[:HEALTH_MAX_CHARS]


def uav_status(header: dict, uav_id: int, policy: FlightPolicy | None, *, health: str, drops: int,
               queue: PhotoQueue | None, photos: Photos | None, forwarder: Forwarder | None) -> messages.UavStatus:
    """One UavStatus from the flight policy, the photo path and the health line
    (before the plan is known, ``policy`` is None: PREFLIGHT, nothing flown)."""
    phase = policy.phase if policy is not None else messages.Phase.PREFLIGHT
    return messages.UavStatus(
        **header, uav_id=uav_id, phase=phase, formation_err_m=float(policy.err_m if policy else 0.0),
        c_i=policy.c_i if policy else 1, health=health[:HEALTH_MAX_CHARS],
        photo_queue=len(queue) if queue is not None else 0, photo_queue_bytes=queue.bytes if queue is not None else 0,
        drops=drops, capture_enabled=photos.capture_enabled if photos is not None else True,
        mission_id=policy.plan.mission_id if policy else "", at_slot=policy.at_slot if policy else False,
        progress_s=float(policy.s) if policy else 0.0, photos_captured=photos.captured if photos is not None else 0,
        photos_acked=forwarder.acked if forwarder is not None else 0)
