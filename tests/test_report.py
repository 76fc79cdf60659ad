"""The mission report: a synthetic RUN_DIR written with McapLog -> ``skynet report``.

The run is built so every summarise() number is known in advance: two UAVs
flying the planner's trajectories 3 m apart except one moment at 1.4 m
(logged by uav1 after its agent restarted: a second file, seq from 0),
keeper errors 0.1/0.2/0.3 m, UavStates received 5 ms after they were sent,
LinkReports of 5 ms (UAV-UAV) and 30/40 ms (UAV-RCU), three photos captured
and two in the RCU store (its log saw one ack), two true defects of which one is found,
plus one false positive.

The flight metrics get runs of their own (:func:`_fly`): three UAVs flying
the plan's shape with every keeper saying err_m = 0.0, while the SITLs'
truth shows what the vehicles really did: one member 1.0 m out of its slot,
the whole formation 2 s behind its reference, or the reference itself held
back 3 s.
"""

from __future__ import annotations

import contextlib
import json
import math
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from skynet import keys, messages
from skynet.mcaplog import LogLevel, McapLog

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
#: The plan every run here flies: MISSION planned without reconfiguration (so the formation keeps
#: its nominal shape the whole flight, which the flight-metric tests need), written by
#:   m = load_mission(MISSION)
#:   m = dataclasses.replace(m, reconfiguration=dataclasses.replace(m.reconfiguration, shapes=()))
#:   PLAN_FILE.write_text(plan_mission(m, particles=10, iterations=5).to_json())
PLAN_FILE = ROOT / "tests" / "data" / "report-plan-ch6.json"
SITE = "bridge"
T0 = 1_800_000_000_000_000_000   # ns


def _state(uid: int, seq: int, t_ns: int, pos) -> messages.UavState:
    return messages.UavState(sender=f"uav{uid}", seq=seq, t_ns=t_ns, uav_id=uid,
                             pos_enu_m=tuple(float(x) for x in pos), lat_deg=-33.87, lon_deg=151.19,
                             alt_amsl_m=35.0, vel_enu_mps=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0),
                             mode="GUIDED", armed=True, battery_pct=90.0, battery_v=16.0)


def _photo(uid: int, seq: int) -> messages.Photo:
    from skynet.pinhole import camera_rotation_enu, matrix_to_quat_xyzw

    q = matrix_to_quat_xyzw(camera_rotation_enu(0.0, 0.0))   # looking east at pier 5's west face
    return messages.Photo(sender=f"uav{uid}", seq=seq, t_ns=T0, uav_id=uid, photo_seq=seq,
                          photo_id=f"bridge-ch6/{uid}/{seq}", mission_id="bridge-ch6", capture_t_ns=T0,
                          lat_deg=-33.87, lon_deg=151.19, alt_amsl_m=35.0, pos_enu_m=(45.0, 70.0, 10.0),
                          att_rpy_rad=(0.0, 0.0, 0.0), cam_pos_enu_m=(45.0, 70.0, 10.0), cam_quat_xyzw=q,
                          intrinsics=(500.0, 500.0, 320.0, 240.0), width=640, height=480, jpeg=b"\xff\xd8fake")


