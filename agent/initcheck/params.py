"""Inputs shared by the initialisation checks: their parameters and their error."""

from __future__ import annotations

import dataclasses


class InitCheckError(ValueError):
    """Inputs of the initialisation checks are malformed or unsafe."""


@dataclasses.dataclass(frozen=True, slots=True)
class InitParams:
    """Parameters of the checks. Lengths in m, times in s."""

    r_q_m: float = 0.5          # UAV radius including propellers (r_Q)
    margin_m: float = 0.5       # extra clearance for tracking error
    arrive_tol_m: float = 0.05  # at the slot when closer than this
    horizon_s: float = 0.2      # short-horizon conflict prediction (>= call period)

    @property
    def clearance_m(self) -> float:
        """D = 2·r_Q + margin (6.1 plus margin)."""
        return 2.0 * self.r_q_m + self.margin_m

