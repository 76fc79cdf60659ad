"""Three real agents flying three real `skynet sitl` vehicles over real Zenoh.

The bridge-ch6 mission's take-off positions are chosen so that the naive
straight transfers to the slots cross; the agents' initialisation checks
(agent/initcheck) must bring every UAV to its slot with separation >= 2 r_Q,
then the formation flies the plan (with its alignment IWP) and lands.
Checked from the agents' own MCAP logs, read back after they exit, and the
separation of the first flight from the SITLs' ground truth (``--truth-log``).
"""

from __future__ import annotations

import asyncio
import collections
import itertools
import json
import math
import pathlib
import signal
import sys
import time

import numpy as np
import pytest

from skynet import frames, keys, messages
from skynet.mesh import Mesh, MeshConfig, Mode, QoS

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
SPEEDUP = 2.0
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def toml(d: dict) -> str:
    from loopback.toml_writer import toml_text

    return toml_text(d)


class Fleet:
    """N sitl + N agents (+ a test mesh session acting as the GCS)."""

    def __init__(self, spawn, free_ports, tmp: pathlib.Path, plan, extra_agent=None):
        self.spawn, self.tmp, self.plan = spawn, tmp, plan
        self.ids = list(plan.uav_ids)
        n = len(self.ids)
        ports = free_ports(2 * n + 1)
        self.sitl_ports, self.agent_ports, self.gcs_port = ports[:n], ports[n:2 * n], ports[-1]
        self.origin = frames.Origin.from_seq(plan.origin)
        self.extra_agent = extra_agent or {}
        self.agents: dict[int, object] = {}
        self.sitls: dict[int, object] = {}
        (tmp / "plan.json").write_text(plan.to_json())

    def start_sitl(self):
        """One `skynet sitl` per UAV, its ground truth logged to logs/sitl-uavN.mcap."""
        for k, uid in enumerate(self.ids):
            lat, lon, alt = frames.enu_to_geodetic(self.plan.uav(uid).takeoff, self.origin)
            p = self.spawn(sys.executable, "-m", "skynet", "sitl", "-I", str(50 + k), "--port",
                           str(self.sitl_ports[k]), "--speedup", str(SPEEDUP), "--ekf-delay", "2",
                           f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", str(k),
                           "--truth-log", str(self.tmp / "logs" / f"sitl-uav{uid}.mcap"))
            p.wait_line("sitl", 60)
            self.sitls[uid] = p

    def agent_config(self, k: int, uid: int) -> pathlib.Path:
        # wired as a site is (deploy/README.md): each agent dials the members before it and the GCS
        # (the gateway's place), so that no pair dials both ways (skynet/mesh/config.py GOSSIP_AUTOCONNECT)
        eps = [f"tcp/127.0.0.1:{p}" for p in self.agent_ports[:k]]
        cfg = {"uav_id": uid, "site": self.plan.site, "mission": self.plan.mission_id, "members": self.ids,
               "plan_file": str(self.tmp / "plan.json"),
               "autopilot": {"url": f"tcp:127.0.0.1:{self.sitl_ports[k]}"},
               "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{self.agent_ports[k]}"],
                        "connect": [*eps, f"tcp/127.0.0.1:{self.gcs_port}"]},
               "photos": {"queue_dir": str(self.tmp / f"queue{uid}")},
               "log": {"dir": str(self.tmp / "logs")},
               "flight": {"time_scale": SPEEDUP}}
        for sec, vals in self.extra_agent.items():
            cfg.setdefault(sec, {}).update(vals)
        path = self.tmp / f"agent{uid}.toml"
        path.write_text(toml(cfg))
        return path

    def start_agent(self, uid: int):
        k = self.ids.index(uid)
        p = self.spawn(sys.executable, "-m", "skynet", "agent", "--config", str(self.agent_config(k, uid)))
        p.wait_line(f"agent uav{uid} ready", 90)
        self.agents[uid] = p
        return p

    def gcs(self) -> MeshConfig:
        """The test's GCS session: it listens where every agent dials (they retry until it is up)."""
        return MeshConfig(mode=Mode.PEER, listen=(f"tcp/127.0.0.1:{self.gcs_port}",))


async def command(mesh, site, uid, action, timeout=120.0) -> messages.CommandReply:
    cmd = messages.Command(sender="gcs", seq=int(time.time()), t_ns=time.time_ns(), uav_id=uid, action=action)
    data = await mesh.request(keys.uav_cmd(site, uid), cmd.encode(), timeout=timeout)
    return messages.CommandReply.decode(data)


