"""The loopback's ``skynet view`` child (``--view``) and its screenshot of the page mid-flight.

Functions of a :class:`loopback.run.LoopbackRun` (``run``): its configs, its
children, its statuses and its summary.
"""

from __future__ import annotations

import asyncio
import socket

from skynet.messages import Phase

from .configs import LOOPBACK_HOST
from .screenshot import SCREENSHOT_NAME, ScreenshotUnavailable, capture

#: The Foxglove live connection's usual port (Foxglove's "Open connection" default).
FOXGLOVE_PORT = 8765
#: Seconds between two looks at the phases while waiting for the formation
WAIT_TICK_S = 0.25


def foxglove_address(host: str) -> str:
    """``host:8765`` when that port is free, else ``host:0`` (the view binds any free port and says which)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        try:
            s.bind((host, FOXGLOVE_PORT))
        except OSError:
            return f"{host}:0"
    return f"{host}:{FOXGLOVE_PORT}"


async def start_view(run, listen: str) -> str:
    """Start ``skynet view`` on ``listen`` (gcs role, a client of the gateway); its page URL (token included)."""
    cfgs = run.configs
    gw = cfgs.endpoint(LOOPBACK_HOST, run.gw_port)
    argv = ["view", "--site", run.site, "--mission", str(cfgs.mission_file), "--connect", gw,
            "--listen", listen, "--foxglove", foxglove_address(listen.rpartition(":")[0] or LOOPBACK_HOST),
            "--log-dir", str(run.out / "logs")]
    zenoh_file = cfgs.zenoh("gcs", "client", [], [gw]).get("zenoh_config")
    if zenoh_file:
        argv += ["--zenoh-config", str(zenoh_file)]
    child = await run._start("view", argv, "view ready")
    ready = next(line for line in child.lines if line.startswith("view ready"))
    url, _, fox = ready.removeprefix("view ready ").partition(" foxglove ")
    run.say(f"view: {url}  (Foxglove: {fox})")
    return url


async def screenshot_in_flight(run) -> None:
    """The view's page once every drone flies in formation: ``RUN_DIR/view-screenshot.png``
    (the report shows it); the summary's ``screenshot`` names it, or why there is none."""
    st = run.statuses
    while not (len(st) == len(run.ids) and all(m.phase is Phase.FORMATION for m in st.values())):
        await asyncio.sleep(WAIT_TICK_S)
    try:
        shot = await asyncio.to_thread(capture, run.view_url, run.out / SCREENSHOT_NAME, len(run.ids))
    except ScreenshotUnavailable as exc:
        run.summary["screenshot"] = None
        run.say(f"view: no screenshot: {exc}")
    except Exception as exc:  # noqa: BLE001 - a failed picture must not stop the flight
        run.summary["screenshot"] = None
        run.say(f"view: screenshot failed: {type(exc).__name__}: {exc}")
    else:
        run.summary["screenshot"] = str(shot)
        run.say(f"view: screenshot {shot}")
