"""The RCU's photo store: content-addressed JPEGs plus an SQLite index.

Layout of a store directory::

    objects/ab/cd/abcd...(sha256).jpg    the JPEG bytes, named by their hash
    index.sqlite                         photo metadata, detections (WAL, synchronous=FULL)

:meth:`PhotoStore.put` is idempotent by ``photo_id``: the same photo twice
is stored once (the second call reports ``duplicate``). The same id with
other bytes is a ``conflict``: the first photo stays, the second is not
stored (``stored`` false, so its sender keeps it rather than lose it). It returns only
after the JPEG is durable (written to a temporary file, fsync, rename,
fsync of the directory) and the index row is committed, so an
acknowledgement built from its result (:meth:`StoreResult.ack`) never
promises a photo a crash could lose. A crash between the two leaves an
unreferenced file (reported by :meth:`PhotoStore.verify`, harmless: the
sender was not acknowledged and sends again). Reopening the same
directory continues where the last process stopped.

Thread safety: one connection guarded by a lock; blocking calls, meant for
one intake thread (rcu/photo_intake.py), but safe from several.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

from skynet import messages
from skynet.fsio import atomic_write, fsync_dir, fsync_file

#: 2: the photo's altitude column is named by its datum (alt_amsl_m); a version-1 index is
#: migrated in place on open (one column rename, in one transaction).
SCHEMA_VERSION = 2
#: an existing object file is hashed in reads of this size (a photo is at most 32 MiB)
HASH_CHUNK_BYTES = 1 << 20

_PHOTO_COLUMNS = (
    "photo_id", "sender", "seq", "t_ns", "uav_id", "photo_seq", "mission_id", "capture_t_ns", "received_t_ns",
    "lat_deg", "lon_deg", "alt_amsl_m", "pos_e_m", "pos_n_m", "pos_u_m", "roll_rad", "pitch_rad", "yaw_rad",
    "cam_e_m", "cam_n_m", "cam_u_m", "cam_qx", "cam_qy", "cam_qz", "cam_qw", "fx_px", "fy_px", "cx_px", "cy_px",
    "width", "height", "sha256", "size_bytes")

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS photo (
    n INTEGER PRIMARY KEY AUTOINCREMENT,
    {", ".join(c + (" TEXT NOT NULL UNIQUE" if c == "photo_id" else "") for c in _PHOTO_COLUMNS)}
);
CREATE INDEX IF NOT EXISTS photo_mission ON photo (mission_id, uav_id);
CREATE INDEX IF NOT EXISTS photo_sha ON photo (sha256);
CREATE TABLE IF NOT EXISTS detection (
    photo_id TEXT NOT NULL, idx INTEGER NOT NULL, kind TEXT NOT NULL,
    x0_px REAL, y0_px REAL, x1_px REAL, y1_px REAL, e_m REAL, n_m REAL, u_m REAL, size_m REAL, score REAL,
    PRIMARY KEY (photo_id, idx)
);
"""


class StoreError(RuntimeError):
    """The store could not write or read (disk full, corrupt index...)."""


@dataclasses.dataclass(frozen=True, slots=True)
class StoreResult:
    """The outcome of :meth:`PhotoStore.put`. ``stored``: the photo is in the
    store (now or from before); ``duplicate``: it was already; ``conflict``:
    an earlier photo with this id has other bytes (the earlier one is kept,
    this one is not stored; ``sha256`` and ``path`` are the earlier one's);
    ``path``: the JPEG file."""

    photo_id: str
    stored: bool
    duplicate: bool
    sha256: str
    path: pathlib.Path
    conflict: bool = False
    message: str = ""

    def ack(self, sender: str, seq: int, t_ns: int | None = None) -> messages.PhotoAck:
        """The PhotoAck reply for this result."""
        return messages.PhotoAck(sender=sender, seq=seq, t_ns=time.time_ns() if t_ns is None else t_ns,
                                 photo_id=self.photo_id, stored=self.stored, duplicate=self.duplicate,
                                 sha256=self.sha256, message=self.message[:512])


