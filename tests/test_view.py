"""`skynet view`: the live operator node, in one loopback flight (`skynet loopback --view`).

One flight of the default mission at --speedup 2 (as tests/test_loopback.py) carries every
assertion, to keep CI time: (i) a Foxglove WebSocket client written here from the published
protocol (github.com/foxglove/ws-protocol: advertise, subscribe, binary message frames) sees
the channels advertised and LocationFix, FrameTransform and SceneUpdate messages of 3 drones;
(ii) Debian's headless Chromium (through its chromedriver) loads the page, sends HOLD to all
from the page once the formation flies (the confirm dialog accepted) and sees every phase turn
to HOLD, then RESUME, sees 3 drone markers move on, and the mission completes; (iii) the loopback's own screenshot of
the page mid-flight is in the run directory and in the report. The flight itself is judged by the loopback's exit
code and summary (the SITLs' ground truth), not by what the view shows.
"""

from __future__ import annotations

import json
import pathlib
import queue
import shutil
import struct
import subprocess
import sys
import threading
import time

import pytest
from mcap.reader import make_reader

from skynet.mission import load_mission
from skynet.ports import free_ports

websockets_sync = pytest.importorskip("websockets.sync.client")
webdriver = pytest.importorskip("selenium.webdriver")
from PIL import Image  # noqa: E402  (after the skips: the [dev] extra brings both)
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support import expected_conditions as EC  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy/missions/bridge-ch6.toml"
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900),
              pytest.mark.skipif(not (shutil.which(CHROMIUM) and shutil.which(CHROMEDRIVER)),
                                 reason="needs Debian's chromium and chromium-driver (.ci/run installs them)")]
UAVS = (1, 2, 3)
#: Seconds for the loopback to bring up gateway, RCU (it plans with θ-PSO at start), 3 SITLs,
#: 3 agents and the view on a loaded 2-core machine (test_loopback's runs take ~60 s of it).
START_TIMEOUT_S = 400.0
#: Seconds for an event the flight produces within a few state periods (25 Hz) or a status
#: period (2 Hz): generous for a loaded machine, still far below the flight's ~2 min.
EVENT_TIMEOUT_S = 60.0
#: The page must update at least this often (the brief: >= 5 Hz; the view sends 10 Hz).
MIN_PAGE_RATE_HZ = 5.0
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1400,900")


