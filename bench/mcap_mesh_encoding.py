"""Mesh messages in MCAP: msgpack with a JSON schema, or JSON with a JSON schema?

    .venv/bin/python bench/mcap_mesh_encoding.py [RUN_DIR] [--repeat 3]

Takes every mesh record of a run's logs (RUN_DIR/logs/*.mcap and
RUN_DIR/rcu/*.mcap; default: the newest run under runs/, skipped when there
is none), as the msgpack that was on the mesh (older logs hold it; newer
ones' JSON is encoded back), and writes them twice with McapLog's chunking
and zstd:

* ``msgpack``: message encoding msgpack, the message's JSON schema
  (skynet.mcapjson.message_schema) as a ``jsonschema`` schema: the bytes as
  received, no conversion;
* ``json``: what McapLog writes, skynet.mcapjson.mesh_json (msgpack decoded,
  times as {sec, nsec}, JSON encoded) on the writer thread.

Prints records, file size and the writer's CPU time per record of each
(best of ``--repeat``), as one JSON line.
"""

from __future__ import annotations

import argparse
import io
import json
import pathlib
import sys
import time

from mcap.writer import CompressionType, Writer

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skynet import messages  # noqa: E402
from skynet.logmerge import run_files  # noqa: E402
from skynet.mcapjson import decode_logged, mesh_json, message_schema  # noqa: E402
from skynet.mcaplog import raw_schema_name, read_messages  # noqa: E402

CHUNK_BYTES = 1 << 20  # McapLog's default chunk


def records(run_dir: pathlib.Path) -> list[tuple[str, str, int, bytes]]:
    """(topic, schema name, log time, msgpack payload) of every mesh message of the run."""
    out = []
    for f in run_files(run_dir):
        for topic, schema, t, data in read_messages(f):
            if data[:1] != b"{":
                name = raw_schema_name(topic) if schema in ("", "skynet.msgpack") else schema
                if name in _BY_NAME:
                    out.append((topic, name, t, data))
            elif schema in _BY_NAME:
                try:
                    out.append((topic, schema, t, decode_logged(_BY_NAME[schema], data).encode()))
                except ValueError:
                    continue
    return out


def write(recs: list[tuple[str, int, bytes]], how: str) -> tuple[int, float]:
    buf = io.BytesIO()
    t0 = time.process_time()
    w = Writer(buf, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
    w.start(profile="", library="bench")
    sids: dict[str, int] = {}
    cids: dict[tuple[str, str], int] = {}
    for topic, kind, t, data in recs:
        if how == "json":
            name, doc, payload = mesh_json(data)
        else:  # the writer knows the kind from the key, as McapLog's raw() does
            name, doc, payload = kind, message_schema(_BY_NAME[kind]), data
        sid = sids.get(name)
        if sid is None:
            sid = sids[name] = w.register_schema(name, "jsonschema", json.dumps(doc).encode())
        cid = cids.get((topic, name))
        if cid is None:
            cid = cids[(topic, name)] = w.register_channel(topic, "json" if how == "json" else "msgpack", sid)
        w.add_message(channel_id=cid, log_time=t, data=payload, publish_time=t)
    w.finish()
    return len(buf.getvalue()), time.process_time() - t0


_BY_NAME = {f"skynet.{c.__name__}": c for c in messages.MESSAGE_TYPES.values()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=pathlib.Path, nargs="?")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    if a.run_dir is None:
        runs = sorted(p for p in (ROOT / "runs").glob("*") if (p / "logs").is_dir())
        if not runs:
            print("mcap_mesh_encoding: no run under runs/ (make demo makes one): skipped")
            return 0
        a.run_dir = runs[-1]
    recs = records(a.run_dir)
    if not recs:
        print(f"{a.run_dir}: no mesh messages in its logs", file=sys.stderr)
        return 1
    result: dict[str, object] = {"run": str(a.run_dir), "records": len(recs),
                                 "payload_bytes": sum(len(r[3]) for r in recs)}
    for how in ("msgpack", "json"):
        runs = [write(recs, how) for _ in range(max(1, a.repeat))]
        size = runs[0][0]
        cpu = min(r[1] for r in runs)
        result[how] = {"file_bytes": size, "write_us_per_record": round(cpu / len(recs) * 1e6, 2)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
