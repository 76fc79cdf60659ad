"""skynet.mcaplog and `skynet log summary`: written files read back with the
mcap readers; a SIGKILLed writer leaves a readable file."""

from __future__ import annotations

import base64
import json
import pathlib
import signal
import struct
import time

import msgpack
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from conftest import PROCS
from skynet import cli, messages
from skynet.mcapjson import decode_logged
from skynet.logcli import summarize
from skynet.mcaplog import FOXGLOVE_SCHEMAS, LogLevel, McapLog

T0 = 1_800_000_000_000_000_000


def read_all(path: pathlib.Path) -> list[tuple[str, str, str, int, bytes]]:
    with path.open("rb") as fh:
        reader = make_reader(fh)
        return [(ch.topic, sc.name if sc else "", ch.message_encoding, m.log_time, m.data)
                for sc, ch, m in reader.iter_messages(log_time_order=False)]


def stream_messages(path: pathlib.Path) -> list:
    """Messages read with the stream reader up to a truncated tail."""
    out = []
    with path.open("rb") as fh:
        try:
            for r in StreamReader(fh).records:
                if isinstance(r, Message):
                    out.append(r)
        except (McapError, struct.error):  # EndOfFile inside the chunk in progress
            pass
    return out


def _state(uid: int, seq: int, t_ns: int) -> messages.UavState:
    return messages.UavState(sender=f"uav{uid}", seq=seq, t_ns=t_ns, uav_id=uid, pos_enu_m=(seq * 0.5, 1.0, 2.0),
                             lat_deg=45.5, lon_deg=7.25, alt_amsl_m=310.0, vel_enu_mps=(0.0, 0.0, 0.0),
                             att_rpy_rad=(0.0, 0.0, 0.1), mode="GUIDED", armed=True, battery_pct=80.0,
                             battery_v=12.1, mono_ns=2**62 + seq)