def _pb_fields(buf: bytes) -> list[tuple[int, int, object]]:
    """Top-level protobuf fields (number, wire type, value): varints, doubles, floats, bytes."""
    out, i = [], 0
    while i < len(buf):
        key, i = _varint(buf, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            val, i = _varint(buf, i)
        elif wt == 1:
            val, i = struct.unpack_from("<d", buf, i)[0], i + 8
        elif wt == 2:
            n, i = _varint(buf, i)
            val, i = buf[i:i + n], i + n
        elif wt == 5:
            val, i = struct.unpack_from("<f", buf, i)[0], i + 4
        else:
            raise ValueError(f"wire type {wt}")
        out.append((num, wt, val))
    return out


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = val = 0
    while True:
        b = buf[i]
        i += 1
        val |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return val, i


class Loopback:
    """`skynet loopback --view` as a child process; its stdout lines in a queue."""

    def __init__(self, out: pathlib.Path, view_port: int) -> None:
        self.out = out
        self.proc = subprocess.Popen([sys.executable, "-m", "skynet", "loopback", str(MISSION), "--speedup", "2",
                                      "--out", str(out), "--view", f"127.0.0.1:{view_port}"],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.stderr: list[str] = []
        threading.Thread(target=lambda: [self.lines.put(ln.rstrip()) for ln in self.proc.stdout], daemon=True).start()
        threading.Thread(target=lambda: [self.stderr.append(ln) for ln in self.proc.stderr], daemon=True).start()

    def wait_line(self, prefix: str, timeout: float) -> str:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            try:
                line = self.lines.get(timeout=1.0)
            except queue.Empty:
                assert self.proc.poll() is None, f"loopback exited: {''.join(self.stderr)[-3000:]}"
                continue
            if line.startswith(prefix):
                return line
        raise AssertionError(f"no '{prefix}' line within {timeout:.0f} s")


def foxglove_check(ws_url: str, origin_lat: float) -> dict[str, int]:
    """Subscribe to every advertised channel; messages by topic until each drone has a fix, a
    transform and a scene entity. Asserts the payloads name the drone and sit at the site."""
    need = {f"/uav{u}/fix" for u in UAVS} | {f"/uav{u}/tf" for u in UAVS} | {"/scene"}
    counts: dict[str, int] = {}
    channels: dict[int, dict] = {}
    subs: dict[int, dict] = {}
    scene_ids: set[bytes] = set()
    with websockets_sync.connect(ws_url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                                 open_timeout=EVENT_TIMEOUT_S, max_size=None) as ws:
        assert ws.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
        t_end = time.monotonic() + EVENT_TIMEOUT_S
        while time.monotonic() < t_end and not (need <= {t for t, n in counts.items() if n >= 3}
                                                 and scene_ids >= {f"uav{u}".encode() for u in UAVS}):
            msg = ws.recv(timeout=EVENT_TIMEOUT_S)
            if isinstance(msg, str):
                op = json.loads(msg)
                if op.get("op") == "advertise":
                    new = [c for c in op["channels"] if c["id"] not in channels]
                    for c in new:
                        channels[c["id"]] = c
                        subs[len(subs) + 1] = c
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": sid, "channelId": c["id"]} for sid, c in subs.items() if c in new]}))
                continue
            assert msg[0] == 0x01, f"unexpected binary opcode {msg[0]}"   # message data
            sid, _t_ns = struct.unpack_from("<IQ", msg, 1)
            topic, payload = subs[sid]["topic"], msg[13:]
            counts[topic] = counts.get(topic, 0) + 1
            if topic.endswith("/fix"):
                fields = _pb_fields(payload)
                name = topic.split("/")[1].encode()
                assert (name in [v for _n, wt, v in fields if wt == 2]), (topic, fields)
                # latitude within 0.01 deg (~1 km) of the site's origin: the drone is at the site
                assert any(wt == 1 and abs(v - origin_lat) < 0.01 for _n, wt, v in fields), (topic, fields)
            elif topic.endswith("/tf"):
                strings = [v for _n, wt, v in _pb_fields(payload) if wt == 2]
                assert b"site" in strings and topic.split("/")[1].encode() in strings, (topic, strings)
            elif topic == "/scene":
                scene_ids |= {f"uav{u}".encode() for u in UAVS if f"uav{u}".encode() in payload}
    by_topic = {c["topic"]: c for c in channels.values()}
    assert need <= set(by_topic), set(by_topic)
    for u in UAVS:
        assert by_topic[f"/uav{u}/fix"]["schemaName"] == "foxglove.LocationFix"
        assert by_topic[f"/uav{u}/tf"]["schemaName"] == "foxglove.FrameTransform"
    assert by_topic["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    missing = {t for t in need if counts.get(t, 0) < 3}
    assert not missing, f"no messages on {missing}: {counts}"
    assert scene_ids == {f"uav{u}".encode() for u in UAVS}, scene_ids
    return counts


def _chromium(tmp: pathlib.Path):
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for f in CHROMIUM_FLAGS:
        opts.add_argument(f)
    opts.add_argument(f"--user-data-dir={tmp / 'chromium-profile'}")
    return webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=CHROMEDRIVER))


def _phases(driver) -> dict[str, str]:
    return {r.get_attribute("data-uav-id"): r.get_attribute("data-phase")
            for r in driver.find_elements(By.CSS_SELECTOR, "#uav-table tr[data-uav-id]")}


def _command_all(driver, action: str) -> None:
    driver.find_element(By.CSS_SELECTOR, f'header button[data-uav="all"][data-action="{action}"]').click()
    WebDriverWait(driver, EVENT_TIMEOUT_S).until(EC.alert_is_present())
    alert = driver.switch_to.alert
    assert action.upper() in alert.text and "ALL" in alert.text
    alert.accept()
    # every drone's CommandReply is shown (the agent answers once its autopilot took it)
    WebDriverWait(driver, EVENT_TIMEOUT_S).until(
        lambda d: d.find_element(By.ID, "cmd-reply").text.count(f"{action}: accepted") == len(UAVS))


def test_view_live_flight(tmp_path):
    out = tmp_path / "run"
    view_port = free_ports(1)[0]
    run = Loopback(out, view_port)
    driver = None
    try:
        driver = _chromium(tmp_path)  # up before the flight starts: formation lasts ~30 s at --speedup 2
        line = run.wait_line("view: ", START_TIMEOUT_S)
        url, ws_url = line.split()[1], line.split("Foxglove: ")[1].rstrip(")")
        assert url.startswith(f"http://127.0.0.1:{view_port}/?token=")
        origin_lat = load_mission(MISSION).site.origin[0]
        counts = foxglove_check(ws_url, origin_lat)

        t_load = time.monotonic()
        driver.get(url)
        wait = WebDriverWait(driver, EVENT_TIMEOUT_S)
        wait.until(lambda d: "bridge-ch6" in d.find_element(By.ID, "mission-status").text)
        markers = "#g-uavs [data-uav-id]"
        wait.until(lambda d: len(d.find_elements(By.CSS_SELECTOR, markers)) == len(UAVS))
        first_frame_s = driver.execute_script("return window.skynetView.firstFrameMs") / 1000.0

        def transforms(d):
            return {m.get_attribute("data-uav-id"): m.get_attribute("transform")
                    for m in d.find_elements(By.CSS_SELECTOR, markers)}
        # HOLD as soon as the formation flies: at --speedup 2 its leg lasts ~30 s, and on a loaded
        # machine every page round trip below takes a while, so the commands come first
        wait.until(lambda d: set(_phases(d).values()) == {"formation"})
        _command_all(driver, "hold")
        wait.until(lambda d: set(_phases(d).values()) == {"hold"})
        assert {m.get_attribute("data-phase") for m in driver.find_elements(By.CSS_SELECTOR, markers)} == {"hold"}
        _command_all(driver, "resume")
        wait.until(lambda d: "hold" not in set(_phases(d).values()))
        # the drones fly on: every marker moves (the leg, or the landing once it ends)
        before = transforms(driver)
        assert sorted(before) == [str(u) for u in UAVS]
        wait.until(lambda d: all(t != before[k] for k, t in transforms(d).items()))
        rate_hz = driver.execute_script("return window.skynetView.rateHz")
        assert rate_hz >= MIN_PAGE_RATE_HZ, rate_hz
        # each drone's marker carries the phase its table row shows (the DOM contract); read together in
        # the page, so that a phase change between two reads cannot tell them apart
        rows, marks = driver.execute_script(
            "const f = s => Object.fromEntries([...document.querySelectorAll(s)].map("
            "e => [e.dataset.uavId, e.dataset.phase]));"
            "return [f('#uav-table tr[data-uav-id]'), f('#g-uavs [data-uav-id]')];")
        assert rows == marks and sorted(rows) == [str(u) for u in UAVS], (rows, marks)
        frames = driver.execute_script("return window.skynetView.frames")
        page_s = time.monotonic() - t_load
        print(f"view: page rate {rate_hz:.1f} Hz, first frame {first_frame_s:.2f} s after navigation, "
              f"{frames} frames in {page_s:.0f} s; Foxglove messages {counts}")
        driver.quit()
        driver = None

        rc = run.proc.wait(timeout=600)
        summary = json.loads((out / "summary.json").read_text())
        assert summary["completed"], "".join(run.stderr)[-3000:]
        assert rc == 0, "".join(run.stderr)[-3000:]
        assert summary["exit_codes"]["view"] == 0, summary["exit_codes"]
    finally:
        if driver is not None:
            driver.quit()
        if run.proc.poll() is None:
            run.proc.terminate()
            run.proc.wait(timeout=120)

    # (iii) the loopback photographed the page mid-flight into the run directory, and the report shows it
    shot = out / "view-screenshot.png"
    assert summary["screenshot"] == str(shot), summary.get("screenshot")
    assert '<img src="view-screenshot.png"' in (out / "report" / "index.html").read_text()
    assert (out / "report" / "view-screenshot.png").read_bytes() == shot.read_bytes()
    # the screenshot is a real page: large and not one colour
    assert shot.stat().st_size > 20_000
    with Image.open(shot) as img:
        colours = img.convert("RGB").getcolors(maxcolors=1 << 20)
    assert colours is None or len(colours) > 50, len(colours or [])
    # who commanded what: stderr and the view's MCAP log, with the client's address and the reply
    err = (out / "logs" / "view.stderr").read_text()
    for u in UAVS:
        assert f"command from 127.0.0.1: hold uav{u} -> accepted" in err, err
    with open(out / "logs" / "view.mcap", "rb") as fh:
        logged = [json.loads(m.data) for _s, ch, m in make_reader(fh).iter_messages() if ch.topic == "/view/commands"]
    assert sorted((e["action"], e["uav"]) for e in logged) == sorted(
        (a, u) for a in ("hold", "resume") for u in UAVS), logged
    assert all(e["client"] == "127.0.0.1" and e["accepted"] for e in logged), logged
