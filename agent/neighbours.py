"""The other members as this agent hears them: their newest state and
status, their liveliness, and what was refused on the way.

:class:`Neighbours` is the table (pure) plus the three mesh subscriptions
that fill it (:meth:`run_states`, :meth:`run_status`, :meth:`run_alive`).
Every accepted message is checked first: a malformed one, or one whose
``sender`` is not the member its key names, is refused unread
(``Message.plausible`` on Zenoh's thread, so that it cannot displace the
member's real message pending there) or counted in ``bad_input``; one whose
key, ``uav_id`` and ``sender`` disagree after decoding is counted in ``forged``.
A state stamped more than :data:`FUTURE_WINDOW_S` ahead of our clock is
refused and counted in ``implausible`` (see :meth:`Neighbours.on_state` for
the ordering rule, which one forged state cannot wedge).
:meth:`picture` gives the flight policy its plain view (agent/policy), with
freshness decided by the failsafe's one staleness rule.

**How long a silent member's progress may be presumed.** The keeper takes a
member's progress as it is now: the value it last published, advanced at the
shared rate for the age of its state (agent/keeper.progress_now). That is
true only while its vehicle really flies on: an agent that stops publishing
(hung, starved, SIGSTOPped) leaves its vehicle on its last moving target for
the autopilot's GUID_TIMEOUT, then the vehicle stops. A member behind it in a
single file that presumed it moving for the failsafe's ``stale_s`` (1 s of
wall clock, i.e. ``time_scale`` s of plan time: 2 s at a 2x speed-up, twice
the coast) and then braked would close on it by ``v·(H - coast) + v/(2·brake
slew)``: below 2·r_Q at 3 m spacing. :func:`progress_horizon_s` bounds the
presumption so that the gap left is at least 2·r_Q plus a margin; past it the
member's progress is reported unknown (< 0), which the policy treats as it
treats a member rejoining: it brakes its reference and waits, and counts the
member again as soon as it is heard.
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import math
import time
from collections.abc import Callable

import numpy as np

from skynet import keys, messages
from skynet.mcaplog import McapLog
from skynet.mesh import Mesh, QoS, Subscription
from skynet.plan import Plan

from .failsafe import is_stale
from .steps import MemberView, Picture

#: A state stamped further ahead of our clock than this (s) is refused: members' clocks are
#: disciplined (GPS/NTP) to well under a second, and 5 s still admits a loosely set one, while a
#: forged stamp far in the future (2^63-1) would otherwise outrank every genuine state after it.
FUTURE_WINDOW_S = 5.0
NS_PER_S = 1_000_000_000
#: The members' states are taken into the table at every control tick, and at least this often (s)
#: between them (a table read by the status loop, or before the control loop runs)
STATE_POLL_S = 0.1
#: While the ticks take them, the state task only looks this often (s) whether they still do: a wake-up
#: of the event loop per STATE_POLL_S would cost more CPU than it buys (the ticks come every 40 ms)
STATE_WATCH_S = 1.0
#: What the stopping gap must keep beyond 2·r_Q: a vehicle's lag behind its reference and the
#: state's age on arrival (the mesh's latency and one state period), m
HORIZON_MARGIN_M = 0.5
#: The horizon is never shorter than this many state periods: a member heard on time always counts
MIN_HORIZON_STATE_PERIODS = 3.0
#: The plan is sampled this often (plan s) for the members' closest spacing and the fastest speed
SPACING_SAMPLE_S = 0.5
#: A member's progress reported while it is not known (before take-off, rejoining, silent too long)
UNKNOWN_PROGRESS_S = -1.0


def plan_spacing_speed(plan: Plan) -> tuple[float, float]:
    """The closest two members' references come (m, at equal plan times) and the fastest any
    reference moves (m/s), over the formation path."""
    ids = list(plan.uav_ids)
    ts = np.arange(0.0, plan.duration_s + SPACING_SAMPLE_S, SPACING_SAMPLE_S)
    pos = np.array([[plan.reference(m, t)[0] for t in ts] for m in ids])      # (N, T, 3)
    vel = np.array([[plan.reference(m, t)[1] for t in ts] for m in ids])
    speed = float(np.linalg.norm(vel, axis=2).max()) if len(ids) else 0.0
    gaps = [float(np.linalg.norm(pos[i] - pos[j], axis=1).min()) for i, j in itertools.combinations(range(len(ids)), 2)]
    return (min(gaps) if gaps else float("inf")), max(speed, plan.ground_speed_mps)


def progress_horizon_s(spacing_m: float, r_q_m: float, speed_mps: float, coast_s: float,
                       brake_slew_per_s: float) -> float:
    """How long (plan s) a silent member's progress may be presumed to advance.

    The silent member's vehicle coasts ``coast_s`` (GUID_TIMEOUT) at ``speed_mps`` before it stops;
    the member behind it, ``spacing_m`` back, runs on for the horizon H and then brakes its
    reference at ``brake_slew_per_s`` (rate 1 -> 0: v/(2·slew) metres). The gap left,
    spacing + v·coast - v·H - v/(2·slew), must stay >= 2·r_Q + HORIZON_MARGIN_M:

        H = coast + (spacing - 2 r_Q - margin) / v - 1 / (2 slew)

    (0 when even an immediate brake leaves too little: then the caller's floor applies)."""
    if speed_mps <= 0:
        return coast_s
    h = coast_s + (spacing_m - 2.0 * r_q_m - HORIZON_MARGIN_M) / speed_mps - 1.0 / (2.0 * brake_slew_per_s)
    return max(h, 0.0)


@dataclasses.dataclass(slots=True)
class Neighbour:
    state: messages.UavState | None = None
    seen_s: float | None = None          # monotonic time the newest state arrived
    order_t_ns: int = 0                  # its stamp, but no later than our clock when it came (UTC ns)
    status: messages.UavStatus | None = None
    status_seen_s: float | None = None
    alive: bool = False                  # its liveliness token is up


class Neighbours:
    """The member table of one agent (``self_id`` is never in it)."""

    def __init__(self, site: str, self_id: int, *, clock: Callable[[], float], mcap: McapLog | None = None,
                 event: Callable[..., None] | None = None, wall_ns: Callable[[], int] = time.time_ns) -> None:
        self.site = site
        self.self_id = self_id
        self.clock = clock
        self.wall_ns = wall_ns
        self.mcap = mcap
        self.event = event or (lambda topic, **fields: None)
        self.table: dict[int, Neighbour] = {}
        self.bad_input = 0
        self.forged = 0
        self.implausible = 0             # states stamped beyond FUTURE_WINDOW_S ahead of our clock
        self._subs: list[Subscription] = []
        self._state_sub: Subscription | None = None
        self._polled_mono_s = -math.inf   # time.monotonic() of the last poll_states()
        self._state_keys: dict[str, keys.Key] = {}
        self._sender_tags: dict[str, bytes] = {}   # key -> the sender tag its member's messages carry

    # ----------------------------------------------------------------- table
    def entry(self, uav_id: int) -> Neighbour:
        return self.table.setdefault(uav_id, Neighbour())

    def on_state(self, msg: messages.UavState, now_s: float, now_ns: int | None = None) -> bool:
        """Take a member's state unless it is implausible, replayed or reordered; whether it was taken.

        ``now_s`` is the monotonic arrival time, ``now_ns`` our UTC clock (default ``wall_ns()``).
        Refused: a stamp more than FUTURE_WINDOW_S ahead of ``now_ns``. Taken: a state newer than
        the last one, by its stamp (also a restarted sender, whose seq starts again) or by its seq
        (a sender whose clock stepped back). The last state's stamp counts as no later than our
        clock at its arrival, so a state stamped ahead of us (a fast clock, or a forgery inside the
        window) holds the genuine states after it back only until their stamps pass that moment."""
        now_ns = self.wall_ns() if now_ns is None else now_ns
        if msg.t_ns > now_ns + FUTURE_WINDOW_S * NS_PER_S:
            self.implausible += 1
            return False
        n = self.entry(msg.uav_id)
        if n.state is not None and msg.seq <= n.state.seq and msg.t_ns <= n.order_t_ns:
            return False
        n.state, n.seen_s, n.order_t_ns = msg, now_s, min(msg.t_ns, now_ns)
        return True

    def on_status(self, msg: messages.UavStatus, now_s: float) -> None:
        n = self.entry(msg.uav_id)
        n.status, n.status_seen_s = msg, now_s

    def on_alive(self, uav_id: int, alive: bool) -> None:
        self.entry(uav_id).alive = alive

    def drops(self) -> int:
        """Mesh input dropped: malformed (refused before or at decoding), forged and implausible."""
        return self.bad_input + self.forged + self.implausible + sum(sub.rejected for sub in self._subs)

    def picture(self, now_s: float, stale_s: float, progress_horizon_s: float | None = None) -> Picture:
        """The members heard within ``stale_s`` (s), with every member's last-seen time and liveliness.
        A member whose state is older than ``progress_horizon_s`` (wall s; None: no bound) is in it
        with its progress unknown (UNKNOWN_PROGRESS_S): see the module docstring."""
        fresh = {}
        for m, n in self.table.items():
            if n.state is None or is_stale(n.seen_s, now_s, stale_s):
                continue
            st = n.status
            age_s = now_s - n.seen_s
            silent = progress_horizon_s is not None and age_s > progress_horizon_s
            fresh[m] = MemberView(
                pos_enu_m=n.state.pos_enu_m, progress_s=UNKNOWN_PROGRESS_S if silent else n.state.progress_s,
                age_s=age_s,
                phase=st.phase if st is not None else None, c_i=st.c_i if st is not None else 0,
                at_slot=st.at_slot if st is not None else False, vel_enu_mps=n.state.vel_enu_mps,
                mode=n.state.mode)
        return Picture(fresh=fresh,
                       last_seen_s={m: n.seen_s for m, n in self.table.items() if n.seen_s is not None},
                       alive={m: n.alive for m, n in self.table.items()})

    # ------------------------------------------------------------------ mesh
    def _accept(self, s, cls, parsed: dict[str, keys.Key]):
        """A member's message of kind ``cls`` from sample ``s``, checked (see the module
        docstring) and logged raw; None when refused. ``parsed``: the keys parsed so far,
        at most one per uav id the key expression admits (1..255)."""
        try:
            k = parsed.get(s.key)
            if k is None:
                k = parsed[s.key] = keys.parse(s.key)
            msg = cls.decode(s.payload)
        except (messages.WireError, keys.KeyExprError):
            self.bad_input += 1
            return None
        if k.uav_id != msg.uav_id or msg.sender != f"uav{msg.uav_id}":
            self.forged += 1
            return None
        if msg.uav_id == self.self_id:
            return None
        if self.mcap is not None:
            self.mcap.raw(s.key, s.payload, s.t_ns)
        return msg

    def _sender_tag(self, key: str) -> bytes | None:
        """The sender tag of the member ``key`` names (None: not a member's key); Zenoh's thread."""
        tag = self._sender_tags.get(key)
        if tag is None:
            try:
                uid = keys.parse(key).uav_id
            except keys.KeyExprError:
                return None
            if uid is None:
                return None
            # at most one entry per uav id the key expression admits (1..255)
            tag = self._sender_tags[key] = messages.sender_tag(f"uav{uid}")
        return tag

    def _subscribe(self, mesh: Mesh, key: str, qos: QoS, cls, *, wake: bool = True) -> Subscription:
        # plausible(): garbage, and a message on a member's key that another sender
        # wrote, are refused on Zenoh's thread, so that a flood on a member's key
        # cannot displace its real state pending there (newest only)
        # remote_only: our own puts on these keys never reach the callback (no GIL, no decode)
        def prefilter(k: str, payload: bytes) -> bool:
            tag = self._sender_tag(k)
            return tag is not None and cls.plausible(payload, tag)

        sub = mesh.subscribe(key, qos, prefilter=prefilter, remote_only=True, wake=wake)
        self._subs.append(sub)
        return sub

    async def run_states(self, mesh: Mesh) -> None:
        """The members' states, without a wake-up per state: :meth:`poll_states` takes what
        arrived (the control loop calls it at every tick, right before :meth:`picture`), and
        this task does too every STATE_POLL_S when no tick did meanwhile (before the control loop
        runs, or if it stops), and while the ticks do it looks only every STATE_WATCH_S."""
        self._state_sub = self._subscribe(mesh, keys.uav_state_all(self.site), QoS.STATE, messages.UavState,
                                          wake=False)
        with self._state_sub as sub:
            while not sub.closed:
                if time.monotonic() - self._polled_mono_s >= STATE_POLL_S:
                    self.poll_states()
                    await asyncio.sleep(STATE_POLL_S)
                else:
                    await asyncio.sleep(STATE_WATCH_S)

    def poll_states(self) -> int:
        """Take the members' states that arrived since the last poll, each at its arrival
        time; how many were taken."""
        sub = self._state_sub
        if sub is None:
            return 0
        taken = 0
        now_s, mono_ns = self.clock(), time.monotonic_ns()
        self._polled_mono_s = mono_ns / NS_PER_S
        for s in sub.drain():
            msg = self._accept(s, messages.UavState, self._state_keys)
            if msg is not None:
                # the arrival on our clock: now, less the sample's age (it waited for this poll)
                taken += self.on_state(msg, now_s - (mono_ns - s.mono_ns) / NS_PER_S)
        return taken

    async def run_status(self, mesh: Mesh) -> None:
        parsed: dict[str, keys.Key] = {}
        with self._subscribe(mesh, keys.uav_status_all(self.site), QoS.CONTROL, messages.UavStatus) as sub:
            async for s in sub:
                msg = self._accept(s, messages.UavStatus, parsed)
                if msg is not None:
                    self.on_status(msg, self.clock())

    async def run_alive(self, mesh: Mesh) -> None:
        async for ev in mesh.liveliness(keys.alive_all(self.site, "uav")):
            try:
                uid = int(keys.parse(ev.key).ident)
            except (keys.KeyExprError, ValueError, TypeError):
                continue
            if uid == self.self_id:
                continue
            self.on_alive(uid, ev.alive)
            self.event("liveliness", uav=uid, alive=ev.alive)
