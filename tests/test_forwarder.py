"""Photo queue: durable, bounded, survives restart; nothing half-written."""

import pytest

from agent.forwarder import PhotoQueue, QueueFull


def test_fifo_survives_restart(tmp_path):
    q = PhotoQueue(tmp_path, 10_000)
    a = q.put(b"a" * 100)
    q.put(b"b" * 200)
    assert len(q) == 2 and q.bytes == 300
    q2 = PhotoQueue(tmp_path, 10_000)  # a restarted agent
    assert [q2.read(e) for e in q2.pending()] == [b"a" * 100, b"b" * 200]
    q2.ack(q2.pending()[0])
    q3 = PhotoQueue(tmp_path, 10_000)
    assert [q3.read(e) for e in q3.pending()] == [b"b" * 200]
    e = q3.put(b"c")
    assert e.seq > a.seq + 1  # sequence numbers never reused


def test_budget_refuses_and_keeps_everything(tmp_path):
    q = PhotoQueue(tmp_path, 250)
    q.put(b"x" * 200)
    with pytest.raises(QueueFull, match="budget"):
        q.put(b"y" * 100)
    assert len(q) == 1 and q.read(q.pending()[0]) == b"x" * 200


def test_interrupted_write_is_discarded(tmp_path):
    q = PhotoQueue(tmp_path, 1000)
    q.put(b"ok")
    (tmp_path / "0000000009.tmp").write_bytes(b"partial")
    q2 = PhotoQueue(tmp_path, 1000)
    assert [q2.read(e) for e in q2.pending()] == [b"ok"]
    assert not list(tmp_path.glob("*.tmp"))
