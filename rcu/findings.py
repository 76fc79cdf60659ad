"""What detection found: one defect in one photo (:class:`Found`), and the
physical defects behind detections in overlapping photos (:func:`merge`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from skynet.messages import Defect

#: weight of a view that touches the image border (only part of the defect seen)
PARTIAL_VIEW_WEIGHT = 0.3
#: the smallest cosine a view's weight uses (a grazing view still counts a little)
MIN_WEIGHT_VIEW_COS = 0.05


@dataclasses.dataclass(frozen=True, slots=True)
class Found:
    """One detection in one photo: the wire Defect, whether it touches the
    image border (then only part of it was seen), and the cosine of the
    angle between the line of sight and the surface normal (1 = head-on)."""

    photo_id: str
    defect: Defect
    partial: bool
    view_cos: float = 1.0

    @property
    def weight(self) -> float:
        """How much this view counts when views disagree: head-on, complete
        views see a defect's true shape; oblique ones foreshorten it."""
        return (PARTIAL_VIEW_WEIGHT if self.partial else 1.0) * max(self.view_cos, MIN_WEIGHT_VIEW_COS) ** 2


@dataclasses.dataclass(frozen=True, slots=True)
class MergedDefect:
    """One physical defect: kind (weighted vote of its views, see
    :attr:`Found.weight`), weighted mean ENU position (m), largest size seen
    (m), best score, the photos it is in."""

    kind: str
    pos_enu_m: tuple[float, float, float]
    size_m: float
    score: float
    photo_ids: tuple[str, ...]


def merge(found: Sequence[Found], link_m: float = 0.12, link_frac: float = 0.5) -> list[MergedDefect]:
    """Join detections of the same defect from overlapping photos: two are
    one when their 3D distance is at most ``link_m + link_frac * max size``
    (single linkage, union-find)."""
    n = len(found)
    if n == 0:
        return []
    pos = np.array([f.defect.pos_enu_m for f in found])
    size = np.array([f.defect.size_m for f in found])
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    lim = link_m + link_frac * np.maximum(size[:, None], size[None])
    for i, j in zip(*np.nonzero(np.triu(d <= lim, 1))):
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            parent[rj] = ri
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    out = []
    for members in groups.values():
        votes: dict[str, float] = {}
        for i in members:
            votes[found[i].defect.kind] = votes.get(found[i].defect.kind, 0.0) + found[i].weight
        kind = max(sorted(votes), key=lambda k: votes[k])
        w = np.array([found[i].weight for i in members])
        p = (pos[members] * w[:, None]).sum(0) / w.sum()
        out.append(MergedDefect(kind, tuple(float(v) for v in p), float(size[members].max()),
                                float(max(found[i].defect.score for i in members)),
                                tuple(sorted({found[i].photo_id for i in members}))))
    return out
