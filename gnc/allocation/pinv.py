"""The paper's allocation (Eq. 11): the pseudo-inverse, blind to throttle limits."""

from __future__ import annotations

from gnc.allocation import AllocationProblem, pinv_solution, register


@register("pinv")
class PinvBackend:
    """``t = (c - b) Q^T (Q Q^T)^-1``; clipping is left to the engines."""

    bounded = False

    def solve(self, problem: AllocationProblem):
        return pinv_solution(problem), ""
