"""What a stuck engine that cannot shut down leaves the vehicle: the balanced thrust range.

An engine stuck at full thrust keeps pushing and turning the vehicle. The others must cancel
its pitch and yaw moment, and every lit engine runs at least at its minimum throttle, so
there is a smallest total thrust with zero moment. If that exceeds the weight, the vehicle
cannot hover or descend at constant speed: it can only decelerate, and the only landing is
a terminal burn timed so that the speed reaches the touchdown speed at the ground. For each
subset of the other engines lit, the smallest and largest balanced thrust is a linear
program (scipy HiGHS); the subset with the smallest is reported.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from gnc.vehicle import EngineGeometry


@dataclass(frozen=True)
class BalancedThrust:
    """Balanced (zero pitch and yaw moment) thrust with engine ``stuck`` at full thrust.

    Attributes
    ----------
    stuck : int
        The stuck engine (1-based).
    min_thrust_n, max_thrust_n : float
        Smallest and largest total thrust along body +x with zero moment [N] (NaN: none).
    min_lit, max_lit : tuple of int
        The other engines lit (1-based) for each.
    """

    stuck: int
    min_thrust_n: float
    max_thrust_n: float
    min_lit: tuple
    max_lit: tuple

    def hover_mass_limit_kg(self, gravity_mps2: float) -> float:
        """Mass [kg] above which the vehicle can hover (below it, it can only decelerate)."""
        return self.min_thrust_n / gravity_mps2


def balanced_thrust(geom: EngineGeometry, stuck: int) -> BalancedThrust:
    """The balanced thrust range of :class:`BalancedThrust` for engine ``stuck`` (1-based)."""
    n = geom.n
    i = stuck - 1
    q = geom.arms * geom.max_thrust_n  # (3, n) N and N m per unit throttle
    others = [k for k in range(n) if k != i]
    best_min = (np.inf, ())
    best_max = (-np.inf, ())
    for r in range(1, len(others) + 1):
        for lit in itertools.combinations(others, r):
            idx = list(lit)
            a_eq = q[1:, idx]
            b_eq = -q[1:, i] * geom.throttle_max[i]
            bounds = [(geom.throttle_min[k], geom.throttle_max[k]) for k in idx]
            for sign, best in ((1.0, "min"), (-1.0, "max")):
                res = linprog(sign * q[0, idx], A_eq=a_eq, b_eq=b_eq, bounds=bounds,
                              method="highs")
                if res.status != 0:
                    continue
                total = float(q[0, idx] @ res.x + q[0, i] * geom.throttle_max[i])
                if best == "min" and total < best_min[0]:
                    best_min = (total, tuple(k + 1 for k in idx))
                if best == "max" and total > best_max[0]:
                    best_max = (total, tuple(k + 1 for k in idx))
    nan = float("nan")
    return BalancedThrust(stuck, best_min[0] if np.isfinite(best_min[0]) else nan,
                          best_max[0] if np.isfinite(best_max[0]) else nan,
                          best_min[1], best_max[1])
