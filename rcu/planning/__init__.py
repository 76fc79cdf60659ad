"""Mission planning at the RCU (thesis 4.3.1, chapters 5 and 6). Pure numpy/scipy.

Entry point: :func:`plan_mission` (rcu.planning.pipeline): a
:class:`skynet.mission.Mission` -> a :class:`skynet.plan.Plan`. The mission
file schema and the plan's wire format live in the core (skynet.mission,
skynet.plan), because the agents and the simulator read them too.
"""

from __future__ import annotations

from .pipeline import plan_mission

__all__ = ["plan_mission"]
