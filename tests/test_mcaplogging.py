"""skynet.mcaplogging: warnings and errors of any logger, and lines marked TO_MCAP (the
autopilot's STATUSTEXT), reach the MCAP's /log named after the process and drone."""

from __future__ import annotations

import json
import logging
import pathlib

from skynet import mcaplogging
from skynet.mcaplog import McapLog, read_messages


def test_warnings_and_marked_lines_reach_log(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "a.mcap"
    mcap = McapLog(path, recorder="uav2")
    h = mcaplogging.attach(mcap, "agent/uav2")
    try:
        lg = logging.getLogger("agent.photos")
        lg.warning("camera trigger refused: %s", "busy")
        lg.info("a plain info line")
        logging.getLogger("agent.autopilot.base").info("autopilot: %s", "PreArm: Need Position Estimate",
                                                      extra=mcaplogging.TO_MCAP)
        lg.error("written to /log by its caller", extra=mcaplogging.SKIP_MCAP)
    finally:
        mcaplogging.detach(h)
    mcap.close()
    rows = [json.loads(d) for topic, schema, _t, d in read_messages(path) if topic == "/log"]
    assert [(r["level"], r["message"]) for r in rows] == [
        (3, "camera trigger refused: busy"), (2, "autopilot: PreArm: Need Position Estimate")]
    assert {r["name"] for r in rows} == {"agent/uav2"}
    assert rows[0]["file"].endswith("test_mcaplogging.py") and rows[0]["line"] > 0
