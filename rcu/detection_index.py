"""``STORE/detections.sqlite``: which stored photos were detected, and what was found.

One row per detected photo with its defects as a JSON list of {kind,
bbox_px, pos_enu_m, size_m, score, partial, view_cos}: the photo store's
own index keeps the wire Defects, this one also keeps what merging views
needs (partial, the view angle), so a restarted RCU merges as the first run
did. A row without view_cos reads as 1.0, a head-on view.
"""

from __future__ import annotations

import json
import pathlib
import sqlite3
import threading
import time

from skynet import messages

from .findings import Found

#: the index's file name in the store
INDEX_NAME = "detections.sqlite"


class DetectionIndex:
    """The index at ``path``; used from the detection thread (and at start)."""

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS detection (photo_id TEXT PRIMARY KEY, uav_id INTEGER, "
            "photo_seq INTEGER, t_ns INTEGER, n INTEGER, defects TEXT, error TEXT)")
        self._lock = threading.Lock()

    def done(self) -> set[str]:
        """The photo ids that have a row (detected, or failed with an error)."""
        with self._lock:
            return {r[0] for r in self._db.execute("SELECT photo_id FROM detection")}

    def add(self, photo_id: str, uav_id: int, photo_seq: int, found: list[Found], error: str = "") -> None:
        rows = [{"kind": f.defect.kind, "bbox_px": list(f.defect.bbox_px),
                 "pos_enu_m": list(f.defect.pos_enu_m), "size_m": f.defect.size_m,
                 "score": f.defect.score, "partial": f.partial, "view_cos": f.view_cos} for f in found]
        with self._lock:
            self._db.execute("INSERT OR REPLACE INTO detection VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (photo_id, uav_id, photo_seq, time.time_ns(), len(rows), json.dumps(rows), error))

    def found(self) -> list[Found]:
        """Every indexed detection, in insertion order."""
        out = []
        with self._lock:
            rows = list(self._db.execute("SELECT photo_id, defects FROM detection ORDER BY rowid"))
        for pid, text in rows:
            for d in json.loads(text):
                out.append(Found(pid, messages.Defect(
                    kind=d["kind"], bbox_px=tuple(d["bbox_px"]), pos_enu_m=tuple(d["pos_enu_m"]),
                    size_m=float(d["size_m"]), score=float(d["score"])), bool(d["partial"]),
                    float(d.get("view_cos", 1.0))))
        return out

    def close(self) -> None:
        with self._lock:
            self._db.close()


def read_detections(store_dir: pathlib.Path) -> list[Found]:
    """The indexed detections of a store, [] without an index."""
    path = pathlib.Path(store_dir) / INDEX_NAME
    if not path.exists():
        return []
    idx = DetectionIndex(path)
    try:
        return idx.found()
    finally:
        idx.close()
