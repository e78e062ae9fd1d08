"""The paper's allocation (Eq. 11): the pseudo-inverse, blind to throttle limits."""

from __future__ import annotations

import numpy as np

from gnc.allocation import (
    AllocationProblem,
    BackendSolution,
    BackendStatus,
    guarded_pinv,
    register,
)


@register("pinv")
class PinvBackend:
    """``t = (c - b) Q^T (Q Q^T)^-1``; clipping is left to the engines.

    The pseudo-inverse is kept until the scaled effectiveness changes (a new plant model or
    lit set), which is rare in flight; recomputing the SVD every step was a tenth of a run.
    """

    bounded = False
    exact = True

    def __init__(self):
        self._q = None
        self._pinv = None

    def compiled_allocate(self):
        """``(kernel, max_engines)``: the whole allocation in one compiled call
        (:func:`gnc.allocation.kernels.allocate_pinv`)."""
        from gnc.allocation import kernels
        return kernels.allocate_pinv, kernels.MAX_ENGINES

    def solve(self, problem: AllocationProblem):
        q = problem.effectiveness / problem.scales[:, None]
        if self._q is None or q.shape != self._q.shape or not np.array_equal(q, self._q):
            # Guarded truncation, as in gnc.allocation.pinv_solution.
            self._q, self._pinv = q, guarded_pinv(q)
        x = self._pinv @ ((problem.command - problem.bias) / problem.scales)
        return BackendSolution(BackendStatus.SOLVED, x)
