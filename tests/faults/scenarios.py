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
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable

ROOT = pathlib.Path(__file__).resolve().parents[2]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
SPEEDUP = 2.0
R_Q_M = 0.5
HOLD_TIMEOUT_S = 60.0  # the others hold (not continue) through every fault here
FAKETIME_LIB = pathlib.Path("/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1")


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
    phases: dict[int, list[str]] = dataclasses.field(default_factory=dict)
    facts: dict = dataclasses.field(default_factory=dict)
    run_dir: str = ""
    duration_s: float = 0.0

    def row(self) -> list[str]:
        def f(v, fmt="{:.1f}"):
            return "-" if v is None else fmt.format(v)

        return [self.name, f(self.injected_at_s), f(self.detected_after_s), f(self.recovered_after_s),
                f(self.min_separation_m, "{:.2f}"), str(self.lost), str(self.duplicates),
                "yes" if self.completed else "NO"]


def make_args(out: pathlib.Path, **kw) -> argparse.Namespace:
    a = dict(mission=str(MISSION), uavs=None, speedup=SPEEDUP, autopilot="builtin", out=str(out), json=True,
             timeout=420.0, seed=1, no_report=True, emulate_4g=False, secure=False)
    a.update(kw)
    return argparse.Namespace(**a)


# --------------------------------------------------------------------------- after the flight


