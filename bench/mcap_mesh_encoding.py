"""Mesh messages in MCAP: msgpack with a JSON schema, or JSON with a JSON schema?

    .venv/bin/python bench/mcap_mesh_encoding.py RUN_DIR [--repeat 3]

Takes every msgpack mesh record of a run's logs (RUN_DIR/logs/*.mcap and
RUN_DIR/rcu/*.mcap, written before the logs turned JSON; a newer run has
none) and writes them twice with McapLog's chunking and zstd:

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

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from skynet import messages  # noqa: E402
from skynet.logmerge import run_files  # noqa: E402
from skynet.mcapjson import mesh_json, message_schema  # noqa: E402
from skynet.mcaplog import raw_schema_name, read_messages  # noqa: E402

CHUNK_BYTES = 1 << 20  # McapLog's default chunk


def records(run_dir: pathlib.Path) -> list[tuple[str, int, bytes]]:
    out = []
    for f in run_files(run_dir):
        for topic, schema, t, data in read_messages(f):
            if schema.startswith("skynet.") and schema != "skynet.Event" and data[:1] != b"{":
                out.append((topic, t, data))
    return out


def write(recs: list[tuple[str, int, bytes]], how: str) -> tuple[int, float]:
    buf = io.BytesIO()
    t0 = time.process_time()
    w = Writer(buf, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
    w.start(profile="", library="bench")
    sids: dict[str, int] = {}
    cids: dict[tuple[str, str], int] = {}
    for topic, t, data in recs:
        if how == "json":
            name, doc, payload = mesh_json(data)
        else:  # the writer knows the kind from the key, as McapLog's raw() does
            cls = _BY_NAME.get(raw_schema_name(topic))
            name = f"skynet.{cls.__name__}" if cls else "skynet.msgpack"
            doc = message_schema(cls) if cls else {}
            payload = data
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
    ap.add_argument("run_dir", type=pathlib.Path)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    recs = records(a.run_dir)
    if not recs:
        print(f"{a.run_dir}: no msgpack mesh records (a run logged before JSON is needed)", file=sys.stderr)
        return 1
    result: dict[str, object] = {"records": len(recs), "payload_bytes": sum(len(r[2]) for r in recs)}
    for how in ("msgpack", "json"):
        runs = [write(recs, how) for _ in range(max(1, a.repeat))]
        size = runs[0][0]
        cpu = min(r[1] for r in runs)
        result[how] = {"file_bytes": size, "write_us_per_record": round(cpu / len(recs) * 1e6, 2)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
