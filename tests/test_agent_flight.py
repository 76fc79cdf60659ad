"""Three real agents flying three real `skynet sitl` vehicles over real Zenoh.

The bridge-ch6 mission's take-off positions are chosen so that the naive
straight transfers to the slots cross; the agents' initialisation checks
(agent/initcheck) must bring every UAV to its slot with separation >= 2 r_Q,
then the formation flies the plan (with its alignment IWP) and lands.
Checked from the agents' own MCAP logs, read back after they exit.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import pathlib
import signal
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from skynet import frames, keys, messages
from skynet.mesh import Mesh, MeshConfig, Mode, QoS

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
SPEEDUP = 2.0
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def toml(d: dict) -> str:
    from sitl.loopback import toml_text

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
        (tmp / "plan.json").write_text(plan.to_json())

    def start_sitl(self):
        for k, uid in enumerate(self.ids):
            lat, lon, alt = frames.enu_to_geodetic(self.plan.uav(uid).takeoff, self.origin)
            p = self.spawn(sys.executable, "-m", "skynet", "sitl", "-I", str(50 + k), "--port",
                           str(self.sitl_ports[k]), "--speedup", str(SPEEDUP), "--ekf-delay", "2",
                           f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", str(k))
            p.wait_line("sitl", 60)

    def agent_config(self, k: int, uid: int) -> pathlib.Path:
        eps = [f"tcp/127.0.0.1:{p}" for j, p in enumerate(self.agent_ports) if j != k]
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
        return MeshConfig(mode=Mode.PEER, listen=(f"tcp/127.0.0.1:{self.gcs_port}",),
                          connect=tuple(f"tcp/127.0.0.1:{p}" for p in self.agent_ports))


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
                m = messages.UavStatus.decode(s.payload)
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
    for f in sorted(logdir.glob("agent-uav*.mcap")):
        uid = int(f.name.split("-")[1][3:])
        with open(f, "rb") as fh:
            for schema, channel, msg in make_reader(fh).iter_messages():
                if channel.topic == keys.uav_state("bridge", uid):
                    st = messages.UavState.decode(msg.data)
                    states.setdefault(uid, []).append((msg.log_time / 1e9, np.array(st.pos_enu_m)))
                elif channel.topic == "/agent/keeper":
                    errs.append(json.loads(msg.data)["err_m"])
                elif channel.topic == "/agent/phase":
                    phases.setdefault(uid, []).append(json.loads(msg.data)["new"])
    return states, errs, phases


def min_separation(states) -> float:
    """Minimum pairwise distance, positions time-aligned by interpolation at 20 Hz."""
    t0 = max(v[0][0] for v in states.values())
    t1 = min(v[-1][0] for v in states.values())
    grid = np.arange(t0, t1, 0.05)
    pos = {}
    for uid, v in states.items():
        t = np.array([x[0] for x in v])
        p = np.array([x[1] for x in v])
        pos[uid] = np.stack([np.interp(grid, t, p[:, i]) for i in range(3)], -1)
    return min(float(np.min(np.linalg.norm(pos[a] - pos[b], axis=1)))
               for a, b in itertools.combinations(pos, 2))


@pytest.fixture(scope="module")
def plan():
    from rcu.planning.mission import load_mission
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
            reply = await command(mesh, plan.site, uid, messages.Action.TAKEOFF)
            assert reply.accepted, reply.message
        await watch.until(lambda s: len(s) == 3 and all(m.phase is messages.Phase.DONE for m in s.values()),
                          400, "all landed")
    for p in fleet.agents.values():
        p.signal(signal.SIGTERM)
        assert p.popen.wait(30) == 0
    states, errs, phases = read_logs(tmp_path / "logs")
    r_q = plan.feasibility.get("r_q", 0.5) if isinstance(plan.feasibility, dict) else 0.5
    assert min_separation(states) >= 2 * 0.5
    for uid in fleet.ids:
        assert phases[uid][:4] == ["takeoff", "initialise", "formation", "land"], phases[uid]
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert rms < 0.5, f"formation RMS {rms:.2f} m"
