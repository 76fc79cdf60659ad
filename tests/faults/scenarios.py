"""Fault scenarios: each one a short loopback mission with one fault injected.

``await SCENARIOS[name](run_dir)`` flies the bridge-ch6 mission at speed-up 2
through :class:`loopback.run.LoopbackRun` (real processes), injects the
fault and returns a :class:`FaultResult`: when it was injected (s after
take-off), how long until the system showed it (detected), how long from the
end of the fault until the system was whole again (recovered), the minimum
UAV separation, photos lost and duplicated, whether the mission completed,
and scenario-specific ``facts``. The tests (tests/faults/test_*.py) assert
on it; bench/faults.py prints one row per scenario.

A scenario needing what this machine cannot give raises :class:`Unavailable`
(the tests skip with its reason).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import errno
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable

from skynet.mcapjson import decode_logged  # the logs' mesh messages are JSON (older logs msgpack)

ROOT = pathlib.Path(__file__).resolve().parents[2]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
SPEEDUP = 2.0
R_Q_M = 0.5
HOLD_TIMEOUT_S = 60.0  # the others hold (not continue) through every fault here
# Deadlines of the waits below. They end a hung run; they bound nothing the system is judged
# on (bench/faults.py reports the times). Each is at least twice what it covers on this
# machine: bridge-ch6 at speed-up 2 flies in ~60 s of wall time (~110 s with the start-up).
#: A phase of the mission begins or resumes (take-off to formation: ~15 s; a restarted agent: ~5 s)
PHASE_DEADLINE_S = 120.0
#: The system shows a fault: the others HOLD once a neighbour is stale_s (1 s) silent; a queue
#: grows at the next photo (a few s apart); drops count at the first rogue sample
REACT_DEADLINE_S = 30.0
#: The queues drain after a restart (~10 photos of ~55 kB on loopback)
DRAIN_DEADLINE_S = 120.0
#: The rest of the mission is flown (at most the whole flight, ~60 s)
MISSION_DEADLINE_S = 200.0
#: From take-off to done (a flight with a fault, its outage and its recovery)
FLIGHT_DEADLINE_S = 300.0
#: The loopback's own --timeout (the whole run, start-up included)
RUN_TIMEOUT_S = 420.0
#: The RCU scenario's disk poll: a queued photo waits at least the RCU's durable store (an fsync)
#: and a mesh round trip before its ack removes it, so 2 ms sees it
QUEUE_POLL_S = 0.002


class Unavailable(RuntimeError):
    """This machine cannot inject the fault (the reason says why)."""


@dataclasses.dataclass
class FaultResult:
    name: str
    completed: bool = False
    injected_at_s: float | None = None      # after take-off was commanded
    detected_after_s: float | None = None   # after injection
    recovered_after_s: float | None = None  # after the fault ended (restart, heal)
    min_separation_m: float | None = None
    captured: int = 0                       # photos the agents queued (distinct ids)
    stored: int = 0                         # photos in the RCU store
    lost: int = 0                           # captured but not stored
    duplicates: int = 0                     # index rows beyond one per photo + orphan files
    store_ok: bool = False                  # PhotoStore.verify(): no missing or corrupt file
    mesh_p99_ms: float | None = None        # mesh latency p99 (the machine sets it: reported, not bounded)
    phases: dict[int, list[str]] = dataclasses.field(default_factory=dict)
    facts: dict = dataclasses.field(default_factory=dict)
    run_dir: str = ""
    duration_s: float = 0.0

    def row(self) -> list[str]:
        def f(v, fmt="{:.1f}"):
            return "-" if v is None else fmt.format(v)

        return [self.name, f(self.injected_at_s), f(self.detected_after_s), f(self.recovered_after_s),
                f(self.min_separation_m, "{:.2f}"), f(self.mesh_p99_ms), str(self.lost), str(self.duplicates),
                "yes" if self.completed else "NO"]


def make_args(out: pathlib.Path, **kw) -> argparse.Namespace:
    a = dict(mission=str(MISSION), uavs=None, speedup=SPEEDUP, autopilot="builtin", out=str(out), json=True,
             timeout=RUN_TIMEOUT_S, seed=1, no_report=True, emulate_4g=False, secure=False)
    a.update(kw)
    return argparse.Namespace(**a)


# --------------------------------------------------------------------------- after the flight


def photo_accounting(out: pathlib.Path) -> dict:
    """Captured photo ids (the agents' /uavN/agent/photo events) against the RCU store."""
    from rcu.intake import PhotoStore
    from loopback.report import iter_mcap

    captured: set[str] = set()
    for f in sorted((out / "logs").glob("agent-uav*.mcap")):
        for topic, _schema, _t, data in iter_mcap(f):
            if topic.endswith("/agent/photo"):  # /uavN/agent/photo
                with contextlib.suppress(ValueError):
                    ev = json.loads(data)
                    if "photo_id" in ev:
                        captured.add(str(ev["photo_id"]))
    with PhotoStore(out / "rcu") as ps:
        ids = ps.photo_ids()
        rep = ps.verify()
    stored = set(ids)
    return {"captured": captured, "stored": stored, "rows": len(ids), "verify": rep,
            "lost": sorted(captured - stored), "duplicates": len(ids) - len(stored) + len(rep.orphans)}


def separation(out: pathlib.Path, observer: int | None = None) -> float | None:
    """Minimum pairwise UAV distance. loopback.report's when it has the SITLs'
    truth, or without ``observer`` (each UAV's own states at their own
    t_ns). Else, with ``observer``: from that
    agent's MCAP only, every state (its own and the others' received) at the
    observer's receive time, so a sender whose wall clock jumps cannot skew it."""
    import numpy as np

    from loopback.report import iter_mcap, summarise
    from skynet import messages

    summary = summarise(out)
    if observer is None or summary.get("separation_source") == "simulation truth":
        return summary.get("min_separation_m")
    tracks: dict[int, list[tuple[float, np.ndarray]]] = {}
    for f in sorted((out / "logs").glob(f"agent-uav{observer}-*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic.endswith("/state"):  # /uavN/state (its own), /uavN/neighbours/uavM/state
                with contextlib.suppress(messages.WireError, ValueError):
                    st = decode_logged(messages.UavState, data)
                    if topic not in (f"/uav{observer}/state", f"/uav{observer}/neighbours/uav{st.uav_id}/state"):
                        continue
                    tracks.setdefault(st.uav_id, []).append((t / 1e9, np.asarray(st.pos_enu_m)))
    if len(tracks) < 2:
        return None
    t0 = max(v[0][0] for v in tracks.values())
    t1 = min(v[-1][0] for v in tracks.values())
    grid = np.arange(t0, t1, 0.05)
    pos = {}
    for uid, v in tracks.items():
        v.sort(key=lambda x: x[0])
        t = np.array([x[0] for x in v])
        p = np.array([x[1] for x in v])
        pos[uid] = np.stack([np.interp(grid, t, p[:, i]) for i in range(3)], -1)
    uids = sorted(pos)
    return min(float(np.min(np.linalg.norm(pos[a] - pos[b], axis=1)))
               for i, a in enumerate(uids) for b in uids[i + 1:])


def agent_phases(out: pathlib.Path) -> dict[int, list[str]]:
    """Each agent's phase sequence (every MCAP of it, in file order)."""
    from loopback.report import iter_mcap

    phases: dict[int, list[str]] = {}
    for f in sorted((out / "logs").glob("agent-uav*.mcap")):
        uid = int(f.name.split("-")[1][3:])
        for topic, _schema, _t, data in iter_mcap(f):
            if topic.endswith("/agent/phase"):  # /uavN/agent/phase
                phases.setdefault(uid, []).append(json.loads(data)["new"])
    return phases


def agent_events(out: pathlib.Path, uid: int, topic_name: str) -> list[tuple[int, dict]]:
    from loopback.report import iter_mcap

    evs = []
    for f in sorted((out / "logs").glob(f"agent-uav{uid}-*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic.endswith(topic_name):  # /uavN + the agent's event topic
                with contextlib.suppress(ValueError):
                    evs.append((t, json.loads(data)))
    return evs


# --------------------------------------------------------------------------- the runner


Inject = Callable[["object", FaultResult, float], Awaitable[None]]


async def fly(name: str, out: pathlib.Path, inject: Inject, *, observer: int | None = None,
              run_kw: dict | None = None, setup=None, teardown=None) -> FaultResult:
    """Start a loopback run, take off, ``await inject(run, result, t_takeoff)``,
    wait for the mission to complete, stop everything, then account."""
    from loopback.run import LoopbackRun

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    res = FaultResult(name, run_dir=str(out))
    kw = dict(run_kw or {})
    kw.setdefault("agent_extra", {})
    for uid in (1, 2, 3):
        kw["agent_extra"].setdefault(uid, {}).setdefault("failsafe", {}).setdefault("hold_timeout_s", HOLD_TIMEOUT_S)
    t0 = time.monotonic()
    if setup is not None:
        setup(out)
    try:
        run = LoopbackRun(make_args(out), out, **kw)
        run.watch_dead = False  # children are killed on purpose here
        try:
            await run.start()
            t_takeoff = run.elapsed()
            await run.takeoff()
            await inject(run, res, t_takeoff)
            res.completed = await run.wait_done(timeout=FLIGHT_DEADLINE_S)
            res.facts["status_photos"] = {u: {"captured": m.photos_captured, "acked": m.photos_acked}
                                          for u, m in sorted(run.statuses.items())}
        finally:
            await run.close()
            res.facts["exit_codes"] = run.summary.get("exit_codes")
    finally:
        if teardown is not None:
            teardown(out)
    acc = photo_accounting(out)
    res.captured, res.stored = len(acc["captured"]), len(acc["stored"])
    res.lost, res.duplicates = len(acc["lost"]), acc["duplicates"]
    res.store_ok = acc["verify"].ok
    res.facts["lost_ids"] = acc["lost"][:10]
    res.facts["verify"] = dataclasses.asdict(acc["verify"])
    res.min_separation_m = separation(out, observer)
    from loopback.report import summarise

    lat = summarise(out).get("mesh_latency_ms") or {}
    res.mesh_p99_ms = lat.get("p99")
    res.phases = agent_phases(out)
    res.duration_s = round(time.monotonic() - t0, 1)
    return res


async def until(run, pred, timeout: float, what: str) -> float:
    """Seconds until ``pred(statuses)``; AssertionError on timeout."""
    t0 = time.monotonic()
    if not await run.wait(pred, timeout, what):
        raise AssertionError(f"{what} not within {timeout:.0f} s: "
                             + str({u: (s.phase.value, s.health, s.photo_queue) for u, s in run.statuses.items()}))
    return time.monotonic() - t0


def _phase(st, uid):
    return st[uid].phase.value if uid in st else None


def _in_formation(progress_s: float = 2.0):
    def pred(st):
        return len(st) == 3 and all(m.phase.value == "formation" and m.progress_s > progress_s for m in st.values())
    return pred


def _flying_on(st) -> bool:
    return len(st) == 3 and all(m.phase.value in ("formation", "land", "done") for m in st.values())


def _drained(st) -> bool:
    return len(st) == 3 and all(m.photo_queue == 0 for m in st.values())


# --------------------------------------------------------------------------- 1. gateway


async def gateway_restart(out: pathlib.Path) -> FaultResult:
    """The gateway (router) SIGKILLed mid-formation, restarted 6 s later. The
    agents are peers linked directly: they keep flying (no HOLD); photos
    queue (the RCU is behind the router), then drain."""

    async def inject(run, res, t_to):
        await until(run, _in_formation(1.0), PHASE_DEADLINE_S, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        t_kill = time.monotonic()
        run.kill("gateway")
        peak = 0
        t_detect = None
        # the outage: 6 s, several photos apart, so photos queue; then, until a queue is seen,
        # up to REACT_DEADLINE_S more (the gateway stays down until the fault is shown)
        t_end = time.monotonic() + 6.0
        while time.monotonic() < t_end or t_detect is None and time.monotonic() < t_end + REACT_DEADLINE_S:
            q = sum(m.photo_queue for m in run.statuses.values())
            if q > 0 and t_detect is None:
                t_detect = time.monotonic() - t_kill
            peak = max(peak, q)
            holds = [u for u, m in run.statuses.items() if m.phase.value == "hold"]
            res.facts.setdefault("held_during_outage", set()).update(holds)
            await asyncio.sleep(0.1)
        res.detected_after_s = t_detect
        res.facts["queue_peak"] = peak
        res.facts["outage_s"] = round(time.monotonic() - t_kill, 1)
        await run.restart("gateway")
        t_up = time.monotonic()
        await until(run, lambda st: _drained(st) and sum(m.photos_acked for m in st.values()) > 0, DRAIN_DEADLINE_S,
                    "queues drained after the gateway restart")
        res.recovered_after_s = time.monotonic() - t_up
        res.facts["held_during_outage"] = sorted(res.facts["held_during_outage"])

    return await fly("gateway killed + restarted", out, inject, run_kw={"gcs_direct": True})


# --------------------------------------------------------------------------- 2. rcu


def queued_on_disk(out: pathlib.Path) -> dict[int, list[pathlib.Path]]:
    """Each agent's queued photos: the PhotoQueue's files under ``out``/queue/uavN (agent/forwarder)."""
    q = {}
    for d in sorted((out / "queue").glob("uav*")):
        with contextlib.suppress(OSError, ValueError):
            q[int(d.name[3:])] = sorted(p for p in d.iterdir() if p.suffix == ".photo")
    return q


def photo_ids_of(files: list[pathlib.Path]) -> tuple[list[str], int]:
    """Photo ids of queued files still there, and how many had gone (acknowledged meanwhile)."""
    from skynet import messages

    ids, gone = [], 0
    for f in files:
        try:
            ids.append(messages.Photo.decode(f.read_bytes()).photo_id)
        except FileNotFoundError:
            gone += 1
    return ids, gone


async def rcu_restart(out: pathlib.Path) -> FaultResult:
    """The RCU SIGKILLed mid-intake: once it has stored a photo and the moment
    an agent's photo queue on disk holds one not yet acknowledged; restarted
    on the same store 4 s later. Every queued photo then arrives."""
    from rcu.intake import PhotoStore

    def stored_ids() -> set[str]:
        try:
            with PhotoStore(out / "rcu") as ps:
                return set(ps.photo_ids())
        except Exception:  # noqa: BLE001 - not created yet
            return set()

    def kill_when_queued(deadline_s: float) -> dict[int, list[pathlib.Path]] | None:
        # a thread polling the queue directories, so the kill follows the sight at once
        end = time.monotonic() + deadline_s
        while time.monotonic() < end:
            q = {u: f for u, f in queued_on_disk(out).items() if f}
            if q:
                run.kill("rcu")
                return q
            time.sleep(QUEUE_POLL_S)
        return None

    run = None

    async def inject(r, res, t_to):
        nonlocal run
        run = r
        await until(run, lambda st: len(st) == 3 and sum(m.photos_captured for m in st.values()) >= 1
                    and len(stored_ids()) >= 1, MISSION_DEADLINE_S, "the first photo stored")
        at_kill = await asyncio.to_thread(kill_when_queued, MISSION_DEADLINE_S)
        if at_kill is None:
            raise AssertionError("no photo was ever queued on disk while the RCU ran")
        res.injected_at_s = run.elapsed() - t_to
        t_kill = time.monotonic()
        in_queue, acked_meanwhile = photo_ids_of([f for fs in at_kill.values() for f in fs])
        await asyncio.to_thread(run.child("rcu").popen.wait, 10)
        store_at_kill = stored_ids()
        res.facts["stored_at_kill"] = len(store_at_kill)
        res.facts["queue_at_kill"] = {u: len(f) for u, f in at_kill.items()}
        res.facts["queued_at_kill_ids"] = in_queue
        res.facts["acked_in_flight_at_kill"] = acked_meanwhile  # ack already on its way when killed
        res.facts["unstored_at_kill"] = sorted(set(in_queue) - store_at_kill)
        res.detected_after_s = await until(run, lambda st: sum(m.photo_queue for m in st.values()) > 0, REACT_DEADLINE_S,
                                           "the agents report queued photos")
        await asyncio.sleep(max(0.0, 4.0 - (time.monotonic() - t_kill)))
        res.facts["queue_at_restart"] = sum(m.photo_queue for m in run.statuses.values())
        await run.restart("rcu")
        t_up = time.monotonic()
        await until(run, _drained, DRAIN_DEADLINE_S, "queues drained after the RCU restart")
        res.recovered_after_s = time.monotonic() - t_up

    res = await fly("rcu SIGKILL mid-intake", out, inject)
    final = stored_ids()
    res.facts["queued_at_kill_missing"] = sorted(set(res.facts.get("queued_at_kill_ids", [])) - final)
    return res


# --------------------------------------------------------------------------- 3. partition


NS = "skyfault"
VETH_HOST, VETH_NS = "skyf0", "skyf1"
HOST_IP, NS_IP = "10.231.77.1", "10.231.77.2"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=20)


def netns_setup(out: pathlib.Path) -> None:
    """A namespace for uav3 (its sitl and agent) behind a veth pair; Unavailable if not permitted."""
    if shutil.which("ip") is None:
        raise Unavailable("no `ip` command")
    netns_teardown(out)
    try:
        _ip("netns", "add", NS)
        _ip("link", "add", VETH_HOST, "type", "veth", "peer", "name", VETH_NS)
        _ip("link", "set", VETH_NS, "netns", NS)
        _ip("addr", "add", f"{HOST_IP}/30", "dev", VETH_HOST)
        _ip("link", "set", VETH_HOST, "up")
        _ip("-n", NS, "addr", "add", f"{NS_IP}/30", "dev", VETH_NS)
        _ip("-n", NS, "link", "set", VETH_NS, "up")
        _ip("-n", NS, "link", "set", "lo", "up")
    except (subprocess.CalledProcessError, OSError) as exc:
        netns_teardown(out)
        raise Unavailable(f"network namespaces not permitted here: "
                          f"{getattr(exc, 'stderr', '') or exc}".strip()) from None


def netns_teardown(_out: pathlib.Path) -> None:
    for args in (("link", "del", VETH_HOST), ("netns", "del", NS)):
        with contextlib.suppress(subprocess.CalledProcessError, OSError):
            _ip(*args)


async def partition(out: pathlib.Path) -> FaultResult:
    """uav3 (agent and vehicle in their own network namespace) cut off for
    5 s mid-formation by taking its veth link down, then healed."""

    async def inject(run, res, t_to):
        await until(run, _in_formation(1.0), PHASE_DEADLINE_S, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        _ip("link", "set", VETH_HOST, "down")
        t_cut = time.monotonic()
        res.detected_after_s = await until(
            run, lambda st: _phase(st, 1) == "hold" and _phase(st, 2) == "hold", REACT_DEADLINE_S, "uav1 and uav2 hold")
        # the holders brake along the path first: the keeper's rate slews from 1 to 0 at
        # brake_slew_per_s = 0.6/s, 1.7 s of plan time = 0.83 s of wall time at --speedup 2;
        # 1.5 s covers it and the 0.5 s status period; then their progress stays put
        await asyncio.sleep(1.5)
        progress = {u: run.statuses[u].progress_s for u in (1, 2)}
        await asyncio.sleep(max(1.5, 5.0 - (time.monotonic() - t_cut)))
        # frozen: over >= 1.5 s of wall time (3 s of plan time) a progress moving at even 3 %
        # of the plan's rate would pass 0.1 s; in HOLD the rate is 0
        res.facts["frozen_progress"] = all(abs(run.statuses[u].progress_s - progress[u]) < 0.1 for u in (1, 2))
        _ip("link", "set", VETH_HOST, "up")
        t_heal = time.monotonic()
        res.recovered_after_s = await until(
            # uav3's status must postdate the heal by one status period (2 Hz): its own, fresh
            run, lambda st: _flying_on(st) and run.status_t.get(3, 0.0) > t_heal + 0.5 and all(
                m.phase.value != "hold" for m in st.values()), PHASE_DEADLINE_S, "the formation re-forms")

    def setup(o):
        netns_setup(o)

    ns_exec = ["ip", "netns", "exec", NS]
    return await fly("partition of uav3", out, inject, setup=setup, teardown=netns_teardown,
                     run_kw={"listen_host": "0.0.0.0", "endpoints": {3: (NS_IP, HOST_IP)},
                             "prefix": {"sitl-uav3": ns_exec, "agent-uav3": ns_exec}})


# --------------------------------------------------------------------------- 4. agent supervisor


def truth(out: pathlib.Path, uid: int) -> list[tuple[int, dict]]:
    """The SITL's ground truth of ``uid`` (logs/sitl-uavN.mcap, /uavN/sitl/truth): (wall t_ns, record)."""
    from loopback.report import iter_mcap

    rows = []
    for f in sorted((out / "logs").glob(f"sitl-uav{uid}*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic.endswith("/sitl/truth"):  # /uavN/sitl/truth
                with contextlib.suppress(ValueError):
                    rows.append((t, json.loads(data)))
    rows.sort(key=lambda r: r[0])
    return rows


async def agent_restart(out: pathlib.Path) -> FaultResult:
    """uav2's agent SIGKILLed mid-formation and supervised by the shipped
    unit's policy (deploy/systemd/skynet-agent@.service: Restart= and
    RestartSec= read from the file): restarted only if its exit status
    qualifies, after RestartSec. The vehicle's drift while its agent was
    dead is read from the SITL's ground truth."""
    import numpy as np

    from .unit import read_policy, systemd_running

    policy = read_policy()
    no_systemd = systemd_running()
    marks = {}

    async def supervise(run, res, child) -> None:
        rc = await asyncio.to_thread(child.popen.wait, 30)
        t_exit = time.monotonic()
        res.facts["exit_status"] = rc
        res.facts["exit_class"] = policy.exit_class(rc)
        res.facts["restarted_by_policy"] = policy.restarts(rc)
        if not policy.restarts(rc):
            return
        await asyncio.sleep(policy.restart_sec_s)
        res.facts["restart_delay_s"] = round(time.monotonic() - t_exit, 3)
        marks["restart_ns"] = time.time_ns()
        await run.restart("agent-uav2")

    async def inject(run, res, t_to):
        await until(run, _in_formation(2.0), PHASE_DEADLINE_S, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        res.facts["err_m_at_kill"] = run.statuses[2].formation_err_m
        child = run.child("agent-uav2")
        marks["kill_ns"] = time.time_ns()
        run.kill("agent-uav2")
        t_kill = time.monotonic()
        sup = asyncio.create_task(supervise(run, res, child))
        res.detected_after_s = await until(
            run, lambda st: _phase(st, 1) == "hold" and _phase(st, 3) == "hold", REACT_DEADLINE_S, "the others hold")
        await sup
        if not res.facts["restarted_by_policy"]:
            return
        res.facts["down_s"] = round(time.monotonic() - t_kill, 1)
        t_up = time.monotonic()
        res.recovered_after_s = await until(
            run, lambda st: _flying_on(st) and all(m.phase.value != "hold" for m in st.values()), PHASE_DEADLINE_S, "resumed")
        res.facts["restart_to_resume_s"] = round(time.monotonic() - t_up, 1)

    res = await fly("agent SIGKILL + unit-policy restart", out, inject)
    res.facts["unit"] = {"restart": policy.restart, "restart_sec_s": policy.restart_sec_s}
    res.facts["supervisor"] = ("harness applying the unit's policy: " + no_systemd) if no_systemd else \
        "harness applying the unit's policy (systemd runs here; systemd-run not used by the loopback)"
    res.facts["agent_mcaps"] = len(list((out / "logs").glob("agent-uav2-*.mcap")))
    # the vehicle while its agent was dead, on the simulation's truth: from the kill to the restart
    rows = truth(out, 2)
    k0, k1 = marks.get("kill_ns"), marks.get("restart_ns")
    dead = [r for t, r in rows if k0 is not None and k1 is not None and k0 <= t <= k1]
    if dead:
        p0 = np.asarray(dead[0]["pos_enu_m"])
        res.facts["speed_at_kill_mps"] = round(float(np.linalg.norm(dead[0]["vel_enu_mps"][:2])), 2)
        res.facts["drift_while_dead_m"] = round(max(float(np.linalg.norm(np.asarray(r["pos_enu_m"]) - p0))
                                                   for r in dead), 3)
        res.facts["speed_at_restart_mps"] = round(float(np.linalg.norm(dead[-1]["vel_enu_mps"][:2])), 3)
        res.facts["dead_sim_s"] = round(dead[-1]["t_sim_s"] - dead[0]["t_sim_s"], 2)
        res.facts["modes_while_dead"] = sorted({r["mode"] for r in dead})
    return res


# --------------------------------------------------------------------------- 5. disk full


QUEUE_TMPFS = "120k"  # room for two photos (53-57 kB each in 4 kB pages), not three
QUEUE_BUDGET_BYTES = 120_000  # the byte-budget variant: the same room as the tmpfs
ENOSPC_TEXT = os.strerror(errno.ENOSPC)  # "No space left on device": what the agent's errors carry


def mount_of(path: pathlib.Path) -> str | None:
    """The /proc/self/mounts line of the file system mounted exactly at ``path`` (None if none)."""
    with contextlib.suppress(OSError):
        for line in pathlib.Path("/proc/self/mounts").read_text().splitlines():
            if line.split()[1] == str(path):
                return line
    return None


async def _disk_full(name: str, out: pathlib.Path, *, tmpfs: bool) -> FaultResult:
    """uav2's photo queue runs out of room while the RCU is down: on a 120 kB
    tmpfs (``tmpfs``: the kernel refuses the write, ENOSPC) or under a byte
    budget of the same size (the agent's own limit). Capture stops with a
    status, the agent flies on; the RCU comes back and everything queued
    arrives; the captures refused while full are counted."""
    qdir = out / "queue" / "uav2"
    mounted = {}

    def setup(o):
        if not tmpfs:
            return
        if os.geteuid() != 0:
            raise Unavailable("mounting a tmpfs needs root")
        if shutil.which("mount") is None:
            raise Unavailable("no `mount` command")
        qdir.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={QUEUE_TMPFS}", "tmpfs", str(qdir)],
                           capture_output=True, text=True, timeout=20)
        if r.returncode != 0:
            raise Unavailable(f"the kernel refused the tmpfs: {r.stderr.strip() or r.returncode}")
        mounted["line"] = mount_of(qdir)

    def teardown(o):
        if mounted:
            subprocess.run(["umount", "-l", str(qdir)], capture_output=True, timeout=20)

    async def inject(run, res, t_to):
        res.facts["mechanism"] = "tmpfs" if tmpfs else "byte budget"
        res.facts["mount"] = mount_of(qdir)  # what the agent writes to while it runs
        await until(run, lambda st: len(st) == 3 and all(m.phase.value in ("initialise", "formation")
                                                         for m in st.values()), PHASE_DEADLINE_S, "initialising")
        run.kill("rcu")
        res.injected_at_s = run.elapsed() - t_to
        res.detected_after_s = await until(run, lambda st: 2 in st and not st[2].capture_enabled, MISSION_DEADLINE_S,
                                           "uav2 stops capture")
        res.facts["health"] = run.statuses[2].health
        res.facts["phase_when_full"] = run.statuses[2].phase.value
        res.facts["queued_when_full"] = run.statuses[2].photo_queue
        await until(run, lambda st: all(m.phase.value in ("land", "done") for m in st.values()) and len(st) == 3,
                    MISSION_DEADLINE_S, "formation flown")
        await run.restart("rcu")
        t_up = time.monotonic()
        await until(run, _drained, DRAIN_DEADLINE_S, "queues drained")
        res.recovered_after_s = time.monotonic() - t_up

    run_kw = {} if tmpfs else {"agent_extra": {2: {"photos": {"budget_bytes": QUEUE_BUDGET_BYTES}}}}
    res = await fly(name, out, inject, setup=setup, teardown=teardown, run_kw=run_kw)
    cam = agent_events(out, 2, "/agent/camera")
    res.facts["triggers_skipped"] = sum(1 for _t, ev in cam if "skipped" in ev)
    res.facts["refused_while_full"] = sum(1 for _t, ev in cam if ev.get("error") == "queue full")
    res.facts["capture_errors_other"] = sum(1 for _t, ev in cam if ev.get("error") not in (None, "queue full"))
    res.facts["queued_uav2"] = len({ev.get("photo_id") for _t, ev in agent_events(out, 2, "/agent/photo")})
    res.facts["camera_jpegs_uav2"] = len(list((out / "photos" / "uav2").glob("*.jp*g")))
    err = out / "logs" / "agent-uav2.stderr"
    res.facts["enospc_log_lines"] = (sum(ENOSPC_TEXT in ln for ln in err.read_text(errors="replace").splitlines())
                                     if err.exists() else 0)
    return res


async def disk_full(out: pathlib.Path) -> FaultResult:
    return await _disk_full("disk full (uav2 queue on a 120 kB tmpfs)", out, tmpfs=True)


async def disk_budget(out: pathlib.Path) -> FaultResult:
    return await _disk_full("queue budget full (uav2, 120 kB)", out, tmpfs=False)


# --------------------------------------------------------------------------- 6. flood


ROGUE = r"""
import os, random, signal, sys, time
import zenoh
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
site, rate, dur, eps = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4:]
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", repr(list(eps)).replace("'", '"'))
conf.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(conf)
pubs = [s.declare_publisher(f"skynet/{site}/uav/{u}/state") for u in (1, 2, 3)]
rnd = random.Random(7)
big = os.urandom(64 * 1024)
print("rogue ready", flush=True)
n, t0 = 0, time.monotonic()
try:
  while time.monotonic() - t0 < dur:
      for _ in range(100):
          k = n % 100
          if k == 0:
              payload = big                                   # oversized
          elif k < 50:
              payload = os.urandom(rnd.randrange(1, 200))     # random bytes
          else:
              payload = b"\x93\x01" + os.urandom(rnd.randrange(0, 60))  # msgpack-looking
          pubs[n % 3].put(payload)
          n += 1
      lag = n / rate - (time.monotonic() - t0)
      if lag > 0:
          time.sleep(lag)
finally:
  dt = time.monotonic() - t0
  print(f"rogue sent {n} in {dt:.1f} s: {n / dt:.0f} Hz", flush=True)
"""


async def flood(out: pathlib.Path) -> FaultResult:
    """A rogue local peer floods uav1..3's state keys with malformed and
    oversized payloads at 10 kHz from take-off to landing."""
    from loopback.report import summarise

    rogue_log = out / "logs" / "rogue.stdout"
    window = [0, 0]  # wall t_ns of the flood's start and end

    async def inject(run, res, t_to):
        eps = [run.gw_ep.replace("0.0.0.0", "127.0.0.1"), *run.agent_eps.values()]
        res.injected_at_s = run.elapsed() - t_to
        rogue_log.parent.mkdir(parents=True, exist_ok=True)
        fh = open(rogue_log, "w")
        proc = subprocess.Popen([sys.executable, "-c", ROGUE, run.site, "10000", "600", *eps],
                                stdout=fh, stderr=subprocess.STDOUT)
        t0 = time.monotonic()
        window[0] = time.time_ns()
        try:
            res.detected_after_s = await until(run, lambda st: len(st) == 3 and all(m.drops > 0 for m in st.values()),
                                               REACT_DEADLINE_S, "drops counted by every agent")
            await until(run, lambda st: len(st) == 3 and all(m.phase.value in ("land", "done") for m in st.values()),
                        MISSION_DEADLINE_S, "formation flown under the flood")
            res.facts["flood_s"] = round(time.monotonic() - t0, 1)
            res.facts["drops"] = {u: m.drops for u, m in run.statuses.items()}
        finally:
            proc.terminate()
            await asyncio.to_thread(proc.wait, 20)
            window[1] = time.time_ns()
            fh.close()
        t_stop = time.monotonic()
        await until(run, lambda st: run.done(), MISSION_DEADLINE_S, "mission done")
        res.recovered_after_s = time.monotonic() - t_stop
        res.facts["holds"] = sorted(u for u, m in run.statuses.items() if m.phase.value == "hold")

    res = await fly("garbage + flood 10 kHz", out, inject)
    s = summarise(out)
    res.facts["mesh_latency_ms"] = s.get("mesh_latency_ms")
    res.facts["formation_rms_m"] = s.get("formation_rms_m")
    res.facts["rogue"] = rogue_log.read_text().strip().splitlines()[-1:] if rogue_log.exists() else []
    res.facts["states_during_flood"] = {o: states_received(out, o, window) for o in (1, 2, 3)}
    return res


def states_received(out: pathlib.Path, observer: int, window: list[int]) -> dict[int, int]:
    """Valid UavStates of the other UAVs that ``observer``'s agent logged within ``window`` (wall t_ns)."""
    from loopback.report import iter_mcap
    from skynet import messages

    n: dict[int, int] = {}
    for f in sorted((out / "logs").glob(f"agent-uav{observer}-*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic.endswith("/state") and window[0] <= t <= window[1]:
                with contextlib.suppress(messages.WireError, ValueError):
                    st = decode_logged(messages.UavState, data)
                    if st.uav_id != observer:
                        n[st.uav_id] = n.get(st.uav_id, 0) + 1
    return n


# --------------------------------------------------------------------------- 7. wall clock


#: The step, s: five times the failsafe's stale_s (1 s, agent/config.py), so an agent
#: that judged a neighbour's freshness by the sender's wall time would drop uav2 and HOLD
CLOCK_STEP_S = 5.0


async def clock_jump(out: pathlib.Path) -> FaultResult:
    """uav2's agent runs with tests/faults/clockshim.c preloaded (wall clock
    only): +5 s mid-formation, then back to +0 (a 5 s backward step), as an
    NTP step would do."""
    from .clock import REREAD_S, ShimUnavailable, build, env_for

    out.mkdir(parents=True, exist_ok=True)
    try:
        so = build(out / "clockshim")
    except ShimUnavailable as exc:
        raise Unavailable(str(exc)) from None
    off = out / "clock.offset"
    off.write_text("0\n")
    env = {"agent-uav2": env_for(so, off)}

    async def inject(run, res, t_to):
        await until(run, _in_formation(1.0), PHASE_DEADLINE_S, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        off.write_text(f"{CLOCK_STEP_S}\n")
        # the shim re-reads within REREAD_S; then 2 s more of flight on the stepped clock
        await asyncio.sleep(REREAD_S + 2.0)
        holds_fwd = sorted(u for u, m in run.statuses.items() if m.phase.value == "hold")
        off.write_text("0\n")   # a 5 s step backwards
        await asyncio.sleep(REREAD_S + 2.0)
        holds_back = sorted(u for u, m in run.statuses.items() if m.phase.value == "hold")
        res.facts["holding_after_+5s"] = holds_fwd
        res.facts["holding_after_-5s"] = holds_back
        await until(run, lambda st: run.done(), MISSION_DEADLINE_S, "mission done")

    res = await fly("wall clock +5 s / -5 s (uav2)", out, inject, observer=1, run_kw={"env": env})
    from loopback.report import iter_mcap, summarise
    from skynet import messages

    s = summarise(out)
    res.facts["formation_rms_m"] = s.get("formation_rms_m")
    res.facts["agent_stalls"] = s.get("agent_stalls")
    # the jump in the faked process itself: the shim's own lines in its stderr, and uav2's
    # states as uav1 logged them: sender times up to 5 s ahead of their arrival, then a
    # step back of 5 s from one state to the next
    err = out / "logs" / "agent-uav2.stderr"
    res.facts["shim_lines"] = [ln for ln in err.read_text(errors="replace").splitlines()
                               if ln.startswith("clockshim:")] if err.exists() else []
    rx = []
    for f in sorted((out / "logs").glob("agent-uav1-*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic == "/uav1/neighbours/uav2/state":
                with contextlib.suppress(messages.WireError):
                    rx.append((t, decode_logged(messages.UavState, data).t_ns))
    rx.sort()
    res.facts["uav2_clock_ahead_max_s"] = round(max((a - t) / 1e9 for t, a in rx), 2) if rx else None
    res.facts["uav2_clock_step_back_s"] = (round(min((b[1] - a[1]) / 1e9 for a, b in zip(rx, rx[1:])), 2)
                                           if len(rx) > 1 else None)
    return res


SCENARIOS: dict[str, Callable[[pathlib.Path], Awaitable[FaultResult]]] = {
    "gateway": gateway_restart,
    "rcu": rcu_restart,
    "partition": partition,
    "agent": agent_restart,
    "disk": disk_full,
    "disk_budget": disk_budget,
    "flood": flood,
    "clock": clock_jump,
}
