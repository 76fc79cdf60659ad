"""One `skynet agent` flying one `skynet sitl`, with each autopilot backend.

Real processes, real MAVLink over TCP, real Zenoh: the agent flies the plan of tests/data/mission-solo.toml
(take off, transfer to the start, the dog-leg around a pole, the target, land) after a takeoff
Command from a test mesh session. Checked from the agent's own MCAP log, read back after it exits:
the flown path passes within 1 m of the start, of the planned point farthest off the straight line
(the detour's apex, 1.6 m off the straight start-target line, so a straight flight fails) and of the
target, and the vehicle lands there. The pymavlink agent talks to its vehicle through a tap (tests/mavtap.py)
that times every message on the wire: its position targets must come at the 20 Hz GUIDED needs.

MAVSDK's offboard position setpoints carry no velocity feed-forward (agent/autopilot/mavsdk_backend/autopilot.py
counts the dropped ones in stats["vel_ff_dropped"]), so that backend tracks the moving reference with
more lag; the same 1 m bound holds here because the keeper's correction and the short legs absorb it.
"""

from __future__ import annotations

import asyncio
import json
import pathlib
import signal
import sys
import time

import numpy as np
import pytest

from loopback.report import iter_mcap
from mavtap import MavTap
from skynet import frames, keys, messages
from skynet.mcapjson import decode_logged
from skynet.mesh import Mesh, MeshConfig, Mode, QoS

ROOT = pathlib.Path(__file__).resolve().parent
MISSION = ROOT / "data" / "mission-solo.toml"
SPEEDUP = 4.0
NEAR_M = 1.0
pytestmark = pytest.mark.timeout(150)


@pytest.fixture(scope="module")
def plan():
    from rcu.planning.pipeline import plan_mission
    from skynet.mission import load_mission

    p = plan_mission(load_mission(MISSION))
    assert p.feasible
    return p


def checkpoints(plan) -> dict[str, np.ndarray]:
    """Planned points the flight must pass: start, the apex of the detour, target (ENU m)."""
    s = plan.uav(1).samples[:, 1:4]
    a, b = s[0], s[-1]
    d = b - a
    off = np.linalg.norm(np.cross(s - a, d / np.linalg.norm(d)), axis=1)
    return {"start": a, "apex": s[int(np.argmax(off))], "target": b}


def toml(d: dict) -> str:
    from loopback.toml_writer import toml_text

    return toml_text(d)


async def status_until(mesh, site, pred, timeout_s, what) -> messages.UavStatus:
    last = None
    async with mesh.subscribe(keys.uav_status_all(site), QoS.CONTROL) as sub:
        t0 = time.monotonic()
        it = sub.__aiter__()
        while True:
            left = timeout_s - (time.monotonic() - t0)
            if left <= 0:
                raise AssertionError(f"{what} not within {timeout_s} s; last status: "
                                     f"{last and (last.phase.value, last.health)}")
            try:
                s = await asyncio.wait_for(it.__anext__(), left)
            except TimeoutError:
                continue
            last = messages.UavStatus.decode(s.payload)
            if pred(last):
                return last


def read_log(logdir: pathlib.Path, site: str, uid: int):
    pos, phases = [], []
    (f,) = sorted(logdir.glob(f"agent-uav{uid}-*.mcap"))
    for topic, _schema, _t, data in iter_mcap(f):
        if topic == f"/uav{uid}/state":  # its own state, as JSON (skynet/mcapjson.py)
            pos.append(decode_logged(messages.UavState, data).pos_enu_m)
        elif topic == f"/uav{uid}/agent/phase":
            phases.append(json.loads(data)["new"])
    return np.array(pos), phases


def fix_to_target(tap: MavTap) -> tuple[float, float, float]:
    """The pymavlink agent's position targets as they reached the vehicle through the tap: their
    rate (Hz, over the span they were sent), the median time (s) each came after the newest
    GLOBAL_POSITION_INT that had passed the tap the other way, and those fixes' rate (Hz)."""
    fixes = np.array(tap.times("GLOBAL_POSITION_INT", up=False))
    targets = np.array(tap.times("SET_POSITION_TARGET_GLOBAL_INT", up=True))
    targets = targets[targets > fixes[0]]
    newest_fix = fixes[np.searchsorted(fixes, targets, side="right") - 1]
    return ((len(targets) - 1) / (targets[-1] - targets[0]), float(np.median(targets - newest_fix)),
            (len(fixes) - 1) / (fixes[-1] - fixes[0]))


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
async def test_one_agent_one_sitl(backend, spawn, free_ports, tmp_path, plan):
    async with MavTap(0) as tap:
        await fly_one_agent_one_sitl(backend, spawn, free_ports, tmp_path, plan, tap)
    if backend == "pymavlink":
        rate_hz, after_fix_s, fix_hz = fix_to_target(tap)
        print(f"targets at {rate_hz:.1f} Hz, each {after_fix_s * 1e3:.1f} ms (median) after a fix; "
              f"fixes at {fix_hz:.1f} Hz")
        # GUIDED flies the stream of targets the agent sends at [autopilot] target_rate_hz, 20 Hz
        # of wall time on a fixed grid, from the first to the last one (the freeze during the
        # climb, in fly_one_agent_one_sitl, comes before the first). Only a tick a whole period
        # late is lost (it starts a new grid): the 2 % are 4 of those in this 10 s span
        assert rate_hz >= 20.0 * 0.98, rate_hz
        # each tick runs in the wake-up of a fix ([autopilot] tick_with_telemetry, agent/ticks):
        # its target follows that fix by the processing time alone (about 2 ms here). A tick on
        # a timer of its own comes at a random phase of the fix period, a median half of it
        # after the newest fix (8 ms here at 100 Hz fixes), plus the same processing
        assert after_fix_s < 0.5 / fix_hz, (after_fix_s, fix_hz)


