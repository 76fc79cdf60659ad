"""The transfer from take-off to the formation slots (pure), under the
initialisation checks of thesis 4.3.3 (Fig. 4.3; agent/initcheck).

:func:`plan_transfer` computes every member's transfer route, speed and
priority rank once from the plan (take-offs and slots at s = 0), identically
on every agent. :func:`transfer_target` is one round of Fig. 4.3 for this
UAV: the shared picture in, its action c_i and the target to fly out.

Positions ENU m, speeds m/s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from skynet.messages import Phase
from skynet.plan import Plan

from skynet.formation import TRANSFER_LAYER_MARGIN_M

from . import initcheck
from .config import FlightConfig

#: extra clearance over 2·r_Q for the transfer (skynet.formation: the loader checks the site's
#: ceiling against the layers it gives), m
TRANSFER_MARGIN_M = TRANSFER_LAYER_MARGIN_M
#: the carrot flown at leads the vehicle by this much flight time along its route, s
CARROT_LEAD_S = 1.0
_MIN_STEP_M = 1e-6  # below this the carrot is where we are: no direction to fly


@dataclasses.dataclass(frozen=True, slots=True)
class Transfer:
    """Every member's transfer, in the plan's member order."""

    ids: list[int]
    routes: list[np.ndarray]       # (K_i, 3) each, ending at the slot
    speeds_mps: np.ndarray         # (N,)
    rank: np.ndarray               # (N,) priority, 0 highest (Fig. 4.3: shortest ΔT_i first)
    params: initcheck.InitParams

    def route(self, uav_id: int) -> np.ndarray:
        return self.routes[self.ids.index(uav_id)]


def plan_transfer(plan: Plan, uav_radius_m: float, flight: FlightConfig) -> Transfer:
    """Layered transfer routes from each take-off to its slot at s = 0, and the fixed priority ranks."""
    ids = list(plan.uav_ids)
    takeoffs = np.array([plan.uav(m).takeoff for m in ids], float)
    slots = np.array([plan.reference(m, 0.0)[0] for m in ids], float)
    params = initcheck.InitParams(r_q_m=uav_radius_m, margin_m=TRANSFER_MARGIN_M,
                                  arrive_tol_m=flight.slot_tolerance_m)
    routes, _ = initcheck.layered_routes(takeoffs, slots, params)
    speeds = np.full(len(ids), flight.transfer_speed_mps)
    return Transfer(ids, routes, speeds, initcheck.priority_order(routes, speeds), params)


@dataclasses.dataclass(frozen=True, slots=True)
class MemberPicture:
    """What one member of the transfer looks like to the others."""

    pos_enu_m: np.ndarray
    active: bool     # present (heard from): its route counts
    moving: bool     # its c_j = 1 and it has not arrived


@dataclasses.dataclass(frozen=True, slots=True)
class TransferStep:
    decision: initcheck.Decision
    at_slot: bool
    #: where to fly: (position, velocity) ENU; None: hold where the vehicle is
    target: tuple[np.ndarray, np.ndarray] | None


def absent_position(transfer: Transfer, k: int, dropped: bool) -> np.ndarray:
    """Where a member not heard from is taken to be: at its slot if it was
    given up on (it may have arrived before it went silent), else at its start."""
    return transfer.routes[k][-1] if dropped else transfer.routes[k][0]


def transfer_target(transfer: Transfer, uav_id: int, pos_enu_m: np.ndarray,
                    picture: dict[int, MemberPicture], decision: initcheck.Decision | None = None) -> TransferStep:
    """One round of the initialisation checks for ``uav_id`` (Fig. 4.3), or with ``decision``
    given, the target that decision flies from ``pos_enu_m`` (the checks not run again).

    ``picture`` holds every member of ``transfer.ids`` (this UAV's own entry
    included). Flying (c_i = 1): the target is a carrot ``CARROT_LEAD_S`` of
    flight ahead on the remaining route, at most the transfer speed; arrived:
    the slot; holding (c_i = 0): None."""
    ids = transfer.ids
    i = ids.index(uav_id)
    d = decision
    if d is None:
        pos = np.array([picture[m].pos_enu_m for m in ids], float)
        active = np.array([picture[m].active for m in ids], bool)
        moving = np.array([picture[m].moving for m in ids], bool)
        d = initcheck.decide(i, pos, transfer.routes, transfer.speeds_mps, moving, transfer.rank, transfer.params,
                             active=active)
    route = transfer.routes[i]
    slot = route[-1]
    px, py, pz = (float(x) for x in pos_enu_m)
    dist = math.dist(slot.tolist(), (px, py, pz))
    at_slot = dist <= transfer.params.arrive_tol_m
    v = float(transfer.speeds_mps[i])
    if at_slot:
        return TransferStep(d, True, (slot, np.zeros(3)))
    if d.c == 1:
        # scalar math: this runs at every control tick of the initialisation
        cx, cy, cz = initcheck.carrot_on_route(route, (px, py, pz), v * CARROT_LEAD_S)
        sx, sy, sz = cx - px, cy - py, cz - pz
        k = min(v, dist) / max(math.sqrt(sx * sx + sy * sy + sz * sz), _MIN_STEP_M)
        return TransferStep(d, False, (np.array((cx, cy, cz)), np.array((sx * k, sy * k, sz * k))))
    return TransferStep(d, False, None)


def all_at_slots(others: list[int], phase_of: dict[int, Phase | None], at_slot_of: dict[int, bool]) -> bool:
    """Whether every other member reports being at its slot (or already flying the formation)."""
    return all(phase_of.get(m) is not None and (at_slot_of.get(m, False) or phase_of[m] is Phase.FORMATION)
               for m in others)
