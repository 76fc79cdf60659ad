"""``skynet log summary FILE.mcap [--json]``: what an MCAP log holds;
``skynet log merge RUN_DIR -o run.mcap``: one file of a whole run (skynet.logmerge).

Prints each channel (topic, schema, message encoding, message count), the
total and the time span. A complete file is summarised from its summary
section; a file without one (the writer was killed) is scanned with the
stream reader up to its last complete chunk, and the output says so.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import struct
import sys
from datetime import UTC, datetime
from typing import Any

from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from skynet.logmerge import MergeError, merge, run_files


class LogReadError(RuntimeError):
    """The file is not an MCAP file (or cannot be read at all)."""


@dataclasses.dataclass(frozen=True, slots=True)
class ChannelSummary:
    topic: str
    schema: str
    encoding: str
    messages: int


@dataclasses.dataclass(frozen=True, slots=True)
class LogSummary:
    """Channels, message total, first/last log time (UTC ns; 0 when empty),
    whether a summary section was present and whether the file ended early."""

    path: str
    channels: tuple[ChannelSummary, ...]
    messages: int
    start_ns: int
    end_ns: int
    has_summary: bool
    truncated: bool

    @property
    def span_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.messages else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["span_s"] = self.span_s
        return d


def summarize(path: str | pathlib.Path) -> LogSummary:
    """Summarise an MCAP file; raise LogReadError if it is not one."""

    p = pathlib.Path(path)
    try:
        with p.open("rb") as fh:
            try:
                summary = make_reader(fh).get_summary()
            except (McapError, ValueError, EOFError, OSError, struct.error):
                summary = None  # truncated: no footer to find the summary with
            if summary is not None and summary.statistics is not None:
                st = summary.statistics
                chans = tuple(
                    ChannelSummary(c.topic, summary.schemas[c.schema_id].name
                                   if c.schema_id in summary.schemas else "",
                                   c.message_encoding, st.channel_message_counts.get(cid, 0))
                    for cid, c in sorted(summary.channels.items()))
                return LogSummary(str(p), chans, st.message_count, st.message_start_time,
                                  st.message_end_time, True, False)
    except OSError as exc:
        raise LogReadError(f"{p}: {exc}") from None
    return _scan(p)


def _scan(p: pathlib.Path) -> LogSummary:

    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    start = end = 0
    n = 0
    footer = False
    truncated = False
    with p.open("rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Message):
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                    start = rec.log_time if n == 0 else min(start, rec.log_time)
                    end = max(end, rec.log_time)
                    n += 1
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Footer):
                    footer = True
        except InvalidMagic:
            if n == 0 and not channels:
                raise LogReadError(f"{p}: not an MCAP file") from None
            truncated = True
        except (EndOfFile, McapError, ValueError, EOFError, struct.error):
            truncated = True  # killed writer: the last chunk is incomplete
    chans = tuple(ChannelSummary(c.topic, schemas.get(c.schema_id, ""), c.message_encoding,
                                 counts.get(cid, 0)) for cid, c in sorted(channels.items()))
    return LogSummary(str(p), chans, n, start, end, False, truncated or not footer)


def format_summary(s: LogSummary) -> str:
    rows = [("topic", "schema", "encoding", "messages")]
    rows += [(c.topic, c.schema, c.encoding, str(c.messages)) for c in s.channels]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = [f"{s.path}"]
    if not s.has_summary:
        lines.append("no summary section (the writer did not close the file): "
                     "scanned up to the last complete chunk")
    for i, r in enumerate(rows):
        lines.append("  ".join(v.ljust(w) if j < 3 else v.rjust(w)
                               for j, (v, w) in enumerate(zip(r, widths))))
        if i == 0:
            lines.append("  ".join("-" * w for w in widths))
    lines.append(f"{len(s.channels)} channels, {s.messages} messages, span {s.span_s:.3f} s")
    if s.messages:
        t0 = datetime.fromtimestamp(s.start_ns / 1e9, UTC).isoformat(timespec="milliseconds")
        t1 = datetime.fromtimestamp(s.end_ns / 1e9, UTC).isoformat(timespec="milliseconds")
        lines.append(f"from {t0} to {t1}")
    return "\n".join(lines)


def _summary_cmd(args: argparse.Namespace) -> int:
    try:
        s = summarize(args.file)
    except LogReadError as exc:
        print(f"skynet log summary: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(s.to_dict(), indent=2) if args.json else format_summary(s))
    return 0


def register(subparsers: Any) -> None:
    log = subparsers.add_parser("log", help="inspect MCAP logs")
    sub = log.add_subparsers(dest="log_command", metavar="ACTION")
    summ = sub.add_parser("summary", help="channels, message counts and time span of a log")
    summ.add_argument("file", type=pathlib.Path, help="an .mcap file")
    summ.add_argument("--json", action="store_true", help="print JSON")
    summ.set_defaults(func=_summary_cmd)
    mrg = sub.add_parser("merge", help="one MCAP of a whole run: every process's channels, by log time")
    mrg.add_argument("run_dir", type=pathlib.Path, help="a run directory (its logs/*.mcap and rcu/*.mcap)")
    mrg.add_argument("-o", "--output", type=pathlib.Path, required=True, help="the merged .mcap to write")
    mrg.add_argument("--json", action="store_true", help="print the result as JSON")
    mrg.set_defaults(func=_merge_cmd)
    log.set_defaults(func=lambda a: (log.print_help(), 2)[1])


def _merge_cmd(args: argparse.Namespace) -> int:
    if not args.run_dir.is_dir():
        print(f"skynet log merge: {args.run_dir}: not a directory", file=sys.stderr)
        return 2
    files = [f for f in run_files(args.run_dir) if f.resolve() != args.output.resolve()]
    try:
        res = merge(files, args.output)
    except MergeError as exc:
        print(f"skynet log merge: {args.run_dir}: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(dataclasses.asdict(res)))
    else:
        print(f"{res.path}: {res.messages} messages on {res.channels} channels from {len(res.files)} files")
    return 0