class Watch:
    """Latest status of every UAV, from the mesh."""

    def __init__(self, mesh, site):
        self.status: dict[int, messages.UavStatus] = {}
        self.task = asyncio.create_task(self._run(mesh, site))

    async def _run(self, mesh, site):
        async with mesh.subscribe(keys.uav_status_all(site), QoS.CONTROL) as sub:
            async for s in sub:
                try:
                    m = messages.UavStatus.decode(s.payload)
                except messages.WireError:  # the garbage the fault test injects
                    continue
                self.status[m.uav_id] = m

    async def until(self, pred, timeout_s, what):
        t0 = time.monotonic()
        while not pred(self.status):
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(f"{what} not within {timeout_s} s: "
                                     + str({u: (s.phase.value, s.health) for u, s in self.status.items()}))
            await asyncio.sleep(0.2)


def read_logs(logdir: pathlib.Path):
    """UavState positions per uav (log time s, pos) and keeper errors, from every agent MCAP."""
    states: dict[int, list[tuple[float, np.ndarray]]] = {}
    errs: list[float] = []
    phases: dict[int, list[str]] = {}
    from skynet.mcapjson import decode_logged
    from skynet.mcaplog import read_messages as iter_mcap  # reads a SIGKILLed writer's file up to its last chunk

    for f in sorted(logdir.glob("agent-uav*.mcap")):
        uid = int(f.name.split("-")[1][3:])
        for topic, _schema, log_time, data in iter_mcap(f):
            if topic == f"/uav{uid}/state":   # its own state, recorded by its own agent
                st = decode_logged(messages.UavState, data)
                states.setdefault(uid, []).append((log_time / 1e9, np.array(st.pos_enu_m)))
            elif topic == f"/uav{uid}/agent/keeper":
                errs.append(json.loads(data)["err_m"])
            elif topic == f"/uav{uid}/agent/phase":
                phases.setdefault(uid, []).append(json.loads(data)["new"])
    return states, errs, phases


def neighbour_states(logdir: pathlib.Path, uid: int) -> collections.Counter:
    """How many states of each member uav ``uid``'s agent took (all its runs), from its MCAPs."""
    from skynet.mcaplog import read_messages as iter_mcap

    heard: collections.Counter = collections.Counter()
    prefix = f"/uav{uid}/neighbours/uav"
    for f in sorted(logdir.glob(f"agent-uav{uid}-*.mcap")):
        for topic, _schema, _log_time, _data in iter_mcap(f):
            if topic.startswith(prefix) and topic.endswith("/state"):
                heard[int(topic[len(prefix):-len("/state")])] += 1
    return heard


def read_truth(logdir: pathlib.Path, origin: frames.Origin) -> dict[int, list[tuple[float, np.ndarray]]]:
    """The simulated vehicles' true positions per uav (wall time s, site ENU m), from
    each sitl-uavN.mcap's /uavN/sitl/truth (WGS84, placed in the site's frame: the truth's
    pos_enu_m is about each vehicle's own home)."""
    from skynet.mcaplog import read_messages as iter_mcap

    truth: dict[int, list[tuple[float, np.ndarray]]] = {}
    for f in sorted(logdir.glob("sitl-uav*.mcap")):
        uid = int(f.stem.split("-")[1][3:])
        for topic, _schema, log_time, data in iter_mcap(f):
            if topic.endswith("/sitl/truth"):  # /uavS/sitl/truth, S the vehicle's MAVLink sysid
                ev = json.loads(data)
                pos = frames.geodetic_to_enu(ev["lat_deg"], ev["lon_deg"], ev["alt_m"], origin)
                truth.setdefault(uid, []).append((log_time / 1e9, np.asarray(pos, float)))
    return truth


def closest_approach(states) -> tuple[float, tuple[int, int], float]:
    """The minimum pairwise distance (m), its pair and when (s after the first common time),
    positions time-aligned by interpolation at 20 Hz."""
    t0 = max(v[0][0] for v in states.values())
    t1 = min(v[-1][0] for v in states.values())
    grid = np.arange(t0, t1, 0.05)
    pos = {}
    for uid, v in states.items():
        t = np.array([x[0] for x in v])
        p = np.array([x[1] for x in v])
        pos[uid] = np.stack([np.interp(grid, t, p[:, i]) for i in range(3)], -1)
    best = (math.inf, (0, 0), 0.0)
    for a, b in itertools.combinations(sorted(pos), 2):
        d = np.linalg.norm(pos[a] - pos[b], axis=1)
        k = int(np.argmin(d))
        if d[k] < best[0]:
            best = (float(d[k]), (a, b), float(grid[k] - t0))
    return best