@pytest.fixture(scope="module")
def plan():
    """A fixed plan of MISSION (PLAN_FILE), so the report's numbers do not move with the planner."""
    from skynet.plan import Plan

    return Plan.from_json(PLAN_FILE.read_text())


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, plan) -> pathlib.Path:
    from rcu.detect import Found
    from rcu.service import DetectionIndex

    rd = tmp_path_factory.mktemp("run")
    for d in ("plan", "logs", "rcu", "world"):
        (rd / d).mkdir()
    (rd / "plan" / "plan.json").write_text(plan.to_json())
    shutil.copy(MISSION, rd / "plan" / "mission.toml")

    # two agents, 20 states each at 10 Hz, uav2 3 m east of uav1 except at k = 10 (1.4 m)
    base = plan.uav(1).samples
    n = 20
    pos1 = [base[min(k * 5, len(base) - 1), 1:4] for k in range(n)]
    pos2 = [p + np.array([3.0 if k != 10 else 1.4, 0.0, 0.0]) for k, p in enumerate(pos1)]
    errs = {1: [0.1, 0.2, 0.3], 2: [0.1, 0.2, 0.3]}
    for uid, own, other, oid in ((1, pos1, pos2, 2), (2, pos2, pos1, 1)):
        with McapLog(rd / "logs" / f"agent-uav{uid}-20261212T000000.mcap") as log:
            log.event("/agent/phase", {"old": "preflight", "new": "takeoff", "reason": "cmd", "s": 0.0}, T0)
            log.event("/agent/phase", {"old": "takeoff", "new": "formation", "reason": "go", "s": 0.0},
                      T0 + 500_000_000)
            for k in range(n if uid == 2 else 10):
                t = T0 + k * 100_000_000
                log.raw(keys.uav_state(SITE, uid), _state(uid, k, t, own[k]).encode(), t)
                # the other UAV's state, received 5 ms after it was sent
                log.raw(keys.uav_state(SITE, oid), _state(oid, k, t, other[k]).encode(), t + 5_000_000)
            for j, e in enumerate(errs[uid]):
                log.event("/agent/keeper", {"s": float(j), "rate": 1.0, "err_m": e}, T0 + 600_000_000 + j * 10**8)
            log.event("/agent/phase", {"old": "formation", "new": "done", "reason": "end", "s": 3.0},
                      T0 + 2 * 10**9)
            for seq in ((1, 2) if uid == 1 else (1,)):
                pid = f"bridge-ch6/{uid}/{seq}"
                log.event("/agent/photo", {"photo_id": pid, "bytes": 100, "queued": 1}, T0 + seq * 10**8)
            log.event("/agent/photo_ack", {"photo_id": f"bridge-ch6/{uid}/1", "duplicate": False,
                                           "latency_s": 0.05}, T0 + 3 * 10**8)
            log.log(LogLevel.INFO, "agent", "hello", T0)
            if uid == 2:
                log.event("/agent/stall", {"late_s": 0.57, "phase": "formation"}, T0 + 10**9)
    # uav1's agent restarted at k = 10: a second file, its seq counting from 0 again
    with McapLog(rd / "logs" / "agent-uav1-20261212T000100.mcap") as log:
        for k in range(10, n):
            t = T0 + k * 100_000_000
            log.raw(keys.uav_state(SITE, 1), _state(1, k - 10, t, pos1[k]).encode(), t)
    with McapLog(rd / "logs" / "gateway.mcap") as log:
        for i, (a, b, d) in enumerate((("uav1", "uav2", 5.0), ("uav1", "rcu", 30.0), ("uav2", "rcu", 40.0))):
            rep = messages.LinkReport(sender="gateway", seq=i, t_ns=T0, a=a, b=b, n=10, delay_ms=d,
                                      jitter_ms=1.0, loss_pct=0.0)
            log.raw(keys.link(SITE, "report", a, b), rep.encode(), T0 + i)
    # the RCU's store holds two photos (uav1/1, uav2/1); its log has both requests but only
    # one reply (it was killed): the count must come from the store
    from rcu.intake import PhotoStore

    with PhotoStore(rd / "rcu") as store:
        for uid in (1, 2):
            assert not store.put(_photo(uid, 1)).duplicate
    with McapLog(rd / "logs" / "rcu.mcap") as log:
        for uid in (1, 2):
            key = keys.uav_photo(SITE, uid, 1)
            log.raw(key, _photo(uid, 1).encode(), T0, schema="skynet.Photo")
        ack = messages.PhotoAck(sender="rcu", seq=1, t_ns=T0, photo_id="bridge-ch6/1/1", stored=True)
        log.raw(f"{keys.uav_photo(SITE, 1, 1)}/reply", ack.encode(), T0, schema="skynet.PhotoAck")
    # ground truth: two spalls on pier 5's west face; one found (8 cm off) plus a false positive
    truth = [{"id": 0, "kind": "spall", "pos_enu_m": [48.0, 69.5, 10.0], "size_m": 0.2},
             {"id": 1, "kind": "spall", "pos_enu_m": [48.0, 70.5, 12.0], "size_m": 0.2}]
    (rd / "world" / "ground_truth.json").write_text(json.dumps({"version": 1, "defects": truth}))
    idx = DetectionIndex(rd / "rcu" / "detections.sqlite")
    for pid, pos in (("bridge-ch6/1/1", (48.0, 69.58, 10.0)), ("bridge-ch6/2/1", (48.0, 69.6, 10.02)),
                     ("bridge-ch6/2/1", (48.0, 70.0, 8.0))):
        d = messages.Defect(kind="spall", bbox_px=(0.0, 0.0, 10.0, 10.0), pos_enu_m=pos, size_m=0.2, score=0.9)
        idx.add(pid, int(pid.split("/")[1]), 1, [Found(pid, d, False)])
    idx.close()
    return rd