def photo_accounting(out: pathlib.Path) -> dict:
    """Captured photo ids (the agents' /agent/photo events) against the RCU store."""
    from rcu.intake import PhotoStore
    from loopback.report import iter_mcap

    captured: set[str] = set()
    for f in sorted((out / "logs").glob("agent-uav*.mcap")):
        for topic, _schema, _t, data in iter_mcap(f):
            if topic == "/agent/photo":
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
    from skynet import keys, messages

    summary = summarise(out)
    if observer is None or summary.get("separation_source") == "simulation truth":
        return summary.get("min_separation_m")
    tracks: dict[int, list[tuple[float, np.ndarray]]] = {}
    for f in sorted((out / "logs").glob(f"agent-uav{observer}-*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic.endswith("/state"):
                with contextlib.suppress(messages.WireError, ValueError):
                    st = messages.UavState.decode(data)
                    if keys.parse(topic).uav_id != st.uav_id:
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
            if topic == "/agent/phase":
                phases.setdefault(uid, []).append(json.loads(data)["new"])
    return phases


def agent_events(out: pathlib.Path, uid: int, topic_name: str) -> list[tuple[int, dict]]:
    from loopback.report import iter_mcap

    evs = []
    for f in sorted((out / "logs").glob(f"agent-uav{uid}-*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic == topic_name:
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
            res.completed = await run.wait_done(timeout=300.0)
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
        await until(run, _in_formation(1.0), 120, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        t_kill = time.monotonic()
        run.kill("gateway")
        peak = 0
        t_detect = None
        t_end = time.monotonic() + 6.0
        while time.monotonic() < t_end or t_detect is None and time.monotonic() < t_end + 20:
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
        await until(run, lambda st: _drained(st) and sum(m.photos_acked for m in st.values()) > 0, 120,
                    "queues drained after the gateway restart")
        res.recovered_after_s = time.monotonic() - t_up
        res.facts["held_during_outage"] = sorted(res.facts["held_during_outage"])

    return await fly("gateway killed + restarted", out, inject, run_kw={"gcs_direct": True})


# --------------------------------------------------------------------------- 2. rcu


async def rcu_restart(out: pathlib.Path) -> FaultResult:
    """The RCU SIGKILLed once it has stored a photo and more are coming
    (mid-intake), restarted on the same store 4 s later."""
    from rcu.intake import PhotoStore

    async def inject(run, res, t_to):
        def stored() -> int:
            try:
                with PhotoStore(out / "rcu") as ps:
                    return ps.count()
            except Exception:  # noqa: BLE001 - not created yet
                return 0

        await until(run, lambda st: len(st) == 3 and sum(m.photos_captured for m in st.values()) >= 1
                    and stored() >= 1, 200, "the first photo stored")
        res.injected_at_s = run.elapsed() - t_to
        res.facts["stored_at_kill"] = stored()
        t_kill = time.monotonic()
        run.kill("rcu")
        try:
            res.detected_after_s = await until(run, lambda st: sum(m.photo_queue for m in st.values()) > 0, 30,
                                               "photos queue")
        except AssertionError:
            res.detected_after_s = None  # no photo came during the outage
        await asyncio.sleep(max(0.0, 4.0 - (time.monotonic() - t_kill)))
        res.facts["queue_at_restart"] = sum(m.photo_queue for m in run.statuses.values())
        await run.restart("rcu")
        t_up = time.monotonic()
        await until(run, _drained, 120, "queues drained after the RCU restart")
        res.recovered_after_s = time.monotonic() - t_up

    return await fly("rcu SIGKILL mid-intake", out, inject)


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
        await until(run, _in_formation(1.0), 120, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        _ip("link", "set", VETH_HOST, "down")
        t_cut = time.monotonic()
        res.detected_after_s = await until(
            run, lambda st: _phase(st, 1) == "hold" and _phase(st, 2) == "hold", 30, "uav1 and uav2 hold")
        # the holders brake along the path first (keeper brake slew: under 1 s of wall time
        # at --speedup 2), then their progress stays put
        await asyncio.sleep(1.5)
        progress = {u: run.statuses[u].progress_s for u in (1, 2)}
        await asyncio.sleep(max(1.5, 5.0 - (time.monotonic() - t_cut)))
        res.facts["frozen_progress"] = all(abs(run.statuses[u].progress_s - progress[u]) < 0.1 for u in (1, 2))
        _ip("link", "set", VETH_HOST, "up")
        t_heal = time.monotonic()
        res.recovered_after_s = await until(
            run, lambda st: _flying_on(st) and run.status_t.get(3, 0.0) > t_heal + 0.5 and all(
                m.phase.value != "hold" for m in st.values()), 90, "the formation re-forms")

    def setup(o):
        netns_setup(o)

    ns_exec = ["ip", "netns", "exec", NS]
    return await fly("partition of uav3", out, inject, setup=setup, teardown=netns_teardown,
                     run_kw={"listen_host": "0.0.0.0", "endpoints": {3: (NS_IP, HOST_IP)},
                             "prefix": {"sitl-uav3": ns_exec, "agent-uav3": ns_exec}})


# --------------------------------------------------------------------------- 4. agent supervisor


async def agent_restart(out: pathlib.Path) -> FaultResult:
    """uav2's agent SIGKILLed mid-formation; a supervisor (systemd
    Restart=always, RestartSec=1) starts it again."""

    async def inject(run, res, t_to):
        await until(run, _in_formation(2.0), 120, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        child = run.child("agent-uav2")
        run.kill("agent-uav2")
        t_kill = time.monotonic()
        res.detected_after_s = await until(
            run, lambda st: _phase(st, 1) == "hold" and _phase(st, 3) == "hold", 30, "the others hold")
        # the supervisor: restart when it is seen dead, after RestartSec
        await asyncio.to_thread(child.popen.wait, 30)
        await asyncio.sleep(1.0)
        res.facts["down_s"] = round(time.monotonic() - t_kill, 1)
        await run.restart("agent-uav2")
        t_up = time.monotonic()
        res.recovered_after_s = await until(
            run, lambda st: _flying_on(st) and all(m.phase.value != "hold" for m in st.values()), 90, "resumed")
        res.facts["restart_to_resume_s"] = round(time.monotonic() - t_up, 1)

    res = await fly("agent SIGKILL + supervisor restart", out, inject)
    # the vehicle held while its agent was dead: in uav1's log, uav2's last
    # state before the gap (the dead agent's) and its first after (the
    # restarted agent's, read from the autopilot) are at the same place
    import numpy as np

    from loopback.report import iter_mcap
    from skynet import messages

    res.facts["agent_mcaps"] = len(list((out / "logs").glob("agent-uav2-*.mcap")))
    rx = []
    for f in sorted((out / "logs").glob("agent-uav1-*.mcap")):
        for tp, _s, t, d in iter_mcap(f):
            if tp.endswith("/uav/2/state"):
                with contextlib.suppress(messages.WireError):
                    rx.append((t, messages.UavState.decode(d)))
    rx.sort(key=lambda x: x[0])
    gaps = [(b[0] - a[0], a[1], b[1]) for a, b in zip(rx, rx[1:])]
    if gaps:
        gap_ns, before, after = max(gaps, key=lambda g: g[0])
        res.facts["agent_gap_s"] = round(gap_ns / 1e9, 1)
        res.facts["drift_while_dead_m"] = round(float(np.linalg.norm(
            np.subtract(before.pos_enu_m, after.pos_enu_m))), 3)
        res.facts["speed_before_mps"] = round(float(np.linalg.norm(before.vel_enu_mps)), 2)
        res.facts["speed_when_back_mps"] = round(float(np.linalg.norm(after.vel_enu_mps)), 2)
    return res


# --------------------------------------------------------------------------- 5. disk full


QUEUE_TMPFS = "120k"  # room for two photos (53-57 kB each in 4 kB pages), not three


async def disk_full(out: pathlib.Path) -> FaultResult:
    """uav2's photo queue on a 120 kB tmpfs while the RCU is down: the queue
    fills, capture stops with a status, the agent flies on; the RCU comes
    back and everything queued arrives."""
    state = {}

    def setup(o):
        qdir = o / "queue" / "uav2"
        qdir.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={QUEUE_TMPFS}", "tmpfs", str(qdir)],
                           capture_output=True, text=True)
        state["tmpfs"] = r.returncode == 0
        state["why"] = r.stderr.strip()

    def teardown(o):
        if state.get("tmpfs"):
            subprocess.run(["umount", "-l", str(o / "queue" / "uav2")], capture_output=True)

    async def inject(run, res, t_to):
        res.facts["mechanism"] = "tmpfs" if state["tmpfs"] else f"byte budget (tmpfs refused: {state['why']})"
        await until(run, lambda st: len(st) == 3 and all(m.phase.value in ("initialise", "formation")
                                                         for m in st.values()), 120, "initialising")
        run.kill("rcu")
        res.injected_at_s = run.elapsed() - t_to
        t0 = time.monotonic()
        res.detected_after_s = await until(run, lambda st: 2 in st and not st[2].capture_enabled, 150,
                                           "uav2 stops capture")
        res.facts["health"] = run.statuses[2].health
        res.facts["phase_when_full"] = run.statuses[2].phase.value
        res.facts["queued_when_full"] = run.statuses[2].photo_queue
        await until(run, lambda st: all(m.phase.value in ("land", "done") for m in st.values()) and len(st) == 3,
                    200, "formation flown")
        del t0
        await run.restart("rcu")
        t_up = time.monotonic()
        await until(run, _drained, 120, "queues drained")
        res.recovered_after_s = time.monotonic() - t_up

    can_mount = os.geteuid() == 0 and shutil.which("mount") is not None
    if can_mount:
        setup(out)
    if not state.get("tmpfs"):
        state.setdefault("why", "not root")
    # without the tmpfs, the fallback: the queue's byte budget at the same size
    run_kw = {} if state.get("tmpfs") else {"agent_extra": {2: {"photos": {"budget_bytes": 150_000}}}}
    res = await fly("disk full (uav2 photo queue)", out, inject, teardown=teardown, run_kw=run_kw)
    skipped = agent_events(out, 2, "/agent/camera")
    res.facts["triggers_skipped"] = sum(1 for _t, ev in skipped if "skipped" in ev)
    res.facts["queue_full_events"] = sum(1 for _t, ev in skipped if ev.get("error") == "queue full")
    return res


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

    async def inject(run, res, t_to):
        eps = [run.gw_ep.replace("0.0.0.0", "127.0.0.1"), *run.agent_eps.values()]
        res.injected_at_s = run.elapsed() - t_to
        rogue_log.parent.mkdir(parents=True, exist_ok=True)
        fh = open(rogue_log, "w")
        proc = subprocess.Popen([sys.executable, "-c", ROGUE, run.site, "10000", "600", *eps],
                                stdout=fh, stderr=subprocess.STDOUT)
        t0 = time.monotonic()
        try:
            res.detected_after_s = await until(run, lambda st: len(st) == 3 and all(m.drops > 0 for m in st.values()),
                                               60, "drops counted by every agent")
            await until(run, lambda st: len(st) == 3 and all(m.phase.value in ("land", "done") for m in st.values()),
                        240, "formation flown under the flood")
            res.facts["flood_s"] = round(time.monotonic() - t0, 1)
            res.facts["drops"] = {u: m.drops for u, m in run.statuses.items()}
        finally:
            proc.terminate()
            await asyncio.to_thread(proc.wait, 20)
            fh.close()
        t_stop = time.monotonic()
        await until(run, lambda st: run.done(), 200, "mission done")
        res.recovered_after_s = time.monotonic() - t_stop
        res.facts["holds"] = sorted(u for u, m in run.statuses.items() if m.phase.value == "hold")

    res = await fly("garbage + flood 10 kHz", out, inject)
    s = summarise(out)
    res.facts["mesh_latency_ms"] = s.get("mesh_latency_ms")
    res.facts["formation_rms_m"] = s.get("formation_rms_m")
    res.facts["rogue"] = rogue_log.read_text().strip().splitlines()[-1:] if rogue_log.exists() else []
    return res


# --------------------------------------------------------------------------- 7. wall clock


def faketime_works() -> str | None:
    """None when libfaketime shifts Python's wall clock at run time and
    leaves the monotonic clock alone; else why not."""
    if not FAKETIME_LIB.exists():
        return f"{FAKETIME_LIB} missing (apt-get install faketime)"
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        rc = pathlib.Path(d) / "rc"
        rc.write_text("+100d\n")
        env = dict(os.environ, LD_PRELOAD=str(FAKETIME_LIB), FAKETIME_TIMESTAMP_FILE=str(rc),
                   FAKETIME_NO_CACHE="1", FAKETIME_DONT_FAKE_MONOTONIC="1")
        code = "import time; print(time.time(), time.monotonic())"
        try:
            a = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=30)
            b = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
            (wa, ma), (wb, mb) = (map(float, a.stdout.split())), (map(float, b.stdout.split()))
        except (ValueError, subprocess.SubprocessError, OSError) as exc:
            return f"libfaketime with Python failed: {exc}"
    if abs((wa - wb) - 100 * 86400) > 60:
        return f"libfaketime did not shift time.time() ({wa - wb:.0f} s)"
    if abs(ma - mb) > 60:
        return "libfaketime shifted the monotonic clock too"
    return None


def ensure_faketime() -> str | None:
    """Install faketime with apt if missing (bounded); None when usable, else why not."""
    if not FAKETIME_LIB.exists() and shutil.which("apt-get") and os.geteuid() == 0:
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        cmd = ["apt-get", "install", "-y", "-qq", "faketime"]
        try:
            if subprocess.run(cmd, env=env, capture_output=True, timeout=90).returncode != 0:
                subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True, timeout=90)
                subprocess.run(cmd, env=env, capture_output=True, timeout=90)
        except (subprocess.SubprocessError, OSError):
            pass
    return faketime_works()


async def clock_jump(out: pathlib.Path) -> FaultResult:
    """uav2's agent runs under libfaketime (wall clock only): +5 s mid-formation,
    then -5 s (back, i.e. a 5 s backward step), as an NTP step would do."""
    why = ensure_faketime()
    if why:
        raise Unavailable(why)
    rc = out / "faketime.rc"
    out.mkdir(parents=True, exist_ok=True)
    rc.write_text("+0\n")
    env = {"agent-uav2": {"LD_PRELOAD": str(FAKETIME_LIB), "FAKETIME_TIMESTAMP_FILE": str(rc),
                          "FAKETIME_CACHE_DURATION": "1", "FAKETIME_DONT_FAKE_MONOTONIC": "1"}}

    async def inject(run, res, t_to):
        await until(run, _in_formation(1.0), 120, "formation under way")
        res.injected_at_s = run.elapsed() - t_to
        rc.write_text("+5\n")
        await asyncio.sleep(3.0)
        holds_fwd = sorted(u for u, m in run.statuses.items() if m.phase.value == "hold")
        rc.write_text("+0\n")   # a 5 s step backwards
        await asyncio.sleep(3.0)
        holds_back = sorted(u for u, m in run.statuses.items() if m.phase.value == "hold")
        res.facts["holding_after_+5s"] = holds_fwd
        res.facts["holding_after_-5s"] = holds_back
        t_end = time.monotonic()
        await until(run, lambda st: run.done(), 200, "mission done")
        res.recovered_after_s = None
        del t_end

    res = await fly("wall clock +5 s / -5 s (uav2)", out, inject, observer=1, run_kw={"env": env})
    from loopback.report import summarise

    s = summarise(out)
    res.facts["formation_rms_m"] = s.get("formation_rms_m")
    res.facts["agent_stalls"] = s.get("agent_stalls")
    # the jump took effect: uav2's states, as uav1 logged them, carry sender times
    # up to 5 s ahead of their arrival
    from loopback.report import iter_mcap
    from skynet import messages

    ahead = []
    for f in sorted((out / "logs").glob("agent-uav1-*.mcap")):
        for topic, _schema, t, data in iter_mcap(f):
            if topic.endswith("/uav/2/state"):
                with contextlib.suppress(messages.WireError):
                    ahead.append((messages.UavState.decode(data).t_ns - t) / 1e9)
    res.facts["uav2_clock_ahead_max_s"] = round(max(ahead), 2) if ahead else None
    return res


SCENARIOS: dict[str, Callable[[pathlib.Path], Awaitable[FaultResult]]] = {
    "gateway": gateway_restart,
    "rcu": rcu_restart,
    "partition": partition,
    "agent": agent_restart,
    "disk": disk_full,
    "flood": flood,
    "clock": clock_jump,
}
