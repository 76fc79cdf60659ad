"""``skynet log merge RUN_DIR -o run.mcap``: one MCAP of a whole run, to open in one go.

Reads every MCAP of the run (``RUN_DIR/logs/*.mcap`` and the RCU's
``RUN_DIR/rcu/*.mcap``; a file whose writer was killed is read up to its
last complete chunk) and writes all their messages, ordered by log time,
to one indexed, zstd-chunked MCAP. Topics are already distinct per process
and drone (skynet.mcaptopics), so channels are kept as they are; a topic
several processes write with the same schema (``/log``) becomes one
channel. A channel's schema is copied with its encoding and data.
"""

from __future__ import annotations

import dataclasses
import heapq
import pathlib
import struct
from collections.abc import Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

#: Where a run keeps its MCAP files, relative to the run directory.
RUN_GLOBS = ("logs/*.mcap", "rcu/*.mcap")


class MergeError(RuntimeError):
    """Nothing to merge, or the output cannot be written."""


@dataclasses.dataclass(frozen=True, slots=True)
class MergeResult:
    path: str
    files: tuple[str, ...]
    channels: int
    messages: int


def run_files(run_dir: pathlib.Path) -> list[pathlib.Path]:
    """The run's MCAP files, in name order."""
    found: list[pathlib.Path] = []
    for g in RUN_GLOBS:
        found += sorted(run_dir.glob(g))
    return found


_Key = tuple[str, str, str, str, bytes]  # topic, message encoding, schema name, encoding, data


def _file_messages(path: pathlib.Path) -> Iterator[tuple[int, int, _Key, Message]]:
    """(log_time, order, channel key, message) of one file, by log time."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    rows: list[tuple[int, int, _Key, Message]] = []
    with path.open("rb") as fh:
        try:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    sc = schemas.get(ch.schema_id)
                    key = (ch.topic, ch.message_encoding, sc.name if sc else "", sc.encoding if sc else "",
                           sc.data if sc else b"")
                    rows.append((rec.log_time, len(rows), key, rec))
        except (McapError, ValueError, EOFError, struct.error):
            pass  # a killed writer: its last chunk is incomplete
    rows.sort(key=lambda r: (r[0], r[1]))
    yield from rows


def merge(files: list[pathlib.Path], out: pathlib.Path) -> MergeResult:
    """Merge ``files`` into ``out`` (see the module docstring)."""
    if not files:
        raise MergeError("no MCAP files to merge")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fh = out.open("wb")
    except OSError as exc:
        raise MergeError(f"{out}: cannot open for writing: {exc}") from None
    n = 0
    with fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="skynet log merge")
        sids: dict[tuple[str, str, bytes], int] = {}
        cids: dict[_Key, int] = {}
        streams = [((t, i, o, k, m) for t, o, k, m in _file_messages(f)) for i, f in enumerate(files)]
        for t, _i, _o, key, msg in heapq.merge(*streams, key=lambda r: (r[0], r[1], r[2])):
            cid = cids.get(key)
            if cid is None:
                topic, enc, sname, senc, sdata = key
                sid = 0
                if sname:
                    sk = (sname, senc, sdata)
                    sid = sids.get(sk) or sids.setdefault(sk, w.register_schema(sname, senc, sdata))
                cid = cids[key] = w.register_channel(topic, enc, sid)
            w.add_message(channel_id=cid, log_time=t, data=msg.data, publish_time=msg.publish_time,
                          sequence=msg.sequence)
            n += 1
        w.finish()
    return MergeResult(str(out), tuple(str(f) for f in files), len(cids), n)


def check_readable(path: pathlib.Path) -> int:
    """The message count of a merged file, read back through its index."""
    with path.open("rb") as fh:
        return sum(1 for _ in make_reader(fh).iter_messages())