def test_summarise_numbers_match_what_was_written(run_dir: pathlib.Path, plan) -> None:
    from loopback.report import summarise

    s = summarise(run_dir)
    assert s["keeper_rms_m"] == pytest.approx(math.sqrt((0.01 + 0.04 + 0.09) / 3), abs=1e-4)
    assert s["keeper_max_m"] == pytest.approx(0.3)
    # the shape error comes from the positions: no SITL truth here, so the UavStates on each
    # agent's own key. While both keepers run (s = 0, 1, 2 at 0.6..0.8 s: three 10 Hz instants)
    # uav2 flies 3 m east of uav1 where the plan's offsets put it planned_m away (sqrt(13) m
    # for slots (0, 2, 0) and (-2, -1, 0), 4 m for (2, -1, 0) and (-2, -1, 0)); fitting two
    # members over translation and yaw leaves half the difference on each, along their baseline
    planned_m = float(np.linalg.norm(np.subtract(plan.uav(1).offset, plan.uav(2).offset)))
    assert abs(planned_m - 3.0) > 0.1                       # the premise: a shape error to see
    assert s["formation_source"] == "autopilot telemetry" and s["formation_samples"] == 3
    assert s["formation_rms_m"] == pytest.approx(abs(planned_m - 3) / 2, abs=1e-3)
    assert s["formation_max_m"] == pytest.approx(abs(planned_m - 3) / 2, abs=1e-3)
    # the keepers' s gains 2 s of plan time in 0.2 s (time_scale 1 without an agent config):
    # the formation is 1.8 s ahead of the plan, and ahead is negative
    assert s["lag_s"] == pytest.approx(-1.8, abs=1e-3)
    assert s["tracking_rms_m"] is not None
    assert s["min_separation_m"] == pytest.approx(1.4, abs=1e-3)
    assert s["r_q_m"] == 0.5 and s["separation_ok"] is True
    assert s["min_obstacle_clearance_m"] is not None and s["clearance_ok"] is not None
    assert s["photos_captured"] == 3
    assert s["photos_received"] == 2
    assert s["defects_truth"] == 2
    assert s["defects_found"] == 2          # the two views of truth 0 merge into one
    assert s["recall"] == pytest.approx(0.5) and s["precision"] == pytest.approx(0.5)
    # truth 1 is 2 m above the photos' view (outside the frame): only truth 0 was visible
    assert s["defects_visible"] == 1 and s["recall_visible"] == pytest.approx(1.0)
    assert s["mesh_latency_ms"] == {"p50": pytest.approx(5.0), "p99": pytest.approx(5.0)}
    assert s["rcu_latency_ms"]["p50"] == pytest.approx(35.0)
    assert "link monitor" in s["rcu_latency_source"]
    assert s["agent_stalls"] == {"count": 1, "worst_s": 0.57}
    assert sorted(s["mcap_files"]) == sorted(
        ["logs/agent-uav1-20261212T000000.mcap", "logs/agent-uav1-20261212T000100.mcap",
         "logs/agent-uav2-20261212T000000.mcap",
         "logs/gateway.mcap", "logs/rcu.mcap"])


def test_separation_comes_from_the_simulation_truth_when_every_uav_has_one(run_dir, tmp_path) -> None:
    # the agents' states show uav2 1.4 m from uav1 at k = 10 (as a stale state
    # stamped late would); the SITLs' truth says they flew 3 m apart throughout
    from loopback.report import load_run, summarise
    from skynet import frames

    rd = tmp_path / "run"
    shutil.copytree(run_dir, rd)
    assert summarise(rd)["separation_source"] == "agents' own states"
    run = load_run(rd)
    origin = frames.Origin.from_seq(run.mission.site.origin)
    own = {u: sorted(a.own_states.values()) for u, a in run.agents.items()}

    def write_truth(uid: int, shift_m: float) -> None:
        with McapLog(rd / "logs" / f"sitl-uav{uid}.mcap") as log:
            for t, p in own[1]:
                pos = np.add(p, [shift_m, 0.0, 0.0])
                lat, lon, alt = frames.enu_to_geodetic(pos, origin)
                log.event("/sitl/truth", {"t_sim_s": 0.0, "pos_enu_m": pos.tolist(), "lat_deg": float(lat),
                                          "lon_deg": float(lon), "alt_m": float(alt)}, t)

    write_truth(1, 0.0)
    s = summarise(rd)  # one truth log of two: not a consistent picture, the agents' states stay
    assert s["separation_source"] == "agents' own states" and s["min_separation_m"] == pytest.approx(1.4, abs=1e-3)
    write_truth(2, 3.0)
    s = summarise(rd)
    assert s["separation_source"] == "simulation truth"
    assert s["min_separation_m"] == pytest.approx(3.0, abs=1e-3)
    assert {"logs/sitl-uav1.mcap", "logs/sitl-uav2.mcap"} <= set(s["mcap_files"])


