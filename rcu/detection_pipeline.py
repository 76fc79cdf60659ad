"""Detection of stored photos, their Detection messages and ``STORE/defects.json``.

One detection thread takes stored photos in arrival order from a bounded
in-memory queue. When the queue is full a photo is only left pending in the
store; photos stored but not yet detected (overflow, or a previous run
stopped before it got to them) are picked up from the store when the queue
runs dry, and at start. Each result is indexed (rcu.detection_index and the
photo store's own index), published as a Detection on
``skynet/{site}/rcu/detection/{uav}/{seq}``, and the merged defects
(rcu.findings.merge across overlapping photos) are written to
``STORE/defects.json``. At stop the backlog is drained for a bounded time;
what is left stays pending in the store for the next start.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import logging
import pathlib
from collections.abc import Callable
from typing import Any

from skynet import keys, messages
from skynet.fsio import atomic_write
from skynet.mcaplog import LogLevel
from skynet.site import Site

from .config import DetectConfig
from .detect import detect_photo
from .detection_index import INDEX_NAME, DetectionIndex
from .findings import Found, merge
from .journal import Journal
from .photo_intake import PhotoIntake

log = logging.getLogger("rcu")

#: the merged defects' file name in the store
DEFECTS_NAME = "defects.json"
#: the most defects one Detection message carries (its wire limit)
DETECTION_MAX_DEFECTS = 1024

#: publish(key, payload): put a Detection on the mesh
Publish = Callable[[str, bytes], None]


class DetectionPipeline:
    """Photos -> detections for ``site`` (None: detection is off, nothing is queued)."""

    def __init__(self, cfg: DetectConfig, site_name: str, mission_id: str, site: Site | None,
                 store_dir: pathlib.Path, intake: PhotoIntake, journal: Journal) -> None:
        self.cfg = cfg
        self.site_name = site_name
        self.mission_id = mission_id
        self.site = site
        self.store_dir = store_dir
        self.intake = intake
        self.journal = journal
        self.enabled = cfg.enabled and site is not None
        self.index = DetectionIndex(store_dir / INDEX_NAME)
        self.publish: Publish | None = None
        self._det = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="rcu-detect")
        self._queue: asyncio.Queue[messages.Photo] = asyncio.Queue(cfg.queue_max)
        self._queued: set[str] = set()
        self._rescan = True   # look for stored-but-undetected photos when the queue runs dry
        self._running = False

    async def _on_det_thread(self, fn: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._det, fn, *args)

    def rescan(self) -> None:
        """Look in the store again when the queue runs dry (after an overflow or a crash)."""
        self._rescan = True

    def enqueue(self, photo: messages.Photo) -> None:
        """Queue a newly stored photo; when the queue is full it waits in the store."""
        if not self.enabled or photo.photo_id in self._queued:
            return
        try:
            self._queue.put_nowait(photo)
            self._queued.add(photo.photo_id)
        except asyncio.QueueFull:  # it is in the store: picked up when the queue runs dry
            self.journal.n.overflowed += 1
            self._rescan = True

    async def run(self) -> None:
        """Detect queued photos until cancelled (returns at once when detection is off)."""
        if not self.enabled:
            return
        self._running = True
        try:
            while True:
                if self._queue.empty() and self._rescan:
                    self._rescan = False
                    await self._refill()
                photo = await self._queue.get()
                try:
                    await self._detect_one(photo)
                finally:
                    self._queued.discard(photo.photo_id)
                    self._queue.task_done()
        finally:
            self._running = False

    async def _refill(self) -> None:
        """Queue stored photos that have no detection yet, in arrival order."""
        ids = await self.intake.photo_ids()
        done = await self._on_det_thread(self.index.done)
        todo = [i for i in ids if i not in done and i not in self._queued]
        if todo:
            self.journal.log(LogLevel.INFO, f"{len(todo)} stored photos without detection: queued")
        for pid in todo:
            if self._queue.full():
                self._rescan = True
                return
            try:
                photo = await self.intake.load(pid)
            except Exception as exc:  # one unreadable photo must not stop the others
                self.journal.log(LogLevel.ERROR, f"{pid}: cannot read back from the store: {exc}")
                continue
            self._queued.add(pid)
            self._queue.put_nowait(photo)

    async def _detect_one(self, photo: messages.Photo) -> None:
        try:
            found = await self._on_det_thread(self._detect_and_index, photo)
        except Exception as exc:  # a bad photo for detection must not stop the others
            self.journal.n.detect_errors += 1
            self.journal.log(LogLevel.WARNING,
                             f"{photo.photo_id}: detection failed: {type(exc).__name__}: {exc}")
            try:
                await self._on_det_thread(self.index.add, photo.photo_id, photo.uav_id, photo.photo_seq,
                                          [], f"{type(exc).__name__}: {exc}")
            except Exception as exc2:  # the photo is detected again at the next start
                log.warning("%s: failure not indexed: %s", photo.photo_id, exc2)
            return
        self.journal.n.detected += 1
        self.journal.n.defects += len(found)
        det = messages.Detection(**self.journal.header(), photo_id=photo.photo_id, uav_id=photo.uav_id,
                                 photo_seq=photo.photo_seq,
                                 defects=tuple(f.defect for f in found[:DETECTION_MAX_DEFECTS]))
        data = det.encode()
        key = keys.detection(self.site_name, photo.uav_id, photo.photo_seq)
        self.journal.raw(key, data, det.t_ns)
        if self.journal.mcap is not None:  # boxes over the photo, defects in the 3D scene
            self.journal.defects.add(self.journal.mcap, photo, list(det.defects))
        try:
            if self.publish is not None:
                self.publish(key, data)
        except Exception as exc:  # the mesh is closing: the result is indexed anyway
            log.warning("detection of %s not published: %s", photo.photo_id, exc)
        if found:
            self.journal.log(LogLevel.INFO, f"{photo.photo_id}: {len(found)} defects "
                                            + ", ".join(f.defect.kind for f in found))
            await self.write_defects()

    def _detect_and_index(self, photo: messages.Photo) -> list[Found]:
        found = detect_photo(photo, self.site)
        self.intake.store.record_detections(photo.photo_id, [f.defect for f in found])  # the store's index
        self.index.add(photo.photo_id, photo.uav_id, photo.photo_seq, found)           # ours: done, partial
        return found

    async def write_defects(self) -> None:
        """``STORE/defects.json``: the merged defects so far."""
        await self._on_det_thread(self._write_defects_sync)

    def _write_defects_sync(self) -> None:
        found = self.index.found()
        merged = merge(found, link_m=self.cfg.merge_link_m)
        doc = {"version": 1, "frame": "site ENU, m", "mission_id": self.mission_id,
               "detections": len(found),
               "defects": [{"kind": m.kind, "pos_enu_m": list(m.pos_enu_m), "size_m": m.size_m,
                            "score": m.score, "photo_ids": list(m.photo_ids)} for m in merged]}
        atomic_write(self.store_dir / DEFECTS_NAME, json.dumps(doc, indent=1).encode())

    async def drain(self, timeout_s: float) -> None:
        """Let :meth:`run` finish what is queued, at most ``timeout_s``; photos
        left over stay pending in the store for the next start."""
        if not self._running:
            return
        try:
            await asyncio.wait_for(self._queue.join(), timeout_s)
        except TimeoutError:
            self.journal.log(LogLevel.WARNING, f"{self._queue.qsize()} photos still waiting for detection: "
                                               "left pending in the store")

    async def close(self) -> None:
        """Write defects.json a last time, end the detection thread, close the index."""
        try:
            await self.write_defects()
        except Exception as exc:  # at exit: the index keeps every detection, the file is rewritten next run
            log.warning("defects.json not written at stop: %s", exc)
        self._det.shutdown(wait=True, cancel_futures=True)
        self.index.close()
