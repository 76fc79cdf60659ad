"""A member whose agent freezes in the single file is not closed on, judged by the simulators' truth.

The bridge-ch6 loopback (3 real `skynet sitl`, 3 real agents, gateway, RCU) at speed-up 2. Once the
formation flies in single file through the pier 5 / light pole 4 passage (the alignment IWP, plan
times [t2, t3]), the agent of the member at the head of the file is SIGSTOPped for FREEZE_S: it
stops publishing its state while its vehicle flies on its last GUIDED target for GUID_TIMEOUT and
then stops (the agent sets GUID_TIMEOUT = 1 s of the vehicle's clock). The members behind it must
not close on it: the smallest distance between any two vehicles over the whole run, from the SITLs'
ground-truth logs, stays >= 2 r_Q (thesis eq. 6.1).

On the old code the others presumed the silent member's progress for the failsafe's stale_s (1 s of
wall clock = 2 s of plan time at this speed-up, twice the vehicle's coast), then braked: the second
in the file ran into the first. Now a silent member's progress is presumed only for the horizon of
agent/neighbours.progress_horizon_s; past it the others brake and wait.

After SIGCONT the head's vehicle is metres ahead of its frozen reference and every member adopts the
slowest progress (the head's). The mesh must come back at once: the others gave the frozen peer up
after the 1 s lease, and with both sides of a pair dialling each other Zenoh could merge the
reconnect into the stale transport and leave the pair deaf to each other for good
(eclipse-zenoh/zenoh#2806: 4 of 10 loaded runs, one at 0.71 m on the truth); the loopback dials
each pair from one side (0 of 10), and the members' longest silences are checked.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import pathlib
import signal
import time

import numpy as np
import pytest

from loopback.report import summarise
from loopback.report.read import iter_mcap
from loopback.run import LoopbackRun
from skynet.messages import Phase
from skynet.plan import Plan

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
SPEEDUP = 2.0
R_Q_M = 0.5
#: The freeze, wall s: longer than the old presumption (stale_s = 1 s) plus the braking that follows
#: it (rate 1 -> 0 at 0.6/s: 1.7 plan s = 0.8 wall s), so the old closing shows in full; shorter than
#: the vehicle's own companion-link failsafe (FS_GCS_TIMEOUT 5 s of its clock = 2.5 s wall here), so the
#: frozen vehicle stays in GUIDED, stopped on its last target, and the flight can go on after SIGCONT
FREEZE_S = 2.2
#: Deadlines that end a hung run; they bound nothing the system is judged on. bridge-ch6 at speed-up 2
#: flies in ~60 s of wall time, ~110 s with the start-up, on this shared 2-core machine up to twice that
START_DEADLINE_S = 240.0
FILE_DEADLINE_S = 240.0
DONE_DEADLINE_S = 300.0
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

#: After the freeze every member hears every other again within the lease: the others gave the
#: frozen one up after lease_ms (1 s) and its dialler re-opens the transport at once; a longer
#: silence between two members is a mesh link that did not come back (eclipse-zenoh/zenoh#2806 on
#: mutual dialling: 3.3 and 12.7 s when it healed, for good when it did not)
LINK_BACK_S = FREEZE_S + 1.0


def longest_silences(run_dir: pathlib.Path) -> dict[str, float]:
    """Per "uavA<-uavB": the longest time (s) uavA's agent logged no state of uavB, while both were
    still publishing (from the agents' MCAPs: what each one really received)."""
    arrivals: dict[str, dict[str, list[int]]] = {}
    own_end: dict[str, int] = {}
    for f in sorted((run_dir / "logs").glob("agent-uav*-*.mcap")):
        me = f.name.split("-")[1]
        heard = arrivals.setdefault(me, {})
        for topic, _schema, t, _data in iter_mcap(f):
            parts = topic.split("/")
            if len(parts) > 4 and parts[2] == "neighbours" and parts[4] == "state":
                heard.setdefault(parts[3], []).append(t)
            elif topic == f"/{me}/state":
                own_end[me] = t
    out = {}
    for me, heard in arrivals.items():
        for who, ts in heard.items():
            end = min(own_end.get(me, ts[-1]), own_end.get(who, ts[-1]))
            gaps = [b - a for a, b in zip(ts, ts[1:])] + [max(end - ts[-1], 0)]
            out[f"{me}<-{who}"] = round(max(gaps) / 1e9, 2)
    return out


def args_for(out: pathlib.Path) -> argparse.Namespace:
    return argparse.Namespace(mission=str(MISSION), uavs=None, speedup=SPEEDUP, autopilot="builtin", out=str(out),
                              json=True, timeout=900.0, seed=1, no_report=True, emulate_4g=False, secure=False)


def head_of_file(plan: Plan) -> tuple[int, float, float]:
    """The member furthest ahead along the path in the alignment IWP's single file, and the plan
    times (t2, t3) the file is fully formed over."""
    iwp = next(r for r in plan.iwps if str(r.shape.value if hasattr(r.shape, "value") else r.shape) == "alignment")
    t2, t3 = iwp.t[1], iwp.t[2]
    mid = 0.5 * (t2 + t3)
    c_pos, c_vel, _yaw, _rate = plan.centroid_reference(mid)
    fwd = np.asarray(c_vel) / max(float(np.linalg.norm(c_vel)), 1e-9)
    ahead = {m: float(np.dot(plan.reference(m, mid)[0] - c_pos, fwd)) for m in plan.uav_ids}
    return max(ahead, key=ahead.get), t2, t3


async def until(run: LoopbackRun, pred, timeout: float, what: str) -> None:
    assert await run.wait(pred, timeout, what), f"{what} not within {timeout:.0f} s"


def test_frozen_head_of_file_is_not_closed_on(tmp_path):
    out = tmp_path / "run"
    # the others hold (not "continue") for the silent member while it is frozen
    extra = {u: {"failsafe": {"hold_timeout_s": 60.0}} for u in (1, 2, 3)}

    async def flight() -> dict:
        facts: dict = {}
        async with LoopbackRun(args_for(out), out, agent_extra=extra) as run:
            await run.start()
            plan = Plan.from_json((out / "rcu" / "plan.json").read_text())
            head, t2, t3 = head_of_file(plan)
            facts.update(head=head, t2=t2, t3=t3)
            await run.takeoff()
            # the file is formed: every member past t2 (the status carries each one's progress)
            await until(run, lambda st: len(st) == 3 and all(
                m.phase is Phase.FORMATION and m.progress_s >= t2 for m in st.values()),
                START_DEADLINE_S + FILE_DEADLINE_S, "the single file formed")
            name = f"agent-uav{head}"
            t_stop = time.monotonic()
            run.kill(name, signal.SIGSTOP)
            facts["frozen_at_s"] = {u: m.progress_s for u, m in run.statuses.items()}
            await asyncio.sleep(FREEZE_S)
            # the fault happened: no status of the frozen member arrived while it was stopped
            facts["head_status_gap_s"] = round(time.monotonic() - max(run.status_t[head], t_stop), 2)
            facts["others_phase"] = {u: m.phase.value for u, m in run.statuses.items() if u != head}
            run.kill(name, signal.SIGCONT)
            facts["completed"] = await run.wait_done(DONE_DEADLINE_S)
        return facts

    facts = asyncio.run(flight())
    summary = summarise(out)
    facts["longest_silence_s"] = silences = longest_silences(out)
    info = json.dumps({"facts": facts, "summary": {k: summary.get(k) for k in (
        "min_separation_m", "separation_source", "completed", "formation_max_m")}}, default=str)
    print(info)
    # the freeze was real: the head's status (2 Hz) stopped for about the whole freeze
    assert facts["head_status_gap_s"] >= FREEZE_S - 0.5, info
    assert summary.get("separation_source") == "simulation truth", info
    # every member heard every other one, before the freeze, through it (the frozen one is silent
    # for the freeze) and after it: no link stayed down
    assert len(silences) == 6 and max(silences.values()) <= LINK_BACK_S, info
    # thesis eq. 6.1, on the vehicles' true positions
    assert summary["min_separation_m"] is not None and summary["min_separation_m"] >= 2 * R_Q_M, info
