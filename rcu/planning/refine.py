"""Local refinement of an optimiser's best path: a deterministic pattern search on J.

Not in the thesis. θ-PSO (5.1)-(5.4) and the baselines stop after their
iteration budget still some way from the bottom of the basin they found.
On a mission with an IWP the remaining descent is long and shallow: the
reconfiguration term J_R (6.5) averages the distance to the IWP over the
segment nodes, which are equally many on every leg, so J falls as the
waypoints gather at the IWP along the corridor, a few hundredths of a metre
of J per metre they move. A swarm at the end of its budget barely follows
such a valley; a pattern search does, in a few dozen steps. The pipeline
applies it to the best path of every optimiser alike (pipeline.py), so the
comparison between them stays fair.

The search is a generalised pattern search (a batched compass search in a
moving frame). Each waypoint has three directions: along the path (the
horizontal direction from its predecessor to its successor), across it
(horizontal, perpendicular) and up. A move shifts a block of consecutive
waypoints (``BLOCK_SIZES`` of them: one alone, or a run of 2 or 4 together,
which lets waypoints gathered at one spot travel as a group) by the
block's step in one of those directions, each waypoint along its own
frame; every block and direction has its own step, ``step_m`` at first.
One call of the vectorised cost evaluates every move forward and back,
plus the last accepted move repeated (the pattern move); then one more
path evaluates all the improving one-waypoint moves together. The cheapest
of those replaces the path when it is cheaper. A step that improved grows
(``GROW``, up to one leg of evenly spaced waypoints), one that did not
shrinks (``SHRINK``); the search ends when every step is below
``min_step_m`` or after ``max_evaluations`` paths. Moving along the path
rather than along x and y follows the valley, where compass moves in x or
y would lengthen the path (J1, 5.7) at every step. Waypoints stay in the
search box (clipped, as the optimisers' are). The cost is the thesis's J
(5.6)-(5.15), (6.4)-(6.5) plus J_V, unchanged; the result is never
costlier than its start.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .cost import CostModel

#: first step (m) in every direction of every block
STEP_M = 0.5
#: the search ends when every step is below this (m)
MIN_STEP_M = 1e-3
#: at most this many paths evaluated (about a fifth of θ-PSO's default 100 x 301)
MAX_EVALUATIONS = 6000
#: the block sizes moved: runs of this many consecutive waypoints
BLOCK_SIZES = (1, 2, 4)
#: a step that improved J is multiplied by GROW, one that did not by SHRINK
GROW = 2.0
SHRINK = 0.5


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Refined:
    """The refined particle ``x`` (3v,), its ``cost``, the cost it started from
    (``initial_cost``), the batched cost ``calls`` and the paths evaluated (``evaluations``)."""

    x: np.ndarray
    cost: float
    initial_cost: float
    calls: int
    evaluations: int


def frames(cm: CostModel, wps: np.ndarray) -> np.ndarray:
    """The search directions of free waypoints ``wps`` (v, 3): (v, 3, 3) unit vectors,
    per waypoint along the path (horizontal, predecessor to successor), across it
    (horizontal, to the left) and up. Where predecessor and successor coincide
    horizontally, along is east."""
    full = np.vstack([cm.start, wps, cm.target])
    t = full[2:, :2] - full[:-2, :2]
    n = np.hypot(t[:, 0], t[:, 1])[:, None]
    t = np.where(n > 1e-9, t / np.maximum(n, 1e-12), np.array([1.0, 0.0]))
    f = np.zeros((len(wps), 3, 3))
    f[:, 0, :2] = t
    f[:, 1, 0], f[:, 1, 1] = -t[:, 1], t[:, 0]
    f[:, 2, 2] = 1.0
    return f


def refine(cm: CostModel, x, *, step_m: float = STEP_M, min_step_m: float = MIN_STEP_M,
           max_evaluations: int = MAX_EVALUATIONS, block_sizes=BLOCK_SIZES) -> Refined:
    """Pattern search on J from particle ``x`` (3v,) (module docstring); deterministic."""
    v = cm.waypoints
    w = np.clip(cm.decode(np.asarray(x, float)), cm.lo, cm.hi)
    f = f0 = float(_safe(cm(cm.encode(w)[None]))[0])
    max_step = float(np.linalg.norm(cm.target - cm.start)) / (v + 1)
    k = np.arange(v)
    blocks = np.array([(k >= i) & (k < i + b) for b in block_sizes if b <= v for i in range(v - b + 1)])
    single = blocks.sum(axis=1) == 1                                     # (B,) one-waypoint moves
    h = np.full((len(blocks), 3), float(step_m))                         # per block: along, across, up
    last = np.zeros_like(w)                                             # the last accepted move
    sign = np.array([1.0, -1.0])[:, None, None, None, None]
    calls = evals = 0
    while evals < max_evaluations and h.max() >= min_step_m:
        d = frames(cm, w).transpose(1, 0, 2)                             # (3 dirs, v, 3)
        step = h[:, :, None, None] * blocks[:, None, :, None] * d[None]  # (B, 3, v, 3)
        trial = np.concatenate([(w + sign * step[None]).reshape(-1, v, 3), (w + last)[None]])
        trial = np.clip(trial, cm.lo, cm.hi)
        c = _safe(cm(cm.encode(trial)))
        calls, evals = calls + 1, evals + len(trial)
        cs = c[:-1].reshape(2, len(blocks), 3)
        back = cs[1] < cs[0]                                             # (B, 3) the better sign
        better = np.minimum(cs[0], cs[1]) < f
        i = int(np.argmin(c))
        best_c, best_w = float(c[i]), trial[i]
        both = better & single[:, None]
        if both.sum() > 1:                                               # the improving single moves at once
            pick = np.where(back, -1.0, 1.0) * both
            comb = np.clip(w + (pick[:, :, None, None] * step).sum(axis=(0, 1)), cm.lo, cm.hi)
            cc = float(_safe(cm(cm.encode(comb)[None]))[0])
            evals += 1
            if cc < best_c:
                best_c, best_w = cc, comb
        if best_c < f:
            last, w, f = best_w - w, best_w, best_c
        else:
            last = np.zeros_like(w)
        h = np.where(better, np.minimum(h * GROW, max_step), h * SHRINK)
    return Refined(cm.encode(w), f, f0, calls, evals)


def _safe(c: np.ndarray) -> np.ndarray:
    """Costs with NaN as +inf (a NaN must never be accepted)."""
    return np.where(np.isnan(c), np.inf, c)
