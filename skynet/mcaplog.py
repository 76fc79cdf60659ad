"""Per-process MCAP log: one writer thread fed from a bounded queue.

Usage::

    with McapLog("agent-uav1.mcap", recorder="uav1") as log:
        log.raw(key, sample.payload, sample.t_ns)            # a mesh message, as JSON
        log.location_fix("/uav1/fix", t_ns, lat, lon, alt)   # foxglove.LocationFix (JSON)
        log.foxglove("/uav1/tf", t_ns, *foxglove_msgs.frame_transform(t_ns, "site", "uav1", p, q))
        log.image("/uav1/camera/image", t_ns, jpeg_bytes, "uav1_camera")
        log.log(LogLevel.INFO, "agent/uav1", "phase -> formation", t_ns)
        log.event("/uav1/agent/phase", {"phase": "formation"}, t_ns)

Every method only enqueues and returns at once: it never blocks the event
loop. When the queue is full the record is dropped and counted in
``dropped`` (a slow disk must not stall flight control). The writer thread
owns the ``mcap.writer.Writer`` (skynet.mcapwriter's, which writes the same bytes for less).

Crash safety: a chunk is closed and flushed to the OS when it holds
``chunk_bytes`` (default 1 MiB) or when its first message is
``chunk_seconds`` old (default 1 s) -- checked on every record and by a
timer when idle. A process killed with SIGKILL therefore loses at most the
chunk in progress (~1 s), and the file reads with ``mcap.stream_reader``
(or ``make_reader`` on a non-seekable stream) up to the last closed chunk.
``close()`` drains the queue and writes the summary section.

Channels: ``raw()`` logs a mesh message on the topic of
:func:`skynet.mcaptopics.mesh_topic` for this log's ``recorder`` (the mesh
key itself without one), as JSON with the message's JSON schema
(skynet.mcapjson: the msgpack is converted on the writer thread). An empty
payload is not a message and is not logged (counted in ``bad``). Foxglove
well-known messages (skynet.foxglove's schemas) use message encoding
``json`` and schema encoding ``jsonschema``; ``event()`` writes our own JSON
events on schema ``skynet.Event``. Log times (``log_time``) are the given
``t_ns`` (UTC ns); ``publish_time`` equals it.
"""

from __future__ import annotations

import base64
import collections
import functools
import json
import math
import os
import pathlib
import struct
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType

from skynet import keys, mcaptopics
from skynet.foxglove import FOXGLOVE_SCHEMAS, LogLevel
from skynet.mcapjson import dumps, mesh_json
from skynet.mcapwriter import Writer

__all__ = ["McapLog", "LogLevel", "McapLogError", "FOXGLOVE_SCHEMAS"]


class McapLogError(RuntimeError):
    """The log cannot be written (file cannot be opened, writer thread failed)."""


#: schema names of raw mesh payloads, by the key kind of skynet.keys.parse
_RAW_SCHEMAS = {"state": "skynet.UavState", "status": "skynet.UavStatus",
                "cmd": "skynet.Command", "photo": "skynet.Photo",
                "detection": "skynet.Detection", "plan": "skynet.Plan",
                "link": "skynet.Link", "alive": "skynet.Alive"}


