"""Formation initialisation checks: each UAV's binary action c_i (thesis 4.3.3, Fig. 4.3).

Every UAV flies from the point it climbed to after take-off to its formation
slot along a transfer route (a polyline in the site ENU frame, metres). At
~10 Hz each agent evaluates :func:`decide` on the shared picture (all members'
positions, routes, speeds and last published c_j) and flies on (c_i = 1) or
holds (c_i = 0). Every agent runs the same pure function on the same picture,
so they all compute the same action vector; :func:`decide_all` returns it.

Clearance. D = 2·r_Q + margin (6.1 asks d(P_m, P_n) >= 2·r_Q; the margin
absorbs tracking error). "Tube" of a path = points within D of it.

The three checks of 4.3.3, as used here (``rem_k`` = the remaining route of
UAV k, from its current position to its slot):

* crossing: ``rem_k`` comes within D of the remaining route of a UAV that is
  already flying (it holds a reservation of its whole remaining tube);
* conflict: ``rem_k`` enters the conflict region (ball of radius D) of a UAV
  that is holding position; and, as a short-horizon safety net, the pieces of
  route both UAVs sweep in the next ``horizon_s`` at their current speeds
  (holding UAVs: at their reported velocity) come within D of each other;
* deadlock: k's slot lies within D of the remaining route of a UAV that has
  not yet passed it (arriving would wall that UAV in), or ``rem_k`` enters the
  slot of a UAV that has already arrived there.

Decision rule (Fig. 4.3, made deterministic and non-preemptive):

1. Priority. Once, at transfer start, :func:`priority_order` ranks the UAVs
   by their initial remaining flight time ΔT_i (shorter first, Fig. 4.3),
   ties broken by id. The order is fixed for the whole transfer, so it
   cannot flip-flop as the ΔT_i change. It decides who goes when two waiting
   UAVs' tubes meet; the deadlock and conflict checks override it where the
   geometry demands another order (a quicker UAV whose slot lies on a slower
   one's route waits for it; a UAV parked on a higher-ranked one's route
   leaves first).
2. Committed UAVs (c_j = 1 last round, not yet arrived) keep flying: their
   tubes were checked when they started and only shrink as they progress.
3. Holding UAVs are considered in rank order; UAV k starts iff it passes the
   crossing check against every flying UAV (including those started earlier
   in this round), the conflict check against every UAV that stays put, and
   the deadlock check against every unfinished UAV.
4. The short-horizon conflict check is applied to every UAV allowed to fly;
   in a consistent picture it never fires (its pieces lie inside the checked
   tubes); it is there for stale or inconsistent pictures.

Safety (any routes, starts and slots pairwise >= D apart, a consistent
picture, UAVs on their routes): flying UAVs have
pairwise disjoint tubes (each starter checks against all flyers, and tubes
only shrink), and no flyer's tube contains a holding or arrived UAV (checked
at start; a holder only moves once it has checked the flyers' tubes; an
arrived UAV is at the end of a route that was checked). Flyers stay on their
routes and holders stay put, so every pair stays >= D > 2·r_Q apart during
the step as well as at its ends.

Liveness. Let the precedence relation (:func:`precedence`) be "m before f"
when m's start lies in f's initial tube (m must leave first) or f's slot lies
in m's initial tube (m must pass first). If it is acyclic (which
:func:`layered_routes` guarantees), then for any fixed rank: suppose nobody
is flying. Committed UAVs never stop (the checks that could stop them only
fire on an inconsistent picture), so every unfinished UAV is still at its
start with its initial route. Let f be an unfinished UAV with no unfinished
predecessor (it exists: the relation is acyclic). If no UAV ranked above f
starts this round, f passes all checks: no flyer to cross; no holder's start
in its tube (that holder would precede f); no arrived UAV's slot in its tube
(that UAV could not have arrived while f's unchanged route still ran through
its slot: deadlock check); its own slot on no unfinished route (that UAV
would precede f). So some UAV starts. Hence at every step at least one UAV
flies at full speed, every flyer reaches its slot, and the transfer ends
within sum_i L_i / v_i + N·dt. Two UAVs never both wait forever, and two UAVs
whose tubes meet never both fly.

After an external hold mid-transfer (HOLD command, failsafe) the picture is
arbitrary: safety still holds, liveness needs the precedence of the
*remaining* routes (:func:`remaining_route`) to be acyclic; a UAV stopped on
another's route with its own slot on that route too is a true deadlock of
the fixed routes and needs new routes (e.g. :func:`layered_routes` from the
current positions after a vertical separation).

Straight routes can have a cyclic precedence (a head-on swap at one altitude:
each start lies on the other's route). Then the rule still keeps everyone
apart but may stop for good; :func:`precedence_is_acyclic` lets the planner
reject such routes, and :func:`layered_routes` builds routes that avoid it:
UAV layers h_i ascending in slot altitude (then id), spaced D + arrive_tol
(+ 1 mm) apart and that far above the highest slot; route = (T.xy, h_i) ->
(G.xy, h_i) -> G. Horizontal legs are then > D from every other layer, start
and slot, also from a UAV that has arrived anywhere within arrive_tol of its
slot (with slots stacked in z, layers only D apart would leave a UAV that
arrived arrive_tol above its slot on a lower layer's route: a deadlock), and
the only precedences left are "lower slot first" and "lower layer leaves first", both
along the layer order, hence acyclic.

API. At transfer start: ``routes`` (from the plan or :func:`layered_routes`),
``rank = priority_order(routes, speed_mps)``. Each round:
``decide(i, pos_enu_m, routes, speed_mps, moving, rank, params, active=...,
vel_enu_mps=...) -> Decision(uav, c, reason, blocking_uav, rank,
remaining_time_s)``; ``decide_all`` gives c (N,) and every Decision.
:func:`simulate` runs kinematic agents on it (for tests and for the planner to
validate an initialisation). On real vehicles, ``arrive_tol_m`` must cover the
autopilot's settling error and ``margin_m`` its tracking error plus speed
times state latency.

Pure numpy; no I/O, no asyncio. Modules: params (InitParams, D), geometry
(distances between routes), routes (layered routes, precedence, priority),
decide (the checks of Fig. 4.3), simulate (kinematic transfer).
"""

from .decide import Decision, Reason, decide, decide_all
from .geometry import (_EPS, _remaining_routes, carrot_on_route, point_along, polyline_dist_matrix, remaining_route,
                       route_length_m, route_piece, seg_seg_dist)
from .params import InitCheckError, InitParams
from .routes import layered_routes, precedence, precedence_is_acyclic, priority_order, remaining_times_s
from .simulate import SimResult, simulate

__all__ = [
    "Decision", "InitCheckError", "carrot_on_route", "InitParams", "Reason", "SimResult", "decide", "decide_all", "layered_routes",
    "point_along", "polyline_dist_matrix", "precedence", "precedence_is_acyclic", "priority_order",
    "remaining_route", "remaining_times_s", "route_length_m", "route_piece", "seg_seg_dist", "simulate",
    "_EPS", "_remaining_routes",
]
