"""Bounded-QP allocation with DAQP, a dual active-set solver: exact on small dense QPs.

    min  ||A t - y||^2 + eps ||t - t_pref||^2,   lower <= t <= upper
"""

from __future__ import annotations

import daqp
import numpy as np

from gnc.allocation import AllocationProblem, register, scaled_rows


@register("daqp")
class DaqpBackend:
    """One DAQP workspace per number of active engines, updated in place each step."""

    bounded = True

    def __init__(self):
        self._work: dict[int, daqp.Model] = {}

    def solve(self, problem: AllocationProblem):
        n = problem.n
        a, y = scaled_rows(problem)
        eps = max(problem.regularization, 1e-12)
        h = 2.0 * (a.T @ a + eps * np.eye(n))
        f = -2.0 * (a.T @ y + eps * problem.preferred)
        lo, hi = problem.lower.astype(float), problem.upper.astype(float)
        empty = np.zeros((0, n))
        model = self._work.get(n)
        if model is None:
            model = self._work[n] = daqp.Model()
            model.setup(h, f, empty, hi, lo, np.zeros(n, dtype=np.int32))
        else:
            model.update(H=h, f=f, bupper=hi, blower=lo)
        x, _, exitflag, _ = model.solve()
        if exitflag < 1:
            return None, f"daqp exitflag {exitflag}"
        return np.asarray(x, float), "solved"
