"""Bounded-QP allocation with DAQP, a dual active-set solver: exact on small dense QPs.

    min  ||A t - y||^2 + eps ||t - t_pref||^2,   lower <= t <= upper
"""

from __future__ import annotations

import daqp
import numpy as np

from gnc.allocation import (
    AllocationProblem,
    BackendSolution,
    BackendStatus,
    register,
    scaled_rows,
)


@register("daqp")
class DaqpBackend:
    """One DAQP workspace per number of active engines, updated in place each step."""

    bounded = True
    exact = True  # an active-set method: its answer needs no polish, only the KKT check

    def __init__(self):
        self._work: dict[int, daqp.Model] = {}

    def solve(self, problem: AllocationProblem):
        n = problem.n
        a, y = scaled_rows(problem)
        eps = max(problem.regularization, 1e-12)
        h = 2.0 * (a.T @ a + eps * np.eye(n))
        f = -2.0 * (a.T @ y + eps * problem.preferred)
        return self._solve_qp(h, f, problem.lower.astype(float), problem.upper.astype(float))

    def compiled_allocate(self):
        """``(kernel, max_engines)``: the whole allocation compiled around DAQP's C solver
        (:func:`gnc.allocation.daqp_c.allocate`), or ``(None, 0)`` where the binding does
        not hold (another daqp release)."""
        from gnc.allocation import daqp_c, kernels
        if not daqp_c.AVAILABLE:
            return None, 0
        return daqp_c.allocate, kernels.MAX_ENGINES

    def solve_arrays(self, a, y, lower, upper, preferred, eps, h, f):
        """:meth:`solve` on arrays the compiled front end has built (``h``, ``f`` are the
        QP's, from :func:`gnc.allocation.kernels.prepare`)."""
        return self._solve_qp(h, f, lower, upper)

    def _solve_qp(self, h, f, lo, hi):
        n = f.shape[0]
        model = self._work.get(n)
        if model is None:
            model = daqp.Model()
            ret = model.setup(h, f, np.zeros((0, n)), hi, lo, np.zeros(n, dtype=np.int32))
            code = ret[0] if isinstance(ret, tuple) else ret
            if code is not None and int(code) < 0:
                return BackendSolution(BackendStatus.REFUSED, None,
                                       f"daqp setup failed (code {code})")
            self._work[n] = model  # cached only once setup has succeeded
        else:
            code = model.update(H=h, f=f, bupper=hi, blower=lo)
            if code is not None and int(code) < 0:
                # A refused update leaves a workspace that "solves" to NaN with exitflag
                # 1; drop it so that the next problem sets up afresh.
                del self._work[n]
                return BackendSolution(BackendStatus.REFUSED, None,
                                       f"daqp update failed (code {code})")
        x, _, exitflag, _ = model.solve()
        if exitflag < 1:
            return BackendSolution(BackendStatus.FAILED, None, f"daqp exitflag {exitflag}")
        return BackendSolution(BackendStatus.SOLVED, np.asarray(x, float), "solved")
