"""Photos of one agent: trigger -> capture -> queue.

The flight policy says which of the plan's camera triggers are due
(:meth:`Photos.fire`); the autopilot's camera reports each capture
(:meth:`Photos.run`, a supervised task), which is read and geotagged
(agent/camera) and persisted in the disk queue (agent/forwarder) for the
forwarder to send. With a companion camera (``[camera] backend =
"companion"``, agent/camera_companion) the agent takes each frame itself
and geotags it from its own telemetry instead. When the queue's byte budget or the disk is full,
capture stops (nothing already queued is dropped; the JPEG stays on the
camera) and resumes once the acknowledged photos free half the budget.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from skynet import frames, messages
from skynet.mcaplog import McapLog

from .autopilot.base import AutopilotError, PhotoCaptured
from .camera import photo_from_capture
from .camera_companion import CompanionCamera, photo_from_frame
from .camera_sources import Frame, FrameRequest
from .config import PhotoConfig
from .drone_log import log_photo
from .forwarder import PhotoQueue, QueueFull

log = logging.getLogger("agent.photos")

#: capture resumes once the queue holds less than this fraction of its byte budget
RESUME_FILL = 0.5
CAPTURE_STOPPED = "photo queue full: capture stopped"


class Photos:
    """Camera triggers, captures and the disk queue of one UAV."""

    def __init__(self, cfg: PhotoConfig, queue: PhotoQueue, ap, *, uav_id: int, mission_id: str, flight: str,
                 origin: frames.Origin, header: Callable[[], dict],
                 attitude: Callable[[], tuple[float, float, float]], changed: Callable[[], None],
                 mcap: McapLog | None = None, event: Callable[..., None] | None = None,
                 companion: CompanionCamera | None = None) -> None:
        self.cfg = cfg
        self.companion = companion        # None: the autopilot's camera takes the photos
        self.queue = queue
        self.ap = ap
        self.uav_id = uav_id
        self.mission_id = mission_id
        self.flight = flight              # this agent run's nonce in every photo_id (agent/camera)
        self.origin = origin
        self.header = header
        self.attitude = attitude
        self.changed = changed
        self.mcap = mcap
        self.event = event or (lambda topic, **fields: None)
        self.capture_enabled = cfg.capture
        self.stopped_note = ""
        self.index = 0
        self.captured = 0
        self.pending: dict[int, int] = {}   # camera index -> trigger ordinal

    def note(self) -> str:
        """Health text while capture is stopped by a full queue (empty otherwise)."""
        if self.cfg.capture and not self.capture_enabled:
            return self.stopped_note or CAPTURE_STOPPED
        return ""

    async def fire(self, ordinals: list[int]) -> None:
        """Trigger the camera for each due trigger (1-based ordinals in the plan's list)."""
        for ordinal in ordinals:
            if not self.capture_enabled:
                self.event("camera", skipped=ordinal, reason="capture stopped: queue full")
                continue
            self.index += 1
            if self.companion is not None:
                problem = self.companion.trigger(self.index, ordinal)
                if problem is not None:
                    log.warning("camera trigger %d skipped: %s", self.index, problem)
                    self.event("camera", trigger=self.index, error=problem)
                continue
            self.pending[self.index] = ordinal
            try:
                await self.ap.trigger_camera(self.index)
            except AutopilotError as exc:
                log.warning("camera trigger %d refused: %s", self.index, exc)
                self.event("camera", trigger=self.index, error=str(exc))

    async def run(self) -> None:
        """Queue every capture the camera reports (runs until cancelled)."""
        if self.companion is not None:
            await self.companion.run(self.on_frame, self._missed)
            return
        async for cap in self.ap.photos():
            await self.on_capture(cap)

    def _missed(self, req: FrameRequest, reason: str) -> None:
        log.warning("camera trigger %d: no photo: %s", req.index, reason)
        self.event("camera", trigger=req.index, error=reason)

    async def on_frame(self, req: FrameRequest, frame: Frame) -> None:
        """Queue a companion camera's frame, geotagged with the pose of its trigger."""
        photo = photo_from_frame(req, frame, self.companion.lens, uav_id=self.uav_id, mission_id=self.mission_id,
                                 flight=self.flight, header=self.header())
        await self._enqueue(photo, frame.origin)

    def _stop_capture(self, note: str) -> None:
        self.capture_enabled = False
        self.stopped_note = note
        self.changed()

    async def on_capture(self, cap: PhotoCaptured) -> None:
        self.pending.pop(cap.index, None)
        if not cap.ok:
            self.event("camera", index=cap.index, error="capture failed")
            return
        try:
            photo = await asyncio.to_thread(
                photo_from_capture, cap, uav_id=self.uav_id, mission_id=self.mission_id, flight=self.flight,
                origin=self.origin, header=self.header(), att_rpy_rad=self.attitude())
        except (OSError, ValueError) as exc:
            log.error("photo %d (%s) unreadable: %s", cap.index, cap.file_url, exc)
            self.event("camera", index=cap.index, error=f"unreadable: {exc}", file=cap.file_url)
            return
        await self._enqueue(photo, cap.file_url)

    async def _enqueue(self, photo: messages.Photo, where: str) -> None:
        """Persist ``photo`` in the disk queue; ``where`` names the image at its source (for logs)."""
        data = photo.encode()
        try:
            await asyncio.to_thread(self.queue.put, data)
        except QueueFull as exc:
            # capture stops; the JPEG stays where the camera wrote it
            log.error("%s; %s kept on the camera", exc, where)
            self.event("camera", index=photo.photo_seq, error="queue full", kept=where)
            self._stop_capture(f"{CAPTURE_STOPPED} ({exc})")
            return
        if not self.queue.has_room(len(data)):
            self._stop_capture(CAPTURE_STOPPED)
        self.captured += 1
        self.event("photo", photo_id=photo.photo_id, bytes=len(data), queued=len(self.queue))
        if self.mcap is not None:
            log_photo(self.mcap, photo)

    def on_ack(self, ack: messages.PhotoAck, latency_s: float) -> None:
        """The RCU stored a photo: resume capture once the queue has drained enough."""
        self.event("photo_ack", photo_id=ack.photo_id, duplicate=ack.duplicate, latency_s=latency_s)
        if (not self.capture_enabled and self.cfg.capture
                and self.queue.bytes < RESUME_FILL * self.queue.budget_bytes):
            self.capture_enabled = True
            self.stopped_note = ""
