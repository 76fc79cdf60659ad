"""The RCU daemon: plan service, photo intake, defect detection (``skynet rcu``).

Wiring only; each component is a module:

* rcu.uplink: the client session to the site gateway (retried under a
  supervision policy until it opens or the daemon stops), and the link
  monitor "rcu" over it;
* rcu.plan_service: the mission, the plan (planned, read or reused) and the
  queryable ``skynet/{site}/plan/{mission}``;
* rcu.photo_intake: the queryable ``skynet/{site}/uav/*/photo/*``, the
  PhotoStore and the PhotoAck;
* rcu.detection_pipeline: detection of stored photos, the Detections on
  ``skynet/{site}/rcu/detection/{uav}/{seq}`` and ``STORE/defects.json``;
* rcu.journal: the log (stderr and ``rcu.mcap`` in ``log_dir``, default the
  store: every request received and every photo reply as raw channels on the
  request's key, replies on ``{key}/reply``; Detection messages, the link
  monitor's reports, foxglove.Log lines) and the counters.

Once the session is open the daemon runs in one skynet.lifecycle.Lifecycle:
planning is a critical task (it reports its own failure as an error reply);
detection and the link monitor are protected: a crash is logged, shown in
systemd's STATUS and retried under a backoff policy, and never stops the
intake. Readiness: the liveliness token ``skynet/{site}/alive/rcu/0``,
"rcu ready" on stdout once the queryables are declared, and READY/WATCHDOG/
STOPPING to systemd. The declarations reach the gateway a moment later: a
query sent right after "rcu ready" may find no queryable (agents retry); a
client that sees the token through the gateway also finds the queryables,
declared before it on the same link. SIGTERM/SIGINT: stop intake (undeclare
the queryables), drain the detection backlog for at most
``drain_timeout_s`` (what is left stays pending in the store), write
defects.json, flush the MCAP, close the mesh. A second signal exits at once.
"""

from __future__ import annotations

import asyncio
import logging
import pathlib
import sys

from skynet import keys
from skynet.lifecycle import Lifecycle, install_shutdown
from skynet.mcaplog import LogLevel, McapLog
from skynet.mesh import Mesh, QoS
from skynet.sdnotify import Notifier
from skynet.supervision import Policy, Supervisor, backoff

from .config import RcuConfig
from .detection_index import DetectionIndex, read_detections
from .detection_pipeline import DetectionPipeline
from .journal import Journal, mcap_path
from .photo_intake import PhotoIntake
from .plan_service import MissionSetup, PlanService, RcuError, prepare_mission
from .uplink import UavLinks, open_uplink

__all__ = ["DetectionIndex", "Rcu", "RcuError", "main", "read_detections"]

log = logging.getLogger("rcu")

#: photo queries handled at once; more get an error reply (the agents retry)
PHOTO_QUERIES_MAX_PENDING = 64
#: a crashed component (detection, link monitor) is restarted after this, doubling to the max (s)
COMPONENT_RETRY_FIRST_S = 2.0
COMPONENT_RETRY_MAX_S = 30.0


def component_policy() -> Policy:
    """Restart a crashed component for ever, backing off; each crash is logged and in the status."""
    return backoff(first_s=COMPONENT_RETRY_FIRST_S, max_s=COMPONENT_RETRY_MAX_S)


class Rcu:
    """The daemon. ``run()`` returns the exit code."""

    def __init__(self, cfg: RcuConfig) -> None:
        self.cfg = cfg
        self.site = cfg.site
        self.store_dir = pathlib.Path(cfg.store)
        self.stop = asyncio.Event()
        self.notifier = Notifier()
        self.journal = Journal(None)

    async def run(self) -> int:
        install_shutdown(self.stop)   # until the Lifecycle takes the signals over
        cfg = self.cfg
        self.store_dir.mkdir(parents=True, exist_ok=True)
        if cfg.mcap:
            self.journal.mcap = McapLog(mcap_path(pathlib.Path(cfg.log_dir) if cfg.log_dir else self.store_dir),
                                        recorder="rcu")
        intake: PhotoIntake | None = None
        detection: DetectionPipeline | None = None
        try:
            setup = prepare_mission(cfg, self.store_dir)
            intake = PhotoIntake(self.store_dir, self.journal, log_photo_jpeg=cfg.log_photo_jpeg,
                                 mission_id=setup.mission_id)
            await intake.open()
            detection = DetectionPipeline(cfg.detect, self.site, setup.mission_id, setup.site,
                                          self.store_dir, intake, self.journal)
            intake.on_stored = detection.enqueue
            plans = PlanService(cfg, self.store_dir, setup, self.journal)
            mesh = await open_uplink(cfg, self.stop, self.journal)
            if mesh is None:
                return 0  # stopped before the gateway was reachable
            try:
                await self._serve(mesh, setup, plans, intake, detection)
            finally:
                await mesh.close()
        finally:
            if detection is not None:
                await detection.close()
            if intake is not None:
                await intake.close()
            self.journal.close()
        return 0

    async def _serve(self, mesh: Mesh, setup: MissionSetup, plans: PlanService, intake: PhotoIntake,
                     detection: DetectionPipeline) -> None:
        """Serve until stopped. No await between entering the Lifecycle and
        ``ready``: systemd hears READY before the first WATCHDOG."""
        journal = self.journal
        detection.publish = lambda key, data: mesh.put(key, data, QoS.CONTROL)

        def on_change(sup: Supervisor) -> None:
            if sup.failed:
                journal.log(LogLevel.ERROR, sup.describe())
                detection.rescan()   # a restarted detection looks at the store again

        async with Lifecycle(f"rcu {self.site}", notifier=self.notifier, stop=self.stop) as lc:
            lc.critical(plans.make(), "plan")
            lc.protected(detection.run, "detection", component_policy(), on_change=on_change)
            if self.cfg.linkmon.enabled:
                links = UavLinks(mesh, self.site, self.cfg.linkmon, journal)
                lc.protected(links.follow, "liveliness of the uavs", component_policy(), on_change=on_change)
                lc.protected(links.monitor.run, "link monitor", component_policy(), on_change=on_change)
            lc.critical(self._status(lc), "status")
            q_plan = mesh.queryable(plans.key, plans.on_query)
            q_photo = mesh.queryable(keys.uav_photo_all(self.site), intake.on_query,
                                     max_pending=PHOTO_QUERIES_MAX_PENDING)
            token = mesh.token(keys.alive(self.site, "rcu", 0))
            journal.log(LogLevel.INFO, f"serving {plans.key} and {keys.uav_photo_all(self.site)}; "
                                       f"store {self.store_dir}")
            lc.ready(f"rcu {self.site}/{setup.mission_id}")
            print("rcu ready", flush=True)
            await lc.wait_stop()
            self.notifier.stopping()   # now: the drain below may take drain_timeout_s
            journal.log(LogLevel.INFO, "stopping: intake closed, draining detections")
            q_photo.close()
            q_plan.close()
            token.close()
            await detection.drain(self.cfg.drain_timeout_s)

    async def _status(self, lc: Lifecycle) -> None:
        """systemd's STATUS: the counters, and any component that failed."""
        while True:
            self.notifier.status("; ".join([self.journal.status(), *lc.problems()]))
            await asyncio.sleep(lc.watchdog_interval_s)


def main(cfg: RcuConfig) -> int:
    logging.basicConfig(level=getattr(logging, cfg.log_level.upper(), logging.INFO), stream=sys.stderr,
                        format="%(asctime)s rcu %(name)s %(levelname)s %(message)s")
    return asyncio.run(Rcu(cfg).run())
