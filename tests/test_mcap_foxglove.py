"""A flown loopback's MCAP logs, read as Foxglove reads them.

One `skynet loopback` flight (3 SITLs, 3 agents, gateway, RCU) is shared by
every test here; its files are read with the mcap reader and every Foxglove
message is validated against the official JSON schemas
(tests/data/foxglove_schemas, see its README), every mesh message against
the JSON schema stored with it.
"""

from __future__ import annotations

import json
import math
import pathlib
import re
import subprocess
import sys
from collections import Counter, defaultdict

import jsonschema
import pytest
from mcap.reader import make_reader

from skynet import messages
from skynet.mcapjson import decode_logged

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "tests" / "data" / "foxglove_schemas"
UAVS = (1, 2, 3)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1200)]
#: The bridge site's origin is at -33.8756 deg, 151.1917 deg; the flight stays within a few
#: hundred metres of it, far inside 0.05 deg (~5 km): a fix outside is not of this site.
SITE_LAT_LON = (-33.8756, 151.1917)
SITE_RADIUS_DEG = 0.05


@pytest.fixture(scope="module")
def run(ch6_flight) -> dict:
    out, proc, summary = ch6_flight["out"], ch6_flight["proc"], ch6_flight["summary"]
    assert summary is not None, proc.stderr[-3000:]
    assert summary["completed"], proc.stderr[-3000:]
    files: dict[str, list] = {}
    schemas: dict[tuple[str, str], tuple[str, bytes]] = {}
    for f in sorted((out / "logs").glob("*.mcap")) + sorted((out / "rcu").glob("*.mcap")):
        with f.open("rb") as fh:
            reader = make_reader(fh)
            rows = []
            for sc, ch, m in reader.iter_messages(log_time_order=False):
                rows.append((ch.topic, sc.name if sc else "", ch.message_encoding, m.log_time, m.data))
                schemas[(f.name, sc.name if sc else "")] = (sc.encoding if sc else "", sc.data if sc else b"")
        files[f.name] = rows
    return {"out": out, "summary": summary, "files": files, "schemas": schemas}


def _owner(name: str) -> str:
    """The namespace a file's process records under: uavN (agent, SITL), rcu, gateway, view."""
    m = re.match(r"(agent|sitl)-uav(\d+)", name)
    return f"uav{m.group(2)}" if m else name.split(".")[0].split("-")[0]


def test_topics_are_namespaced_per_process_and_drone(run) -> None:
    for name, rows in run["files"].items():
        own = _owner(name)
        for topic in {r[0] for r in rows}:
            if topic == "/log":
                continue   # shared by design: each line names its process and drone
            # the RCU logs the boxes of drone N's photos next to its images
            ok = topic.startswith(f"/{own}/") or (own == "rcu" and re.fullmatch(r"/uav\d+/camera/annotations", topic))
            assert ok, (name, topic)
    sitl = {t for n, rows in run["files"].items() if n.startswith("sitl-") for t, *_ in rows}
    assert {f"/uav{u}/sitl/truth" for u in UAVS} | {f"/uav{u}/sitl/fix" for u in UAVS} <= sitl


def test_each_drone_state_is_recorded_once_by_its_own_agent(run) -> None:
    where: dict[str, set[str]] = defaultdict(set)
    for name, rows in run["files"].items():
        for topic, schema, *_ in rows:
            if schema == "skynet.UavState":
                where[topic].add(name)
    for u in UAVS:
        files = where[f"/uav{u}/state"]
        assert len(files) == 1 and next(iter(files)).startswith(f"agent-uav{u}-"), files
        # what the others heard it send: under their neighbour topic, never as its state
        for v in set(UAVS) - {u}:
            assert f"/uav{v}/neighbours/uav{u}/state" in where
    for topic in where:
        assert re.fullmatch(r"/uav\d+/(neighbours/uav\d+/)?state", topic), topic
    agent1 = next(rows for n, rows in run["files"].items() if n.startswith("agent-uav1-"))
    own = [decode_logged(messages.UavState, d) for t, s, _e, _lt, d in agent1 if t == "/uav1/state"]
    assert own and {st.uav_id for st in own} == {1}


def _by_schema(run) -> dict[str, list[tuple[str, str, dict]]]:
    out: dict[str, list] = defaultdict(list)
    for name, rows in run["files"].items():
        for topic, schema, enc, _t, data in rows:
            if enc == "json":
                out[schema].append((name, topic, json.loads(data)))
    return out