@dataclasses.dataclass(frozen=True, slots=True)
class PhotoRecord:
    """One index row: where and when a photo was taken, its camera pose
    (site ENU m, quaternion x, y, z, w camera -> ENU, intrinsics px) and file."""

    n: int
    photo_id: str
    uav_id: int
    photo_seq: int
    mission_id: str
    capture_t_ns: int
    received_t_ns: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    pos_enu_m: tuple[float, float, float]
    att_rpy_rad: tuple[float, float, float]
    cam_pos_enu_m: tuple[float, float, float]
    cam_quat_xyzw: tuple[float, float, float, float]
    intrinsics: tuple[float, float, float, float]
    width: int
    height: int
    sha256: str
    size_bytes: int


@dataclasses.dataclass(frozen=True, slots=True)
class VerifyReport:
    """What :meth:`PhotoStore.verify` found: index rows whose file is missing
    or has other bytes, files no row refers to, leftover temporary files."""

    photos: int
    files: int
    missing: tuple[str, ...]
    corrupt: tuple[str, ...]
    orphans: tuple[str, ...]
    temporaries: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not (self.missing or self.corrupt)


def _migrate(db: sqlite3.Connection) -> None:
    """Bring an older index to SCHEMA_VERSION in place, keeping every row."""
    has_meta = db.execute("SELECT name FROM sqlite_master WHERE type='table' AND name='meta'").fetchone()
    if not has_meta:
        return                                        # a new store
    row = db.execute("SELECT value FROM meta WHERE key='schema'").fetchone()
    if row is None or row[0] != "1":
        return
    db.execute("BEGIN IMMEDIATE")
    try:
        db.execute("ALTER TABLE photo RENAME COLUMN alt_m TO alt_amsl_m")
        db.execute("UPDATE meta SET value='2' WHERE key='schema'")
        db.execute("COMMIT")
    except sqlite3.Error:
        db.execute("ROLLBACK")
        raise