async def fly_one_agent_one_sitl(backend, spawn, free_ports, tmp_path, plan, tap: MavTap):
    sitl_port, agent_port, gcs_port = free_ports(3)
    uid = 1
    origin = frames.Origin.from_seq(plan.origin)
    lat, lon, alt = frames.enu_to_geodetic(plan.uav(uid).takeoff, origin)
    sitl = spawn(sys.executable, "-m", "skynet", "sitl", "-I", "61", "--port", str(sitl_port), "--speedup",
                 str(SPEEDUP), "--ekf-delay", "2", f"--home={lat:.9f},{lon:.9f},{alt:.3f},0")
    sitl.wait_line("sitl", 60)
    tap.autopilot_port = sitl_port
    # the pymavlink agent talks to the vehicle through the tap (the test's event loop relays it)
    ap_port = tap.port if backend == "pymavlink" else sitl_port
    (tmp_path / "plan.json").write_text(plan.to_json())
    cfg = {"uav_id": uid, "site": plan.site, "mission": plan.mission_id, "members": [uid],
           "plan_file": str(tmp_path / "plan.json"),
           "autopilot": {"url": f"tcp:127.0.0.1:{ap_port}", "backend": backend},
           "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{agent_port}"],
                    "connect": [f"tcp/127.0.0.1:{gcs_port}"]},
           "photos": {"queue_dir": str(tmp_path / "queue")},
           "log": {"dir": str(tmp_path / "logs")},
           "flight": {"time_scale": SPEEDUP}}
    (tmp_path / "agent.toml").write_text(toml(cfg))
    t0 = time.monotonic()
    agent = spawn(sys.executable, "-m", "skynet", "agent", "--config", str(tmp_path / "agent.toml"))
    await agent.await_line(f"agent uav{uid} ready", 90)
    gcs = MeshConfig(mode=Mode.PEER, listen=(f"tcp/127.0.0.1:{gcs_port}",),
                     connect=(f"tcp/127.0.0.1:{agent_port}",))
    async with Mesh.open(gcs) as mesh:
        cmd = messages.Command(sender="gcs", seq=1, t_ns=time.time_ns(), uav_id=uid,
                               action=messages.CommandAction.TAKEOFF)
        reply = messages.CommandReply.decode(await mesh.request(keys.uav_cmd(plan.site, uid), cmd.encode(),
                                                                timeout=60))
        assert reply.accepted, reply.message
        if backend == "pymavlink":
            # the agent's process frozen for 0.5 s during the climb (the autopilot flies
            # the take-off on its own): logged as a stall once it runs again
            agent.popen.send_signal(signal.SIGSTOP)
            await asyncio.sleep(0.5)
            agent.popen.send_signal(signal.SIGCONT)
        await status_until(mesh, plan.site, lambda s: s.phase is messages.Phase.DONE, 100, "DONE")
    flight_s = time.monotonic() - t0
    agent.signal(signal.SIGTERM)
    assert await asyncio.to_thread(agent.popen.wait, 30) == 0, agent.stderr
    pos, phases = read_log(tmp_path / "logs", plan.site, uid)
    if backend == "pymavlink":
        (f,) = sorted((tmp_path / "logs").glob(f"agent-uav{uid}-*.mcap"))
        stalls = [json.loads(d)["late_s"] for topic, _s, _t, d in iter_mcap(f) if topic == f"/uav{uid}/agent/stall"]
        assert stalls and max(stalls) >= 0.35, stalls
    assert phases[:4] == ["takeoff", "initialise", "formation", "land"], phases
    assert phases[-1] == "done", phases
    near = {name: float(np.min(np.linalg.norm(pos - p, axis=1))) for name, p in checkpoints(plan).items()}
    print(f"\n{backend}: closest approach {', '.join(f'{k} {v:.2f} m' for k, v in near.items())}; "
          f"max height {pos[:, 2].max():.2f} m; landed at {np.round(pos[-1], 2).tolist()}; "
          f"{len(pos)} states; {flight_s:.1f} s wall")
    assert all(v < NEAR_M for v in near.values()), near
    target = checkpoints(plan)["target"]
    assert pos[-1][2] < 0.5, f"not on the ground: {pos[-1]}"
    assert np.linalg.norm(pos[-1][:2] - target[:2]) < 1.5, f"landed at {pos[-1]}, target {target}"
