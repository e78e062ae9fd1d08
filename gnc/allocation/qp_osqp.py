"""Bounded-QP allocation with OSQP's own API, set up once and warm-started.

The residual is carried as extra variables (``r = A t - y``) instead of forming
``P = 2 (A^T A + eps I)``: in that condensed form the near-flat null-space direction of a
saturated problem leaves OSQP up to 1e-2 off an exact solver even with polishing, while the
residual form agrees to 1e-6 at about twice the cost.

    min  r^T r + eps ||t - t_pref||^2
    s.t. A t - r = y,   lower <= t <= upper
"""

from __future__ import annotations

import numpy as np
import osqp
from scipy import sparse

from gnc.allocation import (
    AllocationProblem,
    BackendSolution,
    BackendStatus,
    register,
    scaled_rows,
)

# sigma (ADMM) regularises the KKT system by 1e-6 by default, the same size as eps here:
# with it OSQP lands up to 0.1 off in throttle along the flat null-space direction
# (measured on the 1 000-problem test), so it is set far below eps. OSQP's answer is only
# the start of the front end's exact active-set polish (gnc.allocation.polish), which the
# KKT check then certifies: OSQP's own polish is off and its tolerance 1e-6, which gives the
# same certified answers, to the bit on the benchmark stream, at half the cost of 1e-9 with
# polishing (27 against 50 us a saturated step, benchmarks/bench_allocation.py).
SETTINGS = dict(eps_abs=1e-6, eps_rel=1e-6, max_iter=20000, polishing=False, sigma=1e-12,
                verbose=False, warm_starting=True, adaptive_rho=True)


@register("osqp")
class OsqpBackend:
    """OSQP workspace per number of active engines; only the data change between steps."""

    bounded = True
    exact = False

    def __init__(self):
        self._work: dict[int, tuple] = {}

    def _setup(self, n: int, a: np.ndarray):
        p = sparse.diags(np.r_[np.full(n, 1.0), np.full(3, 2.0)], format="csc")
        # The sparsity pattern comes from the structure (A is dense 3 x n), not from the
        # values: built from A's values, an exact zero (an engine on z = 0, a zeroed
        # column) was dropped and its later update landed on another entry.
        big = sparse.bmat([[sparse.csc_matrix(np.ones((3, n))), -sparse.eye(3)],
                           [sparse.eye(n), None]], format="csc")
        # Ax holds A's values column by column in CSC order; record where A's sit.
        index = np.full((3, n), -1)
        for j in range(n):
            for k in range(big.indptr[j], big.indptr[j + 1]):
                if big.indices[k] < 3:
                    index[big.indices[k], j] = k
        if (index < 0).any():  # cannot happen with a dense pattern; never guess
            raise RuntimeError("OSQP pattern lost an entry of A")
        big.data[index] = a
        solver = osqp.OSQP()
        m = 3 + n
        solver.setup(p, np.zeros(n + 3), big, np.full(m, -1.0), np.full(m, 1.0), **SETTINGS)
        work = (solver, big.data.copy(), index, None)
        self._work[n] = work  # only once setup has succeeded
        return work

    def solve(self, problem: AllocationProblem):
        a, y = scaled_rows(problem)
        return self.solve_arrays(a, y, problem.lower, problem.upper, problem.preferred,
                                 problem.regularization)

    def solve_arrays(self, a, y, lower, upper, preferred, eps, h=None, f=None):
        """:meth:`solve` on the scaled rows ``(A, y)`` (the compiled front end's call;
        ``h, f``, the condensed QP, are not this form's)."""
        n = a.shape[1]
        work = self._work.get(n) or self._setup(n, a)
        solver, data, index, last = work
        # np.concatenate, not np.r_: r_ costs ~10 us a call, a tenth of the whole solve.
        q = np.concatenate((-2.0 * eps * preferred, np.zeros(3)))
        bounds = dict(q=q, l=np.concatenate((y, lower)), u=np.concatenate((y, upper)))
        if last is None or last[1] != eps or not np.array_equal(last[0], a):
            # New matrices mean a new KKT factorisation; in flight they change only with
            # the plant model or the lit set, so most steps update vectors alone.
            data[index] = a
            # P's first n diagonal entries hold 2 eps (the regulariser); a tiny floor keeps
            # P positive definite for eps = 0.
            px = np.r_[np.full(n, 2.0 * max(eps, 1e-12)), np.full(3, 2.0)]
            code = _update(solver, Px=px, Ax=data, **bounds)
            # The matrices are in the workspace only if the update took.
            self._work[n] = (solver, data, index, (a.copy(), eps) if code == 0 else None)
        else:
            code = _update(solver, **bounds)
        if code != 0:
            # A refused update leaves the old problem in the workspace: solving it would
            # return the previous throttles marked solved.
            return BackendSolution(BackendStatus.REFUSED, None,
                                   f"osqp update refused (code {code})")
        info, x = _solve(solver)
        if info.status_val not in (1, 2):  # solved, solved inaccurate
            return BackendSolution(BackendStatus.FAILED, None, info.status)
        # "solved inaccurate" too: the front end's KKT check and polish decide.
        return BackendSolution(BackendStatus.SOLVED, np.array(x[:n]), info.status)


def _solve(solver):
    """``(info, x)`` of one solve. The public ``OSQP.solve`` (osqp 1.x) also copies every
    info field into a new namespace, which costs as much as the solve on these small
    problems; the compiled extension's own solve is called where it is there."""
    raw = getattr(solver, "_solver", None)
    if raw is None or not hasattr(raw, "solution"):
        res = solver.solve(raise_error=False)
        return res.info, res.x
    raw.solve()
    return raw.info, raw.solution.x


def _update(solver, q=None, l=None, u=None, Px=None, Ax=None) -> int:  # noqa: E741
    """``OSQP.update`` that returns the solver's code (0 = taken); the public method
    drops it (osqp 1.x)."""
    raw = getattr(solver, "_solver", None)
    if raw is None or not hasattr(raw, "update_data_vec"):
        if l is not None and u is not None and not (np.asarray(l) <= np.asarray(u)).all():
            return 1
        solver.update(q=q, l=l, u=u, **({} if Px is None else dict(Px=Px, Ax=Ax)))
        return 0
    code = int(raw.update_data_vec(q=q, l=l, u=u) or 0)
    if code == 0 and Px is not None:
        code = int(raw.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None) or 0)
    return code
