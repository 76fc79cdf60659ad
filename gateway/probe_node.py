"""``skynet linkmon``: a standalone link-monitor node (a probe node for tests
and for measuring a link by hand)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import pathlib
import sys
import threading

from skynet import keys
from skynet.lifecycle import Lifecycle, install_shutdown
from skynet.linkmon import LinkMonitor
from skynet.mcaplog import McapLog
from skynet.mesh import Mesh, MeshConfig
from skynet.messages import LinkReport

from .live_nodes import LiveNodes, node_name

#: the gateway's own liveliness role: a probe node probes the gateway too
GATEWAY_ROLE = "gateway"


async def run_linkmon(mesh_cfg: MeshConfig, site: str, me: str, peers: list[str] | None, *,
                      token: str | None, rate_hz: float, report_s: float, timeout_s: float,
                      window_s: float = 10.0,
                      mcap_path: pathlib.Path | None, watch_stdin_eof: bool = False) -> int:
    """A link-monitor node: prints ``linkmon ready`` then one ``report
    {json}`` line per LinkReport it publishes, until SIGTERM/SIGINT (or,
    with ``watch_stdin_eof``, stdin closes). ``peers`` None: follow the site's liveliness (uavs, rcu,
    gateway); [] responder only."""
    stop = asyncio.Event()
    install_shutdown(stop)   # a signal while the session opens; the Lifecycle takes over after
    alive = LiveNodes()

    def peers_fn() -> list[str]:
        return peers if peers is not None else alive.names()

    def on_report(r: LinkReport) -> None:
        s = mon.summaries().get((r.a, r.b))
        print("report " + json.dumps({"a": r.a, "b": r.b, "n": r.n, "delay_ms": r.delay_ms,
                                      "jitter_ms": r.jitter_ms, "loss_pct": r.loss_pct,
                                      "p50_ms": s.to_dict()["p50_ms"] if s else None,
                                      "p99_ms": s.to_dict()["p99_ms"] if s else None}),
              flush=True)

    async def track(mesh: Mesh) -> None:
        async with mesh.liveliness(keys.alive_all(site)) as sub:
            async for ev in sub:
                name = node_name(ev.key) or (GATEWAY_ROLE if f"/alive/{GATEWAY_ROLE}/" in ev.key else None)
                if name is not None:
                    alive.update(name, ev.key, ev.alive)

    async with contextlib.AsyncExitStack() as stack:
        mcap = None
        if mcap_path is not None:
            mcap = McapLog(mcap_path)
            stack.callback(mcap.close)
        mesh = await stack.enter_async_context(Mesh.open(mesh_cfg))
        if token:
            role, _, ident = token.partition("/")
            mesh.token(keys.alive(site, role, ident))
        mon = LinkMonitor(mesh, site, me, None if peers == [] else peers_fn, rate_hz=rate_hz,
                          report_s=report_s, timeout_s=timeout_s, window_s=window_s, mcap=mcap,
                          on_report=on_report)
        async with Lifecycle(f"linkmon {me}", stop=stop) as lc:
            lc.critical(mon.run(), "linkmon")
            lc.critical(track(mesh), "liveliness")
            if watch_stdin_eof:
                loop = asyncio.get_running_loop()

                def watch_stdin() -> None:  # a daemon thread: never holds up the exit
                    with contextlib.suppress(Exception):
                        sys.stdin.read()
                    with contextlib.suppress(RuntimeError):
                        loop.call_soon_threadsafe(lc.stop.set)

                threading.Thread(target=watch_stdin, daemon=True).start()
            await mon.ready.wait()
            print(f"linkmon ready {me}", flush=True)
            lc.ready(f"linkmon {me}")
            await lc.wait_stop()
    return 0
