"""skynet.mcapwriter: the same file, byte for byte, as mcap's own Writer, through chunks
closed by size and by flush, several channels, log times out of order."""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer as McapWriter

from skynet.mcapwriter import Writer


def _write(cls: type, seed: int, compression: CompressionType) -> tuple[bytes, McapWriter]:
    rng = random.Random(seed)
    buf = io.BytesIO()
    w = cls(buf, chunk_size=4096, compression=compression)
    w.start(profile="p", library="test")
    sid = w.register_schema("s", "jsonschema", b"{}")
    cids = [w.register_channel(f"/t{i}", "json", sid) for i in range(3)]
    t = 1_800_000_000_000_000_000
    for i in range(600):
        t += rng.randint(-2_000_000, 40_000_000)      # now and then earlier than the last
        w.add_message(channel_id=rng.choice(cids), log_time=t, data=rng.randbytes(rng.randint(0, 300)),
                      publish_time=t + rng.randint(0, 5), sequence=rng.randint(0, 2**32 - 1) if i % 3 else 0)
        if i == 100:
            cids.append(w.register_channel("/late", "json", sid))
        if i % 97 == 0:
            w.flush()
    w.finish()
    return buf.getvalue(), w


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.NONE], ids=lambda c: c.name)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_same_bytes_as_mcaps_writer(seed: int, compression: CompressionType) -> None:
    ours, w = _write(Writer, seed, compression)
    assert w._fast   # the installed mcap has the layout it knows: the fast path ran
    theirs, _ = _write(McapWriter, seed, compression)
    assert ours == theirs
    reader = make_reader(io.BytesIO(ours))
    stats = reader.get_summary().statistics
    assert stats.message_count == 600 == sum(1 for _ in reader.iter_messages())


def test_falls_back_to_mcaps_add_message_on_another_layout() -> None:
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=4096)
    w._fast = False
    w.start()
    cid = w.register_channel("/t", "json", w.register_schema("s", "jsonschema", b"{}"))
    w.add_message(channel_id=cid, log_time=5, data=b"{}", publish_time=5)
    w.finish()
    assert [m.data for _s, _c, m in make_reader(io.BytesIO(buf.getvalue())).iter_messages()] == [b"{}"]