def test_write_read_back_and_compare(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "a.mcap"
    states = [_state(1 + i % 2, i, T0 + i * 20_000_000) for i in range(50)]
    payloads = [st.encode() for st in states]
    jpeg = bytes(range(256)) * 40
    with McapLog(path, recorder="uav1") as log:
        for i, p in enumerate(payloads):
            key = f"skynet/s/uav/{1 + i % 2}/state"
            assert log.raw(key, p, T0 + i * 20_000_000)
        log.location_fix("/uav1/fix", T0 + 1, 45.5, 7.25, 310.0, heading_rad=1.0,
                         vel_enu_mps=(1.0, 2.0, 0.0))
        log.poses("/formation", T0 + 2, "enu", [((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))])
        log.image("/uav1/camera", T0 + 3, jpeg, "uav1_camera")
        log.log(LogLevel.WARNING, "agent1", "battery low", T0 + 4)
        log.event("/events/phase", {"phase": "formation", "uav": 1}, T0 + 5)
    assert log.dropped == 0 and log.bad == 0 and log.written == 55 == log.flushed

    msgs = read_all(path)
    assert len(msgs) == 55
    # mesh messages: JSON with their schema, on the recorder's topics (its own, its neighbour's)
    raw = [m for m in msgs if m[1] == "skynet.UavState"]
    assert {m[2] for m in raw} == {"json"}
    assert [decode_logged(messages.UavState, m[4]) for m in raw] == states
    assert {m[0] for m in raw} == {"/uav1/state", "/uav1/neighbours/uav2/state"}
    assert [m[3] for m in raw] == [T0 + i * 20_000_000 for i in range(50)]
    first = json.loads(raw[0][4])
    assert first["t_ns"] == {"sec": T0 // 10**9, "nsec": 0}   # times: {sec, nsec}, exact in JavaScript
    assert first["mono_ns"] == {"sec": (2**62) // 10**9, "nsec": (2**62) % 10**9}
    js = {m[0]: (m[1], json.loads(m[4]), m[3]) for m in msgs if m[1] != "skynet.UavState"}
    schema, fix, t = js["/uav1/fix"]
    assert schema == "foxglove.LocationFix" and t == T0 + 1
    assert fix["latitude"] == 45.5 and fix["longitude"] == 7.25 and fix["altitude"] == 310.0
    assert fix["timestamp"] == {"sec": T0 // 10**9, "nsec": 1}
    assert len(fix["position_covariance"]) == 9 and fix["position_covariance_type"] == 0
    assert fix["velocity"] == {"x": 1.0, "y": 2.0, "z": 0.0}
    schema, poses, _ = js["/formation"]
    assert schema == "foxglove.PosesInFrame" and poses["frame_id"] == "enu"
    assert poses["poses"][0]["position"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    assert poses["poses"][0]["orientation"]["w"] == 1.0
    schema, img, _ = js["/uav1/camera"]
    assert schema == "foxglove.CompressedImage" and img["format"] == "jpeg"
    assert base64.b64decode(img["data"]) == jpeg
    schema, lg, _ = js["/log"]
    assert schema == "foxglove.Log" and lg["level"] == 3 and lg["name"] == "agent1"
    assert lg["message"] == "battery low" and lg["file"] == "" and lg["line"] == 0
    schema, ev, _ = js["/events/phase"]
    assert schema == "skynet.Event" and ev == {"phase": "formation", "uav": 1}

    # the JSON schemas are stored with the jsonschema encoding
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    stored = {s.name: s for s in summary.schemas.values()}
    assert stored["foxglove.LocationFix"].encoding == "jsonschema"
    assert all(sc.encoding == "jsonschema" and sc.data for sc in stored.values())  # never empty
    fix_schema = json.loads(stored["foxglove.LocationFix"].data)
    assert fix_schema == FOXGLOVE_SCHEMAS["foxglove.LocationFix"]
    # every required field of each Foxglove message is present
    for topic, (schema, msg, _) in js.items():
        for field in FOXGLOVE_SCHEMAS[schema].get("required", []):
            assert field in msg, (topic, field)


def test_chunks_bounded_by_time_and_size(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "b.mcap"
    log = McapLog(path, chunk_bytes=64 * 1024, chunk_seconds=0.2, compression="none")
    for i in range(40):  # 40 x 8 KiB: size bound closes several chunks
        log.raw("skynet/s/uav/1/status", bytes([i]) * 8192, T0 + i)
    # nothing more is written: the time bound must close the last chunk
    deadline = time.monotonic() + 20
    while log.flushed < 40 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert log.flushed == 40
    assert len(stream_messages(path)) == 40  # still open: no summary, every message reads
    log.close()
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary.statistics.chunk_count >= 40 * 8192 // (64 * 1024)
    assert summary.statistics.message_count == 40


def test_bad_record_is_counted_not_fatal(tmp_path: pathlib.Path) -> None:
    with McapLog(tmp_path / "c.mcap") as log:
        log.poses("/p", T0, "enu", [((float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))])
        log.event("/e", {"ok": True}, T0 + 1)
    assert log.bad == 1 and log.written == 1
    assert [m[0] for m in read_all(tmp_path / "c.mcap")] == ["/e"]


def test_odd_mesh_payloads_are_logged_and_the_writer_goes_on(tmp_path: pathlib.Path) -> None:
    """A map of a known kind with a NaN is counted bad (JSON has no NaN); one with a non-text key
    (it used to end the writer thread) is logged; the records after them are written."""
    key = "skynet/s/uav/2/state"
    with McapLog(tmp_path / "o.mcap") as log:
        log.raw(key, msgpack.packb({"v": 2, "k": "uav_state", "lat_deg": float("nan")}), T0)
        log.raw(key, msgpack.packb({"v": 2, "k": "uav_state", 7: 1}), T0 + 1)
        log.raw(key, msgpack.packb({"v": 2, "k": "uav_state", "t_ns": T0}), T0 + 2)
    assert log.error is None and log.bad == 1 and log.written == 2
    got = [(m[1], json.loads(m[4])) for m in read_all(tmp_path / "o.mcap")]
    assert got == [("skynet.UavState", {"v": 2, "k": "uav_state", "7": 1}),
                   ("skynet.UavState", {"v": 2, "k": "uav_state",
                                        "t_ns": {"sec": T0 // 10**9, "nsec": T0 % 10**9}})]


def test_queue_full_drops_instead_of_blocking(tmp_path: pathlib.Path) -> None:
    log = McapLog(tmp_path / "d.mcap", queue_max=5)
    results = [log.raw("k", b"x" * 100_000, T0 + i) for i in range(2000)]
    log.close()
    assert log.dropped == results.count(False) and log.dropped > 0
    assert log.written == results.count(True) == log.flushed


def test_sigkilled_writer_leaves_a_readable_file(tmp_path: pathlib.Path, spawn) -> None:
    path = tmp_path / "killed.mcap"
    rate = 200.0  # ticks/s, two records per tick
    chunk_s = 1.0  # the writer's chunk_seconds
    child = spawn(str(PROCS / "mcapwriter.py"), str(path), "--rate", str(rate), "--chunk-seconds", str(chunk_s))
    line = child.wait_line("PROGRESS", 60)
    while True:  # let it run ~2.5 s of flushed data
        _, enq, written, flushed, t_ns = line.split()
        if int(flushed) >= 2.5 * 2 * rate:
            break
        line = child.wait_line("PROGRESS", 30)
    child.signal(signal.SIGKILL)
    child.popen.wait(10)
    _, enq, written, flushed, t_ns = child.lines[-1].split()
    enq, written, flushed = int(enq), int(written), int(flushed)

    recovered = stream_messages(path)
    # at least everything reported flushed before the kill; at most what was enqueued
    # by then plus the ~0.1 s between the last report and the kill
    assert len(recovered) >= flushed
    assert len(recovered) <= enq + 2 * rate
    # lost at most the chunk in progress: the writer closes a chunk once its first record is
    # chunk_seconds old, so the chunk holds at most what the writer wrote
    # in chunk_seconds -- read off the child's counters, sampled every 0.1 s (two samples of
    # slack) -- plus the tick (2 records) that closes it
    reports = [(int(ln.split()[4]), int(ln.split()[2])) for ln in child.lines if ln.startswith("PROGRESS")]
    span_ns = int((chunk_s + 2 * 0.1) * 1e9)
    chunk_max = max(next((w for t, w in reports if t >= t0 + span_ns), reports[-1][1]) - w0 for t0, w0 in reports)
    assert written - len(recovered) <= chunk_max + 2, (written, len(recovered), chunk_max)
    seqs = [m.log_time for m in recovered]
    assert seqs == sorted(seqs)

    s = summarize(path)
    assert not s.has_summary and s.truncated and s.messages == len(recovered)
    assert {c.topic for c in s.channels} == {"skynet/t/uav/1/state", "/uav1/fix"}


def test_cli_summary(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "e.mcap"
    with McapLog(path) as log:
        for i in range(10):
            log.raw("skynet/s/uav/3/state", b"\x80", T0 + i * 100_000_000)
        log.log(LogLevel.INFO, "rcu", "hello", T0 + 500_000_000)
    assert cli.main(["log", "summary", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["messages"] == 11 and d["has_summary"] and not d["truncated"]
    assert abs(d["span_s"] - 0.9) < 1e-9
    counts = {c["topic"]: (c["schema"], c["encoding"], c["messages"]) for c in d["channels"]}
    # not a UavState: kept whole (base64) as skynet.Undecodable; without a recorder the topic is the key
    assert counts == {"skynet/s/uav/3/state": ("skynet.Undecodable", "json", 10),
                      "/log": ("foxglove.Log", "json", 1)}
    assert cli.main(["log", "summary", str(path)]) == 0
    out = capsys.readouterr().out
    assert "skynet/s/uav/3/state" in out and "11 messages" in out

    # a truncated copy: no summary section, still summarised
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-200])
    assert cli.main(["log", "summary", str(cut)]) == 0
    assert "no summary section" in capsys.readouterr().out
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"not an mcap file at all")
    assert cli.main(["log", "summary", str(bogus)]) == 1


def test_the_queue_is_bounded_in_bytes_as_well_as_records(tmp_path):
    """A burst of large payloads (a flood of 1 MiB puts) is dropped past the byte bound,
    though far fewer records than queue_max wait: memory stays bounded."""
    from skynet.mcaplog import McapLog, read_messages

    log = McapLog(tmp_path / "x.mcap", queue_max=10_000, queue_max_bytes=4 * 1024 * 1024)
    blob = bytes(1024 * 1024)
    peak = 0
    for i in range(200):
        log.raw("skynet/s/uav/1/state", blob, i + 1)
        peak = max(peak, log.queued_bytes)
    log.close()
    assert peak <= 4 * 1024 * 1024 + 64          # the bound (topic strings count too)
    assert log.dropped > 0 and log.written + log.dropped == 200
    assert sum(1 for _ in read_messages(tmp_path / "x.mcap")) == log.written
