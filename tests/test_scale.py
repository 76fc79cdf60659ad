"""Six drones end to end in the loopback, the RCU behind a second, federated Zenoh router.

One real `skynet loopback` flight (LoopbackRun, every process separate: the site's gateway, a cloud
router that dials it, the RCU as a client of the cloud router, 6 `skynet sitl`, 6 agents) of
deploy/missions/viaduct-10.toml with its first six members: take-off from two mirrored rows, the
crossing/conflict/deadlock checks over six transfer layers, slot assignment, the shared progress
through the grid -> single file -> grid reconfiguration at the viaduct's passage, photos of the
passage's faces. Judged by the world:

* the mission completed (every agent DONE with an empty photo queue);
* the smallest distance between two vehicles, from the simulators' ground truth, is >= 2 r_Q
  (the summary names the closest pair, when, and in which phases, and the separation guard's actions);
* photos were captured, and every one reached the RCU's store across the two routers (the drones sit
  on one router, the RCU on the other: a photo that arrives crossed the federation).

One flight for all of these: a 6-drone flight is the suite's costliest test (~3-4 min here).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import pathlib

import pytest

from loopback.report import summarise
from loopback.run import LoopbackRun

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "viaduct-10.toml"
UAVS = 6
#: Real time: 6 agents and 6 SITLs take most of this 2-core machine at speed-up 1 (bench/scale.py)
SPEEDUP = 1.0
R_Q_M = 0.5
#: The run's own deadline: ~40 s of start-up, ~40 s of transfers over six layers, ~35 s of formation
#: flight and the landing, at speed-up 1; three times that on a loaded machine ends a hung run only
RUN_TIMEOUT_S = 600.0
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def test_six_drones_complete_through_federated_routers(tmp_path):
    out = tmp_path / "run"
    args = argparse.Namespace(mission=str(MISSION), uavs=UAVS, speedup=SPEEDUP, autopilot="builtin", out=str(out),
                              json=True, timeout=RUN_TIMEOUT_S, seed=1, no_report=True, emulate_4g=False,
                              secure=False, routers=2)

    async def flight() -> dict:
        async with LoopbackRun(args, out) as run:
            await run.start()
            names = {c.name for c in run.children}
            await run.takeoff()
            await run.wait_done()
        return {"children": sorted(names), **run.summary}

    facts = asyncio.run(flight())
    s = summarise(out)
    info = json.dumps({"facts": facts, "summary": {k: s.get(k) for k in (
        "completed", "min_separation_m", "separation_source", "photos_captured", "photos_received",
        "formation_rms_m", "formation_max_m", "agent_stalls", "mesh_latency_ms", "min_separation_pair",
        "min_separation_at_s", "min_separation_phases", "guard_actions")}}, default=str)
    print(info)
    # the topology asked for: two routers, six vehicles, six agents
    assert {"gateway", "cloud-router", "rcu"} <= set(facts["children"]), info
    assert sum(c.startswith("agent-uav") for c in facts["children"]) == UAVS, info
    assert facts["completed"], info
    # thesis eq. 6.1 on the vehicles' true positions
    assert s.get("separation_source") == "simulation truth", info
    assert s["min_separation_m"] is not None and s["min_separation_m"] >= 2 * R_Q_M, info
    # photos were taken, and each one crossed the federation into the RCU's store
    assert s["photos_captured"] > 0, info
    assert s["photos_received"] == s["photos_captured"], info
