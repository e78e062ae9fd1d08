"""Bounded-QP allocation in cvxpy, solved by Clarabel: the readable reference.

The problem is built once per number of engines with Parameters (DPP), so each solve only
sets values. It is the cross-check of the fast backends, not meant for the control loop.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from gnc.allocation import (
    AllocationProblem,
    BackendSolution,
    BackendStatus,
    register,
    scaled_rows,
)


@register("cvxpy")
class CvxpyBackend:
    """Clarabel through cvxpy; "optimal_inaccurate" answers are left to the front end's KKT
    check and polish, which either make them exact or turn them into a fallback."""

    bounded = True
    exact = False

    def __init__(self):
        self._work: dict[int, tuple] = {}

    def _build(self, n: int):
        t = cp.Variable(n)
        a = cp.Parameter((3, n))
        y = cp.Parameter(3)
        lo, hi, pref = cp.Parameter(n), cp.Parameter(n), cp.Parameter(n)
        sqrt_eps = cp.Parameter(nonneg=True)
        # sqrt(eps) t - sqrt(eps) t_pref, with the product precomputed to stay DPP.
        objective = cp.sum_squares(a @ t - y) + cp.sum_squares(sqrt_eps * t - pref)
        prob = cp.Problem(cp.Minimize(objective), [t >= lo, t <= hi])
        self._work[n] = (prob, t, a, y, lo, hi, pref, sqrt_eps)
        return self._work[n]

    def solve(self, problem: AllocationProblem):
        n = problem.n
        prob, t, a, y, lo, hi, pref, sqrt_eps = self._work.get(n) or self._build(n)
        a.value, y.value = scaled_rows(problem)
        sqrt_eps.value = float(np.sqrt(problem.regularization))
        lo.value, hi.value = problem.lower, problem.upper
        pref.value = sqrt_eps.value * problem.preferred
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                   tol_feas=1e-12, max_iter=200)
        if prob.status not in ("optimal", "optimal_inaccurate") or t.value is None:
            return BackendSolution(BackendStatus.FAILED, None, str(prob.status))
        return BackendSolution(BackendStatus.SOLVED, np.asarray(t.value), str(prob.status))
