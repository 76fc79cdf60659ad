"""`skynet log merge RUN_DIR -o run.mcap`: every channel of every file of a run, in log-time
order, in one indexed file; a file whose writer was killed contributes what it has."""

from __future__ import annotations

import json
import pathlib

from mcap.reader import make_reader

from skynet import cli
from skynet.mcaplog import LogLevel, McapLog

T0 = 1_800_000_000_000_000_000
MS = 1_000_000


def _run_dir(tmp_path: pathlib.Path) -> pathlib.Path:
    rd = tmp_path / "run"
    with McapLog(rd / "logs" / "agent-uav1-x.mcap", recorder="uav1") as a:
        for i in range(0, 100, 2):
            a.event("/uav1/agent/keeper", {"i": i}, T0 + i * MS)
        a.log(LogLevel.WARNING, "agent/uav1", "camera trigger refused", T0 + 7 * MS)
    with McapLog(rd / "logs" / "sitl-uav1.mcap", recorder="uav1/sitl") as s:
        for i in range(1, 100, 2):
            s.event("/uav1/sitl/truth", {"i": i}, T0 + i * MS)
    with McapLog(rd / "rcu" / "rcu.mcap", recorder="rcu") as r:
        r.log(LogLevel.INFO, "rcu", "plan ready", T0 + 3 * MS)
    # a killed writer: no summary section, its last chunk cut
    with McapLog(tmp_path / "whole.mcap", recorder="uav2", chunk_bytes=4096) as k:
        for i in range(200):
            k.event("/uav2/agent/keeper", {"i": i, "pad": "x" * 100}, T0 + i * MS)
    data = (tmp_path / "whole.mcap").read_bytes()
    (rd / "logs" / "agent-uav2-x.mcap").write_bytes(data[: len(data) // 2])
    return rd


def test_merge_keeps_every_channel_in_time_order(tmp_path: pathlib.Path, capsys) -> None:
    rd = _run_dir(tmp_path)
    out = tmp_path / "run.mcap"
    assert cli.main(["log", "merge", str(rd), "-o", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    with out.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        msgs = [(ch.topic, m.log_time, json.loads(m.data)) for _s, ch, m in reader.iter_messages(log_time_order=False)]
    topics = {c.topic for c in summary.channels.values()}
    assert topics == {"/uav1/agent/keeper", "/uav1/sitl/truth", "/log", "/uav2/agent/keeper"}
    # /log from two processes is one channel (same schema); their lines keep their names
    assert sum(1 for c in summary.channels.values() if c.topic == "/log") == 1
    assert {m[2]["name"] for m in msgs if m[0] == "/log"} == {"agent/uav1", "rcu"}
    times = [m[1] for m in msgs]
    assert times == sorted(times)   # in file order already: a player needs no reordering
    assert sum(1 for m in msgs if m[0] == "/uav1/agent/keeper") == 50
    assert sum(1 for m in msgs if m[0] == "/uav1/sitl/truth") == 50
    cut = sum(1 for m in msgs if m[0] == "/uav2/agent/keeper")
    assert 0 < cut < 200            # the truncated file: its complete chunks
    assert res["messages"] == len(msgs) and len(res["files"]) == 4
    assert all(sc.encoding == "jsonschema" and sc.data for sc in summary.schemas.values())


def test_merge_of_nothing_is_an_error(tmp_path: pathlib.Path, capsys) -> None:
    (tmp_path / "empty").mkdir()
    assert cli.main(["log", "merge", str(tmp_path / "empty"), "-o", str(tmp_path / "o.mcap")]) == 1
    assert "no MCAP files" in capsys.readouterr().err
    assert cli.main(["log", "merge", str(tmp_path / "missing"), "-o", str(tmp_path / "o.mcap")]) == 2