class PhotoStore:
    """Content-addressed photo store with an SQLite index in ``root``."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = pathlib.Path(root)
        self.objects = self.root / "objects"
        self._lock = threading.Lock()
        try:
            new_root = not self.root.exists()
            self.objects.mkdir(parents=True, exist_ok=True)
            if new_root:
                fsync_dir(self.root.parent)
            self._db = sqlite3.connect(str(self.root / "index.sqlite"), check_same_thread=False,
                                       isolation_level=None, timeout=30.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            _migrate(self._db)
            self._db.executescript(_SCHEMA)
            self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            v = self._db.execute("SELECT value FROM meta WHERE key='schema'").fetchone()[0]
        except (OSError, sqlite3.Error) as exc:
            raise StoreError(f"cannot open photo store {self.root}: {exc}") from exc
        if v != str(SCHEMA_VERSION):
            raise StoreError(f"{self.root}: index schema {v}, this code reads {SCHEMA_VERSION}")

    # ---- paths ----------------------------------------------------------

    def path_of(self, sha256: str) -> pathlib.Path:
        return self.objects / sha256[:2] / sha256[2:4] / f"{sha256}.jpg"

    def _write_object(self, sha: str, data: bytes) -> pathlib.Path:
        """The durable file of ``data`` (named ``sha``). An existing file is
        trusted only when its bytes hash to ``sha`` (then it is fsynced with
        its directory: a crash may have cut its first write short of that);
        one with other bytes (corruption) is replaced atomically."""
        path = self.path_of(sha)
        if _file_sha256(path) == sha:
            fsync_file(path)
            fsync_dir(path.parent)
            return path
        created = []
        for d in (path.parent.parent, path.parent):
            if not d.exists():
                d.mkdir(exist_ok=True)
                created.append(d)
        atomic_write(path, data)
        for d in reversed(created):               # make the new directories' entries durable too
            fsync_dir(d.parent)
        return path

    # ---- writing --------------------------------------------------------

    def put(self, photo: messages.Photo, received_t_ns: int | None = None) -> StoreResult:
        """Store ``photo`` durably (file fsynced, index committed), once per photo_id."""
        sha = hashlib.sha256(photo.jpeg).hexdigest()
        with self._lock:
            try:
                row = self._db.execute("SELECT sha256 FROM photo WHERE photo_id=?", (photo.photo_id,)).fetchone()
                if row is not None:
                    old = row[0]
                    if old != sha:
                        return StoreResult(photo.photo_id, False, False, old, self.path_of(old), conflict=True,
                                           message=f"conflict: photo id already stored with other content "
                                                   f"(sha256 {old}); this one (sha256 {sha}) is not stored")
                    # a duplicate whose file was lost (disk trouble) heals from the resent bytes
                    return StoreResult(photo.photo_id, True, True, sha, self._write_object(sha, photo.jpeg))
                path = self._write_object(sha, photo.jpeg)
                vals = (photo.photo_id, photo.sender, photo.seq, photo.t_ns, photo.uav_id, photo.photo_seq,
                        photo.mission_id, photo.capture_t_ns,
                        time.time_ns() if received_t_ns is None else int(received_t_ns),
                        photo.lat_deg, photo.lon_deg, photo.alt_amsl_m, *photo.pos_enu_m, *photo.att_rpy_rad,
                        *photo.cam_pos_enu_m, *photo.cam_quat_xyzw, *photo.intrinsics, photo.width, photo.height,
                        sha, len(photo.jpeg))
                self._db.execute("BEGIN IMMEDIATE")
                try:
                    self._db.execute(f"INSERT INTO photo ({', '.join(_PHOTO_COLUMNS)}) VALUES "
                                     f"({', '.join('?' * len(_PHOTO_COLUMNS))})", vals)
                    self._db.execute("COMMIT")
                except BaseException:
                    self._db.execute("ROLLBACK")
                    raise
            except (OSError, sqlite3.Error) as exc:
                raise StoreError(f"cannot store photo {photo.photo_id}: {exc}") from exc
        return StoreResult(photo.photo_id, True, False, sha, path)

    store = put

    def record_detections(self, photo_id: str, defects: Sequence[messages.Defect]) -> None:
        """Index the defects found in a stored photo (replacing earlier ones)."""
        rows = [(photo_id, i, d.kind, *d.bbox_px, *d.pos_enu_m, d.size_m, d.score) for i, d in enumerate(defects)]
        with self._lock:
            try:
                self._db.execute("BEGIN IMMEDIATE")
                self._db.execute("DELETE FROM detection WHERE photo_id=?", (photo_id,))
                self._db.executemany("INSERT INTO detection VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
                self._db.execute("COMMIT")
            except sqlite3.Error as exc:
                self._db.execute("ROLLBACK")
                raise StoreError(f"cannot index detections of {photo_id}: {exc}") from exc

    # ---- reading --------------------------------------------------------

    def _rows(self, sql: str, args: Sequence[Any] = ()) -> list[tuple]:
        with self._lock:
            try:
                return list(self._db.execute(sql, args))
            except sqlite3.Error as exc:
                raise StoreError(f"index read failed: {exc}") from exc

    def __contains__(self, photo_id: object) -> bool:
        return bool(self._rows("SELECT 1 FROM photo WHERE photo_id=?", (photo_id,)))

    def count(self) -> int:
        return int(self._rows("SELECT COUNT(*) FROM photo")[0][0])

    __len__ = count

    def photo_ids(self, mission_id: str | None = None) -> list[str]:
        """Stored photo ids in arrival order (optionally of one mission)."""
        if mission_id is None:
            return [r[0] for r in self._rows("SELECT photo_id FROM photo ORDER BY n")]
        return [r[0] for r in self._rows("SELECT photo_id FROM photo WHERE mission_id=? ORDER BY n", (mission_id,))]

    def record(self, photo_id: str) -> PhotoRecord:
        rows = self._rows(f"SELECT n, {', '.join(_PHOTO_COLUMNS)} FROM photo WHERE photo_id=?", (photo_id,))
        if not rows:
            raise KeyError(photo_id)
        return _record(rows[0])

    def records(self, mission_id: str | None = None) -> Iterator[PhotoRecord]:
        where, args = ("WHERE mission_id=?", (mission_id,)) if mission_id is not None else ("", ())
        for r in self._rows(f"SELECT n, {', '.join(_PHOTO_COLUMNS)} FROM photo {where} ORDER BY n", args):
            yield _record(r)

    def jpeg(self, photo_id: str) -> bytes:
        return self.path_of(self.record(photo_id).sha256).read_bytes()

    def get(self, photo_id: str) -> messages.Photo:
        """The stored photo as the Photo message it arrived in."""
        rows = self._rows(f"SELECT {', '.join(_PHOTO_COLUMNS)} FROM photo WHERE photo_id=?", (photo_id,))
        if not rows:
            raise KeyError(photo_id)
        c = dict(zip(_PHOTO_COLUMNS, rows[0]))
        try:
            data = self.path_of(c["sha256"]).read_bytes()
        except OSError as exc:
            raise StoreError(f"photo {photo_id}: file missing ({exc})") from exc
        return messages.Photo(
            sender=c["sender"], seq=c["seq"], t_ns=c["t_ns"], uav_id=c["uav_id"], photo_seq=c["photo_seq"],
            photo_id=c["photo_id"], mission_id=c["mission_id"], capture_t_ns=c["capture_t_ns"],
            lat_deg=c["lat_deg"], lon_deg=c["lon_deg"], alt_amsl_m=c["alt_amsl_m"],
            pos_enu_m=(c["pos_e_m"], c["pos_n_m"], c["pos_u_m"]),
            att_rpy_rad=(c["roll_rad"], c["pitch_rad"], c["yaw_rad"]),
            cam_pos_enu_m=(c["cam_e_m"], c["cam_n_m"], c["cam_u_m"]),
            cam_quat_xyzw=(c["cam_qx"], c["cam_qy"], c["cam_qz"], c["cam_qw"]),
            intrinsics=(c["fx_px"], c["fy_px"], c["cx_px"], c["cy_px"]), width=c["width"], height=c["height"],
            jpeg=data)

    def detections(self, photo_id: str | None = None) -> list[tuple[str, messages.Defect]]:
        """Indexed defects as (photo_id, Defect), in photo arrival order."""
        sql = ("SELECT d.photo_id, kind, x0_px, y0_px, x1_px, y1_px, e_m, n_m, u_m, size_m, score FROM detection d "
               "JOIN photo p ON p.photo_id = d.photo_id")
        args: tuple = ()
        if photo_id is not None:
            sql += " WHERE d.photo_id=?"
            args = (photo_id,)
        rows = self._rows(sql + " ORDER BY p.n, d.idx", args)
        return [(r[0], messages.Defect(kind=r[1], bbox_px=tuple(r[2:6]), pos_enu_m=tuple(r[6:9]), size_m=r[9],
                                       score=r[10])) for r in rows]

    # ---- consistency ----------------------------------------------------

    def verify(self, check_hashes: bool = True) -> VerifyReport:
        """Check that every index row has its file (with the right bytes when
        ``check_hashes``) and list files no row refers to."""
        rows = self._rows("SELECT photo_id, sha256, size_bytes FROM photo ORDER BY n")
        files: dict[str, pathlib.Path] = {}
        temps = []
        for p in self.objects.glob("*/*/*"):
            if p.name.endswith(".tmp"):
                temps.append(str(p))
            elif p.suffix == ".jpg":
                files[p.stem] = p
        missing, corrupt = [], []
        for pid, sha, size in rows:
            p = files.get(sha)
            if p is None:
                missing.append(pid)
            elif p.stat().st_size != size or (check_hashes and hashlib.sha256(p.read_bytes()).hexdigest() != sha):
                corrupt.append(pid)
        referenced = {sha for _, sha, _ in rows}
        orphans = tuple(sorted(str(p) for sha, p in files.items() if sha not in referenced))
        return VerifyReport(len(rows), len(files), tuple(missing), tuple(corrupt), orphans, tuple(sorted(temps)))

    def close(self) -> None:
        with self._lock:
            try:
                self._db.close()
            except sqlite3.Error:
                pass

    def __enter__(self) -> "PhotoStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _file_sha256(path: pathlib.Path) -> str | None:
    """The SHA-256 of the file at ``path`` (hex), None when there is none."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            while chunk := fh.read(HASH_CHUNK_BYTES):
                h.update(chunk)
    except FileNotFoundError:
        return None
    return h.hexdigest()


def _record(r: tuple) -> PhotoRecord:
    c = dict(zip(("n", *_PHOTO_COLUMNS), r))
    return PhotoRecord(
        c["n"], c["photo_id"], c["uav_id"], c["photo_seq"], c["mission_id"], c["capture_t_ns"], c["received_t_ns"],
        c["lat_deg"], c["lon_deg"], c["alt_amsl_m"], (c["pos_e_m"], c["pos_n_m"], c["pos_u_m"]),
        (c["roll_rad"], c["pitch_rad"], c["yaw_rad"]), (c["cam_e_m"], c["cam_n_m"], c["cam_u_m"]),
        (c["cam_qx"], c["cam_qy"], c["cam_qz"], c["cam_qw"]), (c["fx_px"], c["fy_px"], c["cx_px"], c["cy_px"]),
        c["width"], c["height"], c["sha256"], c["size_bytes"])