@functools.lru_cache(maxsize=4096)
def raw_schema_name(key: str) -> str:
    """The schema name for a raw payload on mesh ``key``."""
    try:
        return _RAW_SCHEMAS.get(keys.parse(key).kind, "skynet.msgpack")
    except keys.KeyExprError:
        return "skynet.msgpack"


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _finite(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None  # JSON has no NaN


# --------------------------------------------------------------------------- the log


#: How often the writer thread takes what is queued (s): records reach the file's chunk this late at
#: most, inside chunk_seconds, and the producers never wake it. Each of its wake-ups takes the GIL
#: from the flight loop: at 0.05 s an agent's writer cost it 0.7-0.9 % of a core, at 0.25 s 0.2 %
#: and the main thread 25 fewer context switches a second (bench/agent_load.py)
POLL_S = 0.25
#: Payload bytes the queue may hold by default: three full-size photos.
DEFAULT_QUEUE_MAX_BYTES = 96 * 1024 * 1024


class _CountingFile:
    """The log file as the mcap Writer sees it: its position is what was written,
    counted here, so the writer thread sees a chunk closed without asking the OS."""

    __slots__ = ("fh", "pos")

    def __init__(self, fh: Any) -> None:
        self.fh = fh
        self.pos = fh.tell()

    def write(self, data: bytes) -> int:
        self.pos += len(data)
        return self.fh.write(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        self.fh.flush()


class McapLog:
    """An MCAP file written by one owned thread.

    ``path``: output file (parent directories are created). ``chunk_bytes``
    and ``chunk_seconds`` bound each chunk. ``queue_max`` records, and
    ``queue_max_bytes`` bytes of payload, may wait; beyond either bound records
    are dropped and counted in ``dropped`` (a flood of large payloads cannot
    grow the process's memory without bound). Counters:
    ``enqueued``, ``written`` (handed to the MCAP writer), ``flushed``
    (inside chunks already flushed to the file: what survives SIGKILL),
    ``dropped`` (queue full) and ``bad`` (records that could not be encoded,
    e.g. NaN in a JSON field).
    """

    def __init__(self, path: str | pathlib.Path, *, chunk_bytes: int = 1 << 20,
                 chunk_seconds: float = 1.0, queue_max: int = 10_000,
                 queue_max_bytes: int = DEFAULT_QUEUE_MAX_BYTES,
                 compression: str = "zstd", profile: str = "", recorder: str = "") -> None:
        if not hasattr(Writer, "flush"):  # Writer.flush ends the chunk in progress
            raise McapLogError("the installed mcap package has no Writer.flush; "
                               "upgrade mcap (1.6 works)")
        if chunk_bytes < 1024 or chunk_seconds <= 0:
            raise ValueError("chunk_bytes must be >= 1024 and chunk_seconds > 0")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}.get(compression)
        if comp is None:
            raise ValueError(f"compression {compression!r} is not zstd, lz4 or none")
        self.path = pathlib.Path(path)
        self.recorder = recorder
        self.chunk_seconds = float(chunk_seconds)
        self.enqueued = 0
        self.written = 0
        self.flushed = 0
        self.dropped = 0
        self.bad = 0
        self.error: BaseException | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "wb")  # noqa: SIM115 (owned by the thread)
        except OSError as exc:
            raise McapLogError(f"{self.path}: cannot open for writing: {exc}") from None
        self._out = _CountingFile(self._fh)
        self._writer = Writer(self._out, chunk_size=chunk_bytes, compression=comp)
        self._writer.start(profile=profile, library="skynet.mcaplog")
        self._fh.flush()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}   # (topic, schema name) -> channel id
        # (record, payload bytes); appended under _lock, taken whole by the writer every POLL_S: no
        # wake-up per record (a Condition.notify per record was the agent's costliest log call)
        self._q: collections.deque[tuple[Any, int]] = collections.deque()
        self.queue_max = int(queue_max)
        self.queue_max_bytes = int(queue_max_bytes)
        self._wake = threading.Event()           # set by close(): the writer drains and finishes
        self.queued_bytes = 0                     # payload bytes waiting in the queue
        self._closed = False
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=f"mcap:{self.path.name}",
                                        daemon=True)
        self._thread.start()

    # ------------------------------------------------------------- producer API
    def _put(self, rec: tuple[Any, ...], size: int) -> bool:
        """Queue ``rec``, whose bytes and str fields hold ``size`` bytes (what the byte bound counts)."""
        with self._lock:                 # close() sets _closed under it: nothing lands after the drain
            if self._closed:
                return False
            if self.queued_bytes + size > self.queue_max_bytes or len(self._q) >= self.queue_max:
                self.dropped += 1
                return False
            self.queued_bytes += size
            self._q.append((rec, size))
            self.enqueued += 1
        return True

    def raw(self, key: str, payload: bytes, t_ns: int, schema: str | None = None) -> bool:
        """A mesh payload (msgpack) received or sent on ``key``, logged as JSON;
        ``schema`` names the expected message should the payload not be one."""
        if not payload:
            self.bad += 1
            return False
        topic = mcaptopics.mesh_topic(key, self.recorder) if self.recorder else key
        schema = schema or raw_schema_name(key)
        payload = bytes(payload)
        return self._put(("mesh", topic, schema, payload, int(t_ns)), len(topic) + len(schema) + len(payload))

    def foxglove(self, topic: str, t_ns: int, schema: str, msg: dict[str, Any]) -> bool:
        """A Foxglove well-known message (skynet.foxglove_msgs builds them) on ``topic``."""
        if schema not in FOXGLOVE_SCHEMAS:
            raise ValueError(f"{schema!r} is not a Foxglove schema SkyNet writes")
        return self._json(topic, schema, msg, t_ns)

    def location_fix(self, topic: str, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                     *, frame_id: str = "", covariance_enu_m2: Sequence[float] | None = None,
                     heading_rad: float | None = None,
                     vel_enu_mps: Sequence[float] | None = None) -> bool:
        """foxglove.LocationFix: WGS84 position (deg, m); covariance ENU m^2
        row-major (9 values, type KNOWN) or unknown; heading clockwise from north."""
        cov = [0.0] * 9 if covariance_enu_m2 is None else [float(c) for c in covariance_enu_m2]
        if len(cov) != 9:
            raise ValueError("covariance_enu_m2 needs 9 values")
        msg: dict[str, Any] = {
            "timestamp": _stamp(t_ns), "frame_id": frame_id,
            "latitude": _finite(lat_deg), "longitude": _finite(lon_deg),
            "altitude": _finite(alt_m), "position_covariance": cov,
            "position_covariance_type": 0 if covariance_enu_m2 is None else 3,
        }
        if heading_rad is not None:
            msg["heading"] = _finite(heading_rad)
        if vel_enu_mps is not None:
            vx, vy, vz = (float(v) for v in vel_enu_mps)
            msg["velocity"] = {"x": vx, "y": vy, "z": vz}
        return self._json(topic, "foxglove.LocationFix", msg, t_ns)

    def poses(self, topic: str, t_ns: int, frame_id: str,
              poses: Sequence[tuple[Sequence[float], Sequence[float]]]) -> bool:
        """foxglove.PosesInFrame: ``poses`` as (position xyz m, quaternion xyzw)."""
        items = []
        for pos, quat in poses:
            x, y, z = (float(v) for v in pos)
            qx, qy, qz, qw = (float(v) for v in quat)
            items.append({"position": {"x": x, "y": y, "z": z},
                          "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}})
        return self._json(topic, "foxglove.PosesInFrame",
                          {"timestamp": _stamp(t_ns), "frame_id": frame_id, "poses": items}, t_ns)

    def image(self, topic: str, t_ns: int, data: bytes, frame_id: str,
              fmt: str = "jpeg") -> bool:
        """foxglove.CompressedImage; ``data`` is base64-encoded on the writer thread."""
        data = bytes(data)
        return self._put(("image", topic, data, frame_id, fmt, int(t_ns)),
                         len(topic) + len(data) + len(frame_id) + len(fmt))

    def log(self, level: LogLevel | int, name: str, message: str, t_ns: int | None = None,
            *, file: str = "", line: int = 0, topic: str = "/log") -> bool:
        """foxglove.Log on ``topic``; ``t_ns`` defaults to now (UTC ns)."""
        t = time.time_ns() if t_ns is None else int(t_ns)
        return self._json(topic, "foxglove.Log", {
            "timestamp": _stamp(t), "level": int(LogLevel(level)), "message": str(message),
            "name": str(name), "file": str(file), "line": int(line)}, t)

    def event(self, topic: str, data: Mapping[str, Any], t_ns: int | None = None) -> bool:
        """One of our own JSON events (decisions, phases) on ``topic``."""
        t = time.time_ns() if t_ns is None else int(t_ns)
        return self._json(topic, "skynet.Event", dict(data), t)

    def _json(self, topic: str, schema: str, msg: dict[str, Any], t_ns: int) -> bool:
        return self._put(("json", topic, schema, msg, int(t_ns)), len(topic) + len(schema))

    # ------------------------------------------------------------- lifecycle
    def close(self, timeout: float = 30.0) -> None:
        """Drain the queue, write the summary and close the file."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        deadline = time.monotonic() + timeout
        self._wake.set()                 # the writer drains what is queued, then finishes the file
        self._thread.join(max(0.0, deadline - time.monotonic()))
        if self._thread.is_alive():
            raise McapLogError(f"{self.path}: writer did not finish within {timeout} s")
        if self.error is not None:
            raise McapLogError(f"{self.path}: writer failed: {self.error!r}") from self.error

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------- writer thread
    def _run(self) -> None:
        chunk_start: float | None = None  # monotonic time of the chunk's first message
        unflushed = 0
        try:
            while True:
                with self._lock:
                    batch = list(self._q)
                    self._q.clear()
                    self.queued_bytes -= sum(size for _rec, size in batch)
                if not batch:
                    if self._closed and self._wake.is_set():
                        break
                    wait = POLL_S
                    if chunk_start is not None:
                        wait = min(wait, max(0.0, chunk_start + self.chunk_seconds - time.monotonic()))
                    self._wake.wait(wait)
                out = self._out
                for rec, _size in batch:
                    pos = out.pos
                    try:
                        self._write(rec)
                    except (ValueError, TypeError, KeyError):  # a bad record, not a bad log
                        self.bad += 1
                        continue
                    self.written += 1
                    unflushed += 1
                    if chunk_start is None:
                        chunk_start = time.monotonic()
                    if out.pos != pos:
                        # the writer only writes to the file when it closes a chunk: it
                        # closed a full one (size bound), this record in it
                        self._fh.flush()
                        self.flushed += unflushed
                        unflushed = 0
                        chunk_start = None
                if chunk_start is not None and time.monotonic() - chunk_start >= self.chunk_seconds:
                    self._writer.flush()  # ends the chunk and flushes the file object
                    self.flushed += unflushed
                    unflushed = 0
                    chunk_start = None
            self._writer.finish()
            self.flushed += unflushed
        except BaseException as exc:  # reported by close(); the process keeps flying
            self.error = exc
            self._closed = True
        finally:
            try:
                self._fh.close()
            except OSError:
                pass

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._schemas[name] = self._writer.register_schema(name, encoding, data)
        return sid

    def _channel(self, topic: str, schema: str, schema_doc: dict | None = None) -> int:
        """The channel of ``topic`` with ``schema`` (message encoding json), registered on first use."""
        cid = self._channels.get((topic, schema))
        if cid is None:
            doc = FOXGLOVE_SCHEMAS[schema] if schema_doc is None else schema_doc
            sid = self._schema(schema, "jsonschema", json.dumps(doc).encode())
            cid = self._channels[(topic, schema)] = self._writer.register_channel(topic, "json", sid)
        return cid

    def _write(self, rec: tuple[Any, ...]) -> None:
        kind = rec[0]
        if kind == "mesh":
            _, topic, expected, payload, t_ns = rec
            schema, doc, data = mesh_json(payload, expected)
            cid = self._channels.get((topic, schema)) or self._channel(topic, schema, doc)
        elif kind == "json":
            _, topic, schema, msg, t_ns = rec
            cid = self._channels.get((topic, schema)) or self._channel(topic, schema)
            data = dumps(msg)
        else:  # image
            _, topic, jpeg, frame_id, fmt, t_ns = rec
            cid = self._channel(topic, "foxglove.CompressedImage")
            data = dumps({"timestamp": _stamp(t_ns), "frame_id": frame_id,
                          "data": base64.b64encode(jpeg).decode("ascii"), "format": fmt})
        self._writer.add_message(channel_id=cid, log_time=t_ns, data=data, publish_time=t_ns)


def read_messages(path: str | os.PathLike) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, schema name, log_time ns, data) of every message in ``path``,
    in file order; a truncated file (killed writer) is read up to its last
    complete chunk."""
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Message):
                    topic, sid = channels.get(rec.channel_id, ("", 0))
                    yield topic, schemas.get(sid, ""), rec.log_time, rec.data
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, rec.schema_id)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
        except (McapError, ValueError, EOFError, struct.error):
            return
