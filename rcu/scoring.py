"""Detections against the ground truth: which true defects the photos show
(:func:`visible`) and how many of them were found (:func:`score`: recall and
precision). The truth is the JSON sitl/world.py writes (:func:`load_truth`)."""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from skynet.site import Site

from skynet.pinhole import project

from .camera_pose import CameraPose


class DefectLike(Protocol):
    @property
    def kind(self) -> Any: ...
    @property
    def pos_enu_m(self) -> Sequence[float]: ...
    @property
    def size_m(self) -> float: ...


@dataclasses.dataclass(frozen=True, slots=True)
class TruthDefect:
    """A ground-truth defect as the RCU reads it: id, kind, ENU position (m), size (m)."""

    id: int
    kind: str
    pos_enu_m: tuple[float, float, float]
    size_m: float


def load_truth(path: str | pathlib.Path) -> tuple[TruthDefect, ...]:
    """Read the ground-truth JSON written by sitl.world.World.save_ground_truth
    ({"version": 1, "defects": [{"id", "kind", "pos_enu_m", "size_m", ...}]})."""
    doc = json.loads(pathlib.Path(path).read_text())
    return tuple(TruthDefect(int(d["id"]), str(d["kind"]), tuple(float(x) for x in d["pos_enu_m"]),
                             float(d["size_m"])) for d in doc["defects"])


def _kind(x: Any) -> str:
    k = x.kind
    return str(getattr(k, "value", k))


def visible(truth: Sequence[DefectLike], poses: Sequence[CameraPose], site: Site,
            margin_px: float = 8.0, depth_tol_m: float = 0.05, min_cos: float = 0.5) -> list[DefectLike]:
    """The ground-truth defects whose centre is inside at least one photo
    (``margin_px`` from its border), not hidden behind another surface and
    seen within acos(``min_cos``) of head-on (requirement (i) of section
    4.3.1: inspection photos face the surface): the ones a detector should
    find."""
    if not truth:
        return []
    pts = np.array([t.pos_enu_m for t in truth], float)
    seen = np.zeros(len(truth), bool)
    for pose in poses:
        rot = pose.rotation
        px, depth = project(pts, pose.cam_pos_enu_m, rot, pose.intrinsics)
        inside = ((depth > 0) & (px[:, 0] >= margin_px) & (px[:, 0] <= pose.width - margin_px)
                  & (px[:, 1] >= margin_px) & (px[:, 1] <= pose.height - margin_px))
        idx = np.flatnonzero(inside & ~seen)
        if idx.size == 0:
            continue
        dirs = pts[idx] - np.asarray(pose.cam_pos_enu_m)
        hits = site.raycast(np.asarray(pose.cam_pos_enu_m), dirs)
        dist = np.linalg.norm(dirs, axis=1)
        unoccluded = hits.t * dist >= dist - depth_tol_m
        cos = np.abs(np.sum(hits.normal * dirs, axis=1)) / np.maximum(dist, 1e-9)
        seen[idx[unoccluded & (cos >= min_cos)]] = True
    return [t for t, s in zip(truth, seen) if s]


@dataclasses.dataclass(frozen=True, slots=True)
class Score:
    """Matching of found defects against the truth."""

    n_truth: int
    n_found: int
    true_positives: int
    recall: float
    precision: float
    matches: tuple[tuple[int, int, float], ...]   # (truth index, found index, distance m)


def score(found: Sequence[DefectLike], truth: Sequence[DefectLike], tol_m: float = 0.15,
          tol_frac: float = 0.5, match_kind: bool = True) -> Score:
    """One-to-one greedy matching, nearest first: a found defect matches a
    true one within ``tol_m + tol_frac * true size`` (and of the same kind
    when ``match_kind``). Recall = matched truth / truth, precision =
    matched found / found (1.0 for empty sets)."""
    pairs = []
    for i, t in enumerate(truth):
        tp = np.asarray(t.pos_enu_m, float)
        lim = tol_m + tol_frac * float(t.size_m)
        for j, f in enumerate(found):
            if match_kind and _kind(t) != _kind(f):
                continue
            d = float(np.linalg.norm(np.asarray(f.pos_enu_m, float) - tp))
            if d <= lim:
                pairs.append((d, i, j))
    pairs.sort()
    used_t: set[int] = set()
    used_f: set[int] = set()
    matches = []
    for d, i, j in pairs:
        if i in used_t or j in used_f:
            continue
        used_t.add(i)
        used_f.add(j)
        matches.append((i, j, d))
    tp = len(matches)
    return Score(len(truth), len(found), tp, tp / len(truth) if truth else 1.0,
                 tp / len(found) if found else 1.0, tuple(matches))