@pytest.fixture(scope="module")
def plan():
    from skynet.mission import load_mission
    from rcu.planning.pipeline import plan_mission

    p = plan_mission(load_mission(MISSION))
    assert p.feasible
    return p


async def test_three_agents_crossing_initialisation_then_formation(spawn, free_ports, tmp_path, plan):
    fleet = Fleet(spawn, free_ports, tmp_path, plan)
    fleet.start_sitl()
    for uid in fleet.ids:
        fleet.start_agent(uid)
    async with Mesh.open(fleet.gcs()) as mesh:
        watch = Watch(mesh, plan.site)
        for uid in fleet.ids:
            reply = await command(mesh, plan.site, uid, messages.CommandAction.TAKEOFF)
            assert reply.accepted, reply.message
        await watch.until(lambda s: len(s) == 3 and all(m.phase is messages.Phase.DONE for m in s.values()),
                          400, "all landed")
    for p in fleet.agents.values():
        p.signal(signal.SIGTERM)
        assert p.popen.wait(30) == 0
    for p in fleet.sitls.values():   # their truth logs closed, not cut at the last chunk
        p.signal(signal.SIGTERM)
        assert p.popen.wait(30) == 0
    _states, errs, phases = read_logs(tmp_path / "logs")
    # separation as the vehicles flew, from the simulation (not what the agents published)
    truth = read_truth(tmp_path / "logs", fleet.origin)
    assert sorted(truth) == fleet.ids and all(len(v) > 100 for v in truth.values())
    d, pair, at = closest_approach(truth)
    assert d >= 2 * 0.5, f"uav{pair[0]} and uav{pair[1]} {d:.2f} m apart {at:.1f} s into the flight"
    for uid in fleet.ids:
        assert phases[uid][:4] == ["takeoff", "initialise", "formation", "land"], phases[uid]
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert rms < 0.5, f"formation RMS {rms:.2f} m"


