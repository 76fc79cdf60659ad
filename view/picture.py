"""The live picture of the site: the newest state and status of every UAV,
its phase timeline, link delays, liveliness and recent detections; a JSON
snapshot of it for the page and the Foxglove channels.

Pure bookkeeping: it is fed decoded messages with the receive time
(monotonic s) and knows nothing of Zenoh or HTTP.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

from skynet import messages
from skynet.messages import Phase

#: A UAV whose state is older than this (s) is shown stale: at 25 Hz it has missed ~50 states.
STALE_AFTER_S = 2.0
#: Detections kept for the page (newest first), and defect marks kept for the map.
RECENT_DETECTIONS = 20
MAX_DEFECT_MARKS = 500
#: Two defects closer than this (m) are one mark (seen in overlapping photos).
SAME_DEFECT_M = 0.2
#: Operator commands kept for the page.
RECENT_COMMANDS = 20


@dataclasses.dataclass(slots=True)
class UavView:
    """What the view knows of one UAV; times are monotonic s of receipt."""

    uav_id: int
    state: messages.UavState | None = None
    state_t: float = -math.inf
    status: messages.UavStatus | None = None
    alive: bool | None = None
    link_delay_ms: float | None = None
    timeline: list[tuple[float, str]] = dataclasses.field(default_factory=list)


def _r(x: float, nd: int = 2) -> float | None:
    return round(float(x), nd) if math.isfinite(x) else None


class Picture:
    """The site as the view sees it. ``t0`` is the monotonic time the timeline counts from."""

    def __init__(self, mission_id: str, t0: float) -> None:
        self.mission_id = mission_id
        self.t0 = t0
        self.uavs: dict[int, UavView] = {}
        self.detections: collections.deque[dict[str, Any]] = collections.deque(maxlen=RECENT_DETECTIONS)
        self.defects: list[tuple[float, float, float]] = []
        self.n_detections = 0
        self.commands: collections.deque[dict[str, Any]] = collections.deque(maxlen=RECENT_COMMANDS)
        self.nodes: dict[str, bool] = {}

    def uav(self, uid: int) -> UavView:
        if uid not in self.uavs:
            self.uavs[uid] = UavView(uid)
        return self.uavs[uid]

    # ------------------------------------------------------------------ inputs
    def on_state(self, m: messages.UavState, now: float) -> None:
        u = self.uav(m.uav_id)
        u.state, u.state_t = m, now

    def on_status(self, m: messages.UavStatus, now: float) -> None:
        u = self.uav(m.uav_id)
        u.status = m
        if not self.mission_id and m.mission_id:
            self.mission_id = m.mission_id
        if not u.timeline or u.timeline[-1][1] != m.phase.value:
            u.timeline.append((round(now - self.t0, 2), m.phase.value))

    def on_detection(self, d: messages.Detection) -> None:
        self.n_detections += len(d.defects)
        self.detections.appendleft({
            "uav": d.uav_id, "photo_seq": d.photo_seq, "photo_id": d.photo_id,
            "defects": [{"kind": f.kind, "score": _r(f.score), "bbox_px": [_r(v, 1) for v in f.bbox_px],
                         "pos_enu_m": [_r(v) for v in f.pos_enu_m], "size_m": _r(f.size_m, 3)}
                        for f in d.defects]})
        for f in d.defects:
            p = f.pos_enu_m
            if len(self.defects) < MAX_DEFECT_MARKS and all(
                    sum((a - b) ** 2 for a, b in zip(p, q)) > SAME_DEFECT_M ** 2 for q in self.defects):
                self.defects.append(p)

    def on_link(self, r: messages.LinkReport) -> None:
        """A link report touching ``uavN`` gives that UAV's delay (the gateway's link to it first)."""
        for me, other in ((r.b, r.a), (r.a, r.b)):
            if me.startswith("uav") and me[3:].isdigit() and r.n > 0:
                u = self.uav(int(me[3:]))
                if other == "gateway" or u.link_delay_ms is None:
                    u.link_delay_ms = r.delay_ms

    def on_alive(self, role: str, ident: str, alive: bool) -> None:
        self.nodes[f"{role}/{ident}"] = alive
        if role == "uav" and ident.isdigit():
            self.uav(int(ident)).alive = alive

    def on_command(self, entry: dict[str, Any]) -> None:
        self.commands.appendleft(entry)

    # ------------------------------------------------------------------ output
    def uav_rows(self, now: float) -> list[dict[str, Any]]:
        rows = []
        for uid in sorted(self.uavs):
            u = self.uavs[uid]
            row: dict[str, Any] = {"id": uid, "alive": u.alive, "link_ms": None if u.link_delay_ms is None
                                   else _r(u.link_delay_ms, 1)}
            if u.state is not None:
                s = u.state
                row.update(pos=[_r(v) for v in s.pos_enu_m], yaw=_r(s.att_rpy_rad[2], 3),
                           speed=_r(math.hypot(*s.vel_enu_mps)), battery=_r(s.battery_pct, 1),
                           mode=s.mode, armed=s.armed, progress_s=_r(s.progress_s),
                           age_s=_r(now - u.state_t), stale=now - u.state_t > STALE_AFTER_S,
                           lat=s.lat_deg, lon=s.lon_deg, alt=_r(s.alt_amsl_m))
            st = u.status
            row.update(phase=st.phase.value if st else Phase.PREFLIGHT.value,
                       health=st.health if st else "", queued=st.photo_queue if st else 0,
                       captured=st.photos_captured if st else 0, acked=st.photos_acked if st else 0,
                       err_m=_r(st.formation_err_m) if st else None, at_slot=st.at_slot if st else False)
            rows.append(row)
        return rows

    def snapshot(self, now: float) -> dict[str, Any]:
        """The JSON frame the page draws (positions ENU m, yaw rad ENU, times s since t0)."""
        return {"t_s": _r(now - self.t0), "mission": self.mission_id, "uavs": self.uav_rows(now),
                "timeline": {str(uid): u.timeline for uid, u in sorted(self.uavs.items())},
                "detections": list(self.detections), "n_detections": self.n_detections,
                "defects": [[_r(v) for v in p] for p in self.defects],
                "commands": list(self.commands), "nodes": dict(sorted(self.nodes.items()))}