def test_foxglove_messages_are_there_and_pass_the_official_schemas(run) -> None:
    by = _by_schema(run)
    topics = defaultdict(set)
    for schema, rows in by.items():
        for _n, topic, _m in rows:
            topics[schema].add(topic)
    for u in UAVS:
        assert f"/uav{u}/tf" in topics["foxglove.FrameTransform"]
        assert f"/uav{u}/trail" in topics["foxglove.PosesInFrame"]
        assert f"/uav{u}/scene" in topics["foxglove.SceneUpdate"]
        assert f"/uav{u}/camera/image" in topics["foxglove.CompressedImage"]
        assert f"/uav{u}/camera/calibration" in topics["foxglove.CameraCalibration"]
        assert f"/uav{u}/fix" in topics["foxglove.LocationFix"]
        pairs = {(m["parent_frame_id"], m["child_frame_id"]) for _n, t, m in by["foxglove.FrameTransform"]
                 if t == f"/uav{u}/tf"}
        assert pairs == {("site", f"uav{u}"), (f"uav{u}", f"uav{u}_camera")}
    assert "/rcu/scene" in topics["foxglove.SceneUpdate"]
    assert any(t.endswith("/camera/annotations") for t in topics["foxglove.ImageAnnotations"])
    ids = {e["id"] for _n, t, m in by["foxglove.SceneUpdate"] if t == "/rcu/scene" for e in m["entities"]}
    assert {"plan/centroid", "defects"} <= ids and any(i.startswith("obstacle/") for i in ids)
    assert any(i.startswith("surface/") for i in ids) and {f"plan/uav{u}" for u in UAVS} <= ids
    # one image topic per camera: no per-photo topics
    assert not [t for s in topics.values() for t in s if re.search(r"/photo/\d+|/detection/\d+/\d+", t)]
    checked = Counter()
    for schema, rows in by.items():
        if not schema.startswith("foxglove."):
            continue
        official = json.loads((SCHEMAS / f"{schema.split('.', 1)[1]}.json").read_text())
        validator = jsonschema.Draft7Validator(official)
        for name, topic, msg in rows:
            errors = list(validator.iter_errors(msg))
            assert not errors, (name, topic, errors[0].message)
            checked[schema] += 1
    assert len(checked) >= 8, checked


def test_mesh_messages_are_json_with_their_stored_schema(run) -> None:
    validators = {}
    n = 0
    for name, rows in run["files"].items():
        for topic, schema, enc, _t, data in rows:
            if not schema.startswith("skynet.") or schema == "skynet.Event":
                continue
            assert enc == "json", (name, topic, enc)
            senc, sdata = run["schemas"][(name, schema)]
            assert senc == "jsonschema", (name, schema)
            v = validators.get((name, schema)) or validators.setdefault(
                (name, schema), jsonschema.Draft7Validator(json.loads(sdata)))
            errors = list(v.iter_errors(json.loads(data)))
            assert not errors, (name, topic, errors[0].message)
            n += 1
    assert n > 100   # every agent's states alone are hundreds


def test_no_empty_message_and_no_empty_schema_encoding(run) -> None:
    for name, rows in run["files"].items():
        empty = [t for t, _s, _e, _lt, d in rows if not d]
        assert not empty, (name, Counter(empty))
    for (name, schema), (enc, data) in run["schemas"].items():
        assert schema and enc and data, (name, schema)


def test_the_map_has_no_null_island_fix(run) -> None:
    fixes = [(n, t, m) for n, t, m in _by_schema(run)["foxglove.LocationFix"]]
    assert len({t for _n, t, _m in fixes}) >= 2 * len(UAVS)   # /uavN/fix and /uavN/sitl/fix
    for name, topic, m in fixes:
        lat, lon = m["latitude"], m["longitude"]
        assert math.dist((lat, lon), SITE_LAT_LON) < SITE_RADIUS_DEG, (name, topic, lat, lon)


def test_warnings_and_statustext_reach_log(run) -> None:
    lines = [m for _n, t, m in _by_schema(run)["foxglove.Log"] if t == "/log"]
    names = {m["name"] for m in lines}
    assert {f"agent/uav{u}" for u in UAVS} | {"rcu", "gateway"} <= names, names
    for u in UAVS:
        mine = [m for m in lines if m["name"] == f"agent/uav{u}"]
        # the autopilot's STATUSTEXT (e.g. "Land complete, disarming" at the end of the flight)
        assert any(m["message"].startswith("autopilot: ") for m in mine), [m["message"] for m in mine][:20]
        # a warning of the agent's Python logging (without --secure: "plans ... are unauthenticated")
        assert any(m["level"] >= 3 for m in mine), [m["message"] for m in mine][:20]


def test_merge_writes_every_channel_of_the_run(run, tmp_path) -> None:
    merged = tmp_path / "run.mcap"
    proc = subprocess.run([sys.executable, "-m", "skynet", "log", "merge", str(run["out"]), "-o", str(merged),
                           "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    want = Counter()
    for rows in run["files"].values():
        for topic, schema, *_ in rows:
            want[(topic, schema)] += 1
    got = Counter()
    times = []
    with merged.open("rb") as fh:
        for sc, ch, m in make_reader(fh).iter_messages(log_time_order=False):
            got[(ch.topic, sc.name)] += 1
            times.append(m.log_time)
    assert got == want
    assert times == sorted(times)


def test_the_report_reads_the_new_topics(run) -> None:
    s = run["summary"]
    # flown paths, formation and separation from /uavN/sitl/truth; photos from /uavN/agent/photo;
    # link delays from the gateway's /gateway/link/report/*
    assert s["formation_source"] == "simulation truth" and s["separation_source"] == "simulation truth"
    assert s["formation_samples"] > 0 and s["photos_captured"] > 0
    assert (run["out"] / "report" / "index.html").is_file()