async def test_kill_restart_garbage_and_rcu_late(spawn, free_ports, tmp_path, plan):
    """One flight, four faults: malformed and forged state payloads all along;
    uav2's agent SIGKILLed mid-formation (its vehicle holds, the others hold
    by policy) and restarted (it resumes); the RCU only comes up after the
    photos were taken (they queue, then each arrives exactly once)."""
    import sqlite3

    fleet = Fleet(spawn, free_ports, tmp_path, plan,
                  extra_agent={"failsafe": {"hold_timeout_s": 60.0}})
    # cameras on: the SITL renders the mission's synthetic site
    for k, uid in enumerate(fleet.ids):
        lat, lon, alt = frames.enu_to_geodetic(plan.uav(uid).takeoff, fleet.origin)
        p = spawn(sys.executable, "-m", "skynet", "sitl", "-I", str(60 + k), "--port", str(fleet.sitl_ports[k]),
                  "--speedup", str(SPEEDUP), "--ekf-delay", "2", f"--home={lat:.9f},{lon:.9f},{alt:.3f},0",
                  "--camera-mission", str(MISSION), "--camera-dir", str(tmp_path / f"photos{uid}"),
                  "--truth-log", str(tmp_path / "logs" / f"sitl-uav{uid}.mcap"))
        p.wait_line("sitl", 60)
        fleet.sitls[uid] = p
    for uid in fleet.ids:
        fleet.start_agent(uid)
    async with Mesh.open(fleet.gcs()) as mesh:
        watch = Watch(mesh, plan.site)
        stop_garbage = asyncio.Event()

        async def garbage():
            forged = messages.UavState(sender="uav3", seq=1, t_ns=time.time_ns(), uav_id=3, pos_enu_m=(0, 0, 0),
                                       lat_deg=0, lon_deg=0, alt_amsl_m=0, vel_enu_mps=(0, 0, 0), att_rpy_rad=(0, 0, 0),
                                       mode="GUIDED", armed=True, battery_pct=50, battery_v=15).encode()
            while not stop_garbage.is_set() and not mesh.closed:
                mesh.put(keys.uav_state(plan.site, 2), b"\x93\x01garbage", QoS.STATE)
                mesh.put(keys.uav_state(plan.site, 1), forged, QoS.STATE)  # uav3's message on uav1's key
                mesh.put(keys.uav_status(plan.site, 3), b"\xff" * 64, QoS.CONTROL)
                await asyncio.sleep(0.05)

        g = asyncio.create_task(garbage())
        for uid in fleet.ids:
            assert (await command(mesh, plan.site, uid, messages.CommandAction.TAKEOFF)).accepted
        await watch.until(lambda s: len(s) == 3 and all(m.phase is messages.Phase.FORMATION for m in s.values())
                          and s[2].progress_s > 3.0, 300, "formation under way")
        fleet.agents[2].kill()
        await watch.until(lambda s: s[1].phase is messages.Phase.HOLD and s[3].phase is messages.Phase.HOLD,
                          30, "the others hold")
        # the others brake along the path (keeper brake slew), then their progress stops
        await asyncio.sleep(3.0 / SPEEDUP + 1.0)
        held_at = {u: watch.status[u].progress_s for u in (1, 3)}
        await asyncio.sleep(1.5)
        assert all(abs(watch.status[u].progress_s - held_at[u]) < 0.1 for u in (1, 3)), "progress frozen in HOLD"
        fleet.start_agent(2)
        await watch.until(lambda s: all(m.phase in (messages.Phase.FORMATION, messages.Phase.LAND,
                                                    messages.Phase.DONE) for m in s.values()), 60, "resumed")
        await watch.until(lambda s: all(m.phase is messages.Phase.DONE for m in s.values()), 400, "all landed")
        stop_garbage.set()
        await g
        drops = {u: m.drops for u, m in watch.status.items()}
        queued = sum(m.photo_queue for m in watch.status.values())
    assert all(d > 0 for d in drops.values()), drops
    # the RCU comes up now: the queued photos drain, each stored once
    store = tmp_path / "rcu"
    (tmp_path / "rcu.toml").write_text(toml({
        "site": plan.site, "mission": plan.mission_id, "plan_file": str(tmp_path / "plan.json"),
        "store": str(store), "mesh": {"mode": "peer", "connect": [f"tcp/127.0.0.1:{p}" for p in fleet.agent_ports]},
        "detect": {"enabled": False}}))
    rcu = spawn(sys.executable, "-m", "skynet", "rcu", "--config", str(tmp_path / "rcu.toml"))
    rcu.wait_line("rcu ready", 60)
    captured = sum(1 for uid in fleet.ids for _ in (tmp_path / f"photos{uid}").glob("*.jpg"))
    assert queued > 0 and captured >= queued
    async with Mesh.open(fleet.gcs()) as mesh:
        watch = Watch(mesh, plan.site)
        await watch.until(lambda s: len(s) == 3 and all(m.photo_queue == 0 for m in s.values()), 120,
                          "photo queues drained")
    rcu.signal(signal.SIGTERM)
    assert rcu.popen.wait(60) == 0
    n_files = sum(1 for uid in fleet.ids for _ in (tmp_path / f"photos{uid}").glob("*.jpg"))
    db = next(store.rglob("index.sqlite"))
    with sqlite3.connect(db) as con:
        rows = con.execute("SELECT photo_id FROM photo").fetchall()
    ids = [r[0] for r in rows]
    assert len(ids) == len(set(ids)) == n_files, (len(ids), len(set(ids)), n_files)
    # the restarted agent resumed from the autopilot: its vehicle held where it was
    _states, _errs, phases = read_logs(tmp_path / "logs")
    assert "formation" in phases[2] and phases[2][-1] == "done"
    # the flood of uav3's states on uav1's key displaced none of uav1's: uav1 and uav3 publish at the
    # control loop's rate all flight long, so uav2 (in either run) takes as many of one's as of the
    # other's, give or take the few in flight when a run started or stopped
    heard = neighbour_states(tmp_path / "logs", 2)
    assert heard[1] >= 0.95 * heard[3], heard
    for p in fleet.sitls.values():   # their truth logs closed, not cut at the last chunk
        p.signal(signal.SIGTERM)
        assert p.popen.wait(30) == 0
    # separation as the vehicles flew, from the simulation (not what the agents published)
    d, pair, at = closest_approach(read_truth(tmp_path / "logs", fleet.origin))
    assert d >= 2 * 0.5, f"uav{pair[0]} and uav{pair[1]} {d:.2f} m apart {at:.1f} s into the flight"
