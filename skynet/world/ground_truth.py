"""The ground truth file of a world's defects: JSON {"version", "seed", "frame", "defects": [...]}, each
defect with kind, pos_enu_m, size_m and its geometry. Read by :func:`load_ground_truth` and
rcu.detect.load_truth."""

from __future__ import annotations

import json
import pathlib
from collections.abc import Sequence

from skynet.fsio import atomic_write
from skynet.world.defects import TrueDefect

GROUND_TRUTH_VERSION = 1


def save_ground_truth(path: str | pathlib.Path, seed: int, defects: Sequence[TrueDefect]) -> None:
    """Write the defects of the world of ``seed`` to ``path`` (atomically)."""
    doc = {"version": GROUND_TRUTH_VERSION, "seed": int(seed), "frame": "site ENU, m",
           "defects": [d.to_json() for d in defects]}
    atomic_write(pathlib.Path(path), json.dumps(doc, indent=1).encode())


def load_ground_truth(path: str | pathlib.Path) -> tuple[TrueDefect, ...]:
    """Read a file written by :func:`save_ground_truth`."""
    doc = json.loads(pathlib.Path(path).read_text())
    if doc.get("version") != GROUND_TRUTH_VERSION:
        raise ValueError(f"{path}: ground truth version {doc.get('version')!r}, expected {GROUND_TRUTH_VERSION}")
    return tuple(TrueDefect.from_json(d) for d in doc["defects"])