def test_obstacle_clearance_geometry() -> None:
    from loopback.report import obstacle_clearance
    from skynet.mission import Obstacle

    obs = [Obstacle("p", (0.0, 0.0), 2.0, 10.0)]
    pts = np.array([[5.0, 0.0, 5.0], [0.0, 1.0, 5.0], [3.0, 0.0, 14.0], [0.0, 0.0, 13.0]])
    c = obstacle_clearance(pts, obs, 0.5)
    assert c == pytest.approx([2.5, -1.5, math.hypot(1.0, 4.0) - 0.5, 3.0 - 0.5])


def test_skynet_report_writes_html_with_existing_pngs(run_dir: pathlib.Path) -> None:
    r = subprocess.run([sys.executable, "-m", "skynet", "report", str(run_dir), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    index = run_dir / "report" / "index.html"
    text = index.read_text()
    pngs = re.findall(r'<img src="([^"]+)"', text)
    assert {"paths_top.png", "paths_3d.png", "formation_error.png", "separation.png", "phases.png",
            "links.png", "coverage.png"} <= set(pngs)
    for p in pngs:
        f = run_dir / "report" / p
        assert f.stat().st_size > 5000 and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "false positive" in text and "not found" in text
    assert "plot failed" not in text
    summary = json.loads(r.stdout[r.stdout.index("{"):])
    assert summary["photos_captured"] == 3


def test_report_of_an_empty_run_says_what_is_missing(tmp_path: pathlib.Path) -> None:
    from loopback.report import summarise, write_report

    (tmp_path / "logs").mkdir()
    index = write_report(tmp_path)
    text = index.read_text()
    assert "no gateway log" in text and "no agent logs" in text and "no plan" in text
    s = summarise(tmp_path)
    assert s["photos_captured"] == 0 and s["formation_rms_m"] is None and s["recall"] is None


def test_report_of_a_missing_dir_exits_2(tmp_path: pathlib.Path) -> None:
    r = subprocess.run([sys.executable, "-m", "skynet", "report", str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not a directory" in r.stderr


# --------------------------------------------------------------------------- flight metrics on truth

#: The synthetic flights' sample period (s of wall time): the SITLs' truth rate, 20 Hz.
FLY_DT_S = 0.05
#: FORMATION starts this long after the logs do (s of wall time).
FLY_START_S = 1.0


def _planned(plan, uid: int, s: float) -> np.ndarray:
    """Where the plan puts ``uid`` at plan time s: T_F*(s) + R_OF(s) ΔT(s) (eq. 5.18), ENU m."""
    return plan.centroid_reference(s)[0] + plan.r_of(s) @ plan.offset(uid, s)


def _fly(rd: pathlib.Path, plan, *, keeper_s, flown_s, end_tau_s: float, speedup: float = 1.0,
         lift_m: dict[int, float] | None = None, truth: bool = True) -> None:
    """A run directory of a flight in which nothing is wrong by the keepers' account.

    For every UAV of the plan: an agent log (phases takeoff -> formation at
    FLY_START_S -> land at the end; ``/agent/keeper`` s = keeper_s(τ) with
    err_m = 0.0; UavStates on its own key at the plan's position for that s),
    and with ``truth`` a SITL truth log (20 Hz, t_sim_s = speedup · wall s)
    at the plan's position for plan time flown_s(s), raised by lift_m[uid].
    τ is the plan time elapsed since FORMATION started: speedup · wall s.
    """
    from skynet import frames

    for d in ("plan", "logs"):
        (rd / d).mkdir(parents=True, exist_ok=True)
    (rd / "plan" / "plan.json").write_text(plan.to_json())
    shutil.copy(MISSION, rd / "plan" / "mission.toml")
    origin = frames.Origin.from_seq(plan.origin)
    t_form = T0 + int(FLY_START_S * 1e9)
    t_land = t_form + int(end_tau_s / speedup * 1e9)
    n = int((t_land - T0) / 1e9 / FLY_DT_S) + 20
    for uid in plan.uav_ids:
        with McapLog(rd / "logs" / f"agent-uav{uid}-20261212T000000.mcap") as log, \
                McapLog(rd / "logs" / f"sitl-uav{uid}.mcap") if truth else contextlib.nullcontext() as sim:
            log.event("/agent/phase", {"old": "preflight", "new": "takeoff", "reason": "cmd", "s": 0.0}, T0)
            log.event("/agent/phase", {"old": "initialise", "new": "formation", "reason": "slots", "s": 0.0},
                      t_form)
            log.event("/agent/phase", {"old": "formation", "new": "land", "reason": "end", "s": 0.0}, t_land)
            for k in range(n):
                t = T0 + int(round(k * FLY_DT_S * 1e9))
                tau = max(0.0, (t - t_form) / 1e9 * speedup)
                s = float(keeper_s(tau))
                if t_form <= t < t_land:
                    log.event("/agent/keeper", {"s": s, "rate": 1.0, "err_m": 0.0}, t)
                log.raw(keys.uav_state(SITE, uid), _state(uid, k, t, _planned(plan, uid, s)).encode(), t)
                if sim is not None:
                    pos = _planned(plan, uid, float(flown_s(s))) + [0.0, 0.0, (lift_m or {}).get(uid, 0.0)]
                    lat, lon, alt = frames.enu_to_geodetic(pos, origin)
                    sim.event("/sitl/truth", {"t_sim_s": (t - T0) / 1e9 * speedup, "pos_enu_m": pos.tolist(),
                                              "lat_deg": float(lat), "lon_deg": float(lon), "alt_m": float(alt)}, t)


def test_shape_error_shows_one_member_out_of_its_slot_the_keepers_do_not(plan, tmp_path) -> None:
    from loopback.report import summarise

    # uav2 flies 1.0 m above its slot the whole flight, every keeper says err_m = 0.0.
    # Fitting the shape over translation and yaw moves the body up by 1/3 m (the mean),
    # so the residuals are 2/3 m on uav2 and 1/3 m on each other member: RMS sqrt(2/9)
    # m, max 2/3 m, and the centroid is 1/3 m above the plan's. A vertical lift is used
    # because a yaw fit cannot absorb any of it. The bounds (1 mm) leave room for the
    # geodetic round trip of the truth log and float rounding only: the truth's 20 Hz
    # samples fall on the report's 10 Hz grid, so no interpolation error enters.
    assert plan.feasible and not plan.iwps  # the premise: the planned shape is the nominal one throughout
    rd = tmp_path / "run"
    _fly(rd, plan, keeper_s=lambda tau: min(tau, plan.duration_s), flown_s=lambda s: s,
         end_tau_s=plan.duration_s, lift_m={2: 1.0})
    s = summarise(rd)
    assert s["keeper_rms_m"] == 0.0 and s["keeper_max_m"] == 0.0
    assert s["formation_source"] == "simulation truth" and s["separation_source"] == "simulation truth"
    # every 10 Hz instant of FORMATION: [1.0, 1.0 + duration) s
    assert s["formation_samples"] == pytest.approx(plan.duration_s * 10, abs=1.5)
    assert s["formation_rms_m"] == pytest.approx(math.sqrt(2 / 9), abs=1e-3)
    assert s["formation_max_m"] == pytest.approx(2 / 3, abs=1e-3)
    assert s["tracking_rms_m"] == pytest.approx(1 / 3, abs=1e-3)
    assert s["lag_s"] == pytest.approx(0.0, abs=1e-3)
    # without the truth the same metrics use each autopilot's telemetry (here: exactly on plan)
    for f in (rd / "logs").glob("sitl-uav*.mcap"):
        f.unlink()
    s = summarise(rd)
    assert s["formation_source"] == "autopilot telemetry"
    assert s["formation_rms_m"] < 1e-3 and s["tracking_rms_m"] < 1e-3


def test_whole_formation_behind_its_reference_shows_as_tracking_error_not_shape(plan, tmp_path) -> None:
    from loopback.report import summarise

    # the vehicles fly the plan's shape exactly, LAG_S behind the keepers' reference (their
    # s runs at the plan's rate, err_m says 0.0): the centroid is where the plan was LAG_S
    # earlier. Expected tracking errors from the plan itself, at the report's 10 Hz instants
    # (plan time 0.1 k); the bound (1 cm) is the float rounding of the shared plan time and
    # the geodetic round trip, far below the metres of the error.
    lag_s = 2.0
    rd = tmp_path / "run"
    _fly(rd, plan, keeper_s=lambda tau: min(tau, plan.duration_s), flown_s=lambda s: max(s - lag_s, 0.0),
         end_tau_s=plan.duration_s)
    s = summarise(rd)
    taus = np.arange(0.0, plan.duration_s - 1e-6, 0.1)
    c = lambda x: plan.centroid_reference(x)[0]  # noqa: E731
    expect = np.array([np.linalg.norm(c(t) - c(max(t - lag_s, 0.0))) for t in taus])
    assert s["keeper_rms_m"] == 0.0
    assert s["formation_source"] == "simulation truth"
    assert s["tracking_max_m"] == pytest.approx(expect.max(), abs=0.01)
    assert s["tracking_rms_m"] == pytest.approx(math.sqrt(np.mean(expect ** 2)), abs=0.01)
    # 2 s at the plan's 3 m/s cruise: metres, unmistakably a failed flight
    assert s["tracking_max_m"] > 0.8 * lag_s * plan.ground_speed_mps
    # a rigid lag keeps the shape (the yaw fit follows the heading of 2 s earlier): geodetic
    # round trip and rounding only
    assert s["formation_max_m"] < 1e-3
    assert s["lag_s"] == pytest.approx(0.0, abs=1e-3)   # the reference itself kept to the plan's time


def test_a_reference_held_back_shows_as_lag_on_the_simulation_clock(plan, tmp_path) -> None:
    from loopback.report import summarise

    # the keepers stop their reference for HELD_S plan seconds mid-flight (rate 0: what they do
    # when their vehicles lag) and the vehicles track it exactly: no shape or tracking error, and
    # every err_m is 0.0, but the formation finishes HELD_S behind the plan. At speedup 2 the
    # elapsed plan time is the simulation's clock (t_sim_s), not the wall clock; the bound
    # (0.01 s) is float rounding: the clocks and s are exact at the grid's instants.
    held_s, t_stop, speedup = 3.0, 5.0, 2.0
    assert plan.duration_s > t_stop
    keeper = lambda tau: min(tau if tau < t_stop else max(t_stop, tau - held_s), plan.duration_s)  # noqa: E731
    rd = tmp_path / "run"
    _fly(rd, plan, keeper_s=keeper, flown_s=lambda s: s, end_tau_s=plan.duration_s + held_s, speedup=speedup)
    s = summarise(rd)
    assert s["keeper_rms_m"] == 0.0
    assert s["lag_s"] == pytest.approx(held_s, abs=0.01)
    assert s["formation_max_m"] < 1e-3 and s["tracking_max_m"] < 1e-3
    # with the autopilots' telemetry instead, the world's clock is wall time times the
    # agents' time_scale (their configs)
    for f in (rd / "logs").glob("sitl-uav*.mcap"):
        f.unlink()
    (rd / "config").mkdir()
    (rd / "config" / "agent-uav1.toml").write_text(f"uav_id = 1\n[flight]\ntime_scale = {speedup}\n")
    s = summarise(rd)
    assert s["formation_source"] == "autopilot telemetry"
    assert s["lag_s"] == pytest.approx(held_s, abs=0.01)


def test_shape_residuals_ignore_a_rigid_motion_and_keep_a_deformation() -> None:
    from loopback.report.flight import shape_residuals
    from skynet.formation import yaw_rotation

    offsets = np.array([[0.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [2.0, -1.0, 0.0]])
    rigid = np.array([5.0, -3.0, 10.0]) + offsets @ yaw_rotation(0.7).T   # turned and moved
    bent = rigid + [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]   # one member 1 m up
    res = shape_residuals(np.stack([rigid, bent]), np.stack([offsets, offsets]))
    assert res[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert res[1] == pytest.approx([1 / 3, 2 / 3, 1 / 3], abs=1e-9)
