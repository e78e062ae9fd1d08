"""On-board adaptation: maneuver at failure onset, SLSFD, plant-model update, lockout."""

from __future__ import annotations

from dataclasses import dataclass

from gnc.config import param


@dataclass(frozen=True)
class AdaptationConfig:
    """Adaptive control allocation (paper Sec. IV-V)."""

    enabled: bool = param(True, doc="run the maneuver and re-identify at failure onset")
    maneuver_T_s: float = param(1.5, lo=0.1, hi=60.0, unit="s")
    maneuver_amp: float = param(0.05, lo=0.0, lo_open=True, hi=0.4,
                                doc="peak throttle deviation, fraction of full thrust")
    method: str = param("casadi", choices=("casadi", "simplex", "schroeder"))
    objective: str = param("rpf", choices=("rpf", "vehicle"))
    starts: int = param(10, lo=1, hi=1000)
    seed: int = param(0, lo=0)
