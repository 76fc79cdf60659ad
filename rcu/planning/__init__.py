"""Mission planning at the RCU (thesis 4.3.1, chapters 5 and 6). Pure numpy/scipy.

Entry points (imported lazily so ``skynet --help`` stays fast):

* :func:`load_mission` (skynet.mission): TOML -> frozen Mission;
* :func:`plan_mission` (rcu.planning.pipeline): Mission -> Plan;
* :class:`Plan` (skynet.plan): plan.json with ``to_json``/``from_json``
  and the per-tick lookups ``reference``, ``centroid_reference``, ``offset``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["load_mission", "parse_mission", "Mission", "MissionError", "plan_mission", "Plan"]

_WHERE = {"load_mission": "mission", "parse_mission": "mission", "Mission": "mission",
          "MissionError": "mission", "plan_mission": "pipeline", "Plan": "plan"}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
