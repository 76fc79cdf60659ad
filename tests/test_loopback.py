"""The user's first run: `skynet loopback` flies the bridge mission end to end.

3 `skynet sitl` + 3 agents + gateway + RCU as separate processes; the
contract of its --json summary is asserted, and its MCAP files are read back.
"""

from __future__ import annotations

import math
import pathlib

import pytest
from mcap.reader import make_reader

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

FIELDS = {"completed", "uavs", "duration_s", "formation_rms_m", "formation_max_m", "tracking_rms_m",
          "tracking_max_m", "lag_s", "formation_source", "keeper_rms_m", "keeper_max_m", "min_separation_m",
          "min_obstacle_clearance_m", "photos_captured", "photos_received", "defects_truth", "defects_found",
          "recall", "precision", "mesh_latency_ms", "rcu_latency_ms", "mcap_files", "report"}


def test_loopback_mission(ch6_flight):
    out, proc, summary = ch6_flight["out"], ch6_flight["proc"], ch6_flight["summary"]
    assert summary is not None, proc.stderr[-3000:]
    assert FIELDS <= set(summary), FIELDS - set(summary)
    assert summary["completed"], proc.stderr[-3000:]
    assert summary["uavs"] == 3
    assert summary["min_separation_m"] >= 2 * 0.5
    assert summary["min_obstacle_clearance_m"] >= 0.0
    # the flight is judged on the SITLs' ground truth, not on the keepers' own err_m
    assert summary["formation_source"] == "simulation truth"
    assert summary["separation_source"] == "simulation truth"
    # shape error: the plan's triangle (and its alignment IWP) fitted over translation and yaw
    # to the true positions, residual per member. 0.5 m keeps two neighbours each off towards
    # the other 2 m apart in the alignment's 3 m spacing, twice the 2 r_Q = 1 m hull
    # separation. Measured: ~0.1 m on an idle machine, 0.31 m with an agent starved for 1 s
    assert summary["formation_rms_m"] < 0.5
    # tracking error: the true centroid against the plan's at the shared plan time. The keepers
    # run their reference at full rate while a member's error is below err_free_m = 1.0 m, so
    # errors up to that are within their design; 0.5 m more for an agent starved of CPU for up
    # to GUID_TIMEOUT = 1 s on a loaded machine (its vehicle flies on its last target).
    # Measured: ~0.1 m on an idle machine, 0.97 m in a run with a 1.07 s agent stall
    assert summary["tracking_rms_m"] < 1.5
    # lag: plan time lost against the simulation's clock (the keepers' start ramp alone is ~2 s)
    assert math.isfinite(summary["lag_s"])
    assert summary["photos_captured"] > 0
    assert summary["photos_received"] == summary["photos_captured"]
    assert summary["recall"] >= 0.8 and summary["precision"] >= 0.8
    assert set(summary["mesh_latency_ms"]) >= {"p50", "p99"}
    assert proc.returncode == 0, proc.stderr[-3000:]
    # every process exited, and cleanly
    assert all(code == 0 for code in summary["exit_codes"].values()), summary["exit_codes"]
    # the MCAP files read back, with state and photo channels
    topics = set()
    for rel in summary["mcap_files"]:
        with open(out / rel, "rb") as fh:
            for _schema, channel, _msg in make_reader(fh).iter_messages():
                topics.add(channel.topic)
    assert any(t.endswith("/state") for t in topics)
    assert any(t.endswith("/camera/image") for t in topics)
    assert (out / "report" / "index.html").is_file()
