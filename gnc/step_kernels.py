"""Compiled (numba) twin of the flight-software step's last lines: the throttles sent, the
throttles flown (clipped to the engines' range) and the propellant flow they burn.

:meth:`gnc.flight_software.FlightSoftware.step` is the reference; on its common path (no
maneuver, no engine stuck or pinned, no slew ramp) three numpy calls and a sum cost about
3 us a step, this one call under 1 us. Same arithmetic in the same order, numpy's NaN and
signed-zero rules included, and the flow summed in numpy's own (pairwise) order, so the
two are the same to the bit (tests/gnc/test_step_kernels.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def pairwise_sum(a) -> float:
    """``numpy.sum`` of a contiguous float64 vector, in numpy's pairwise order (blocks of
    eight partial sums up to 128 elements; longer vectors are not needed here)."""
    n = a.size
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


@njit(cache=True)
def flown_throttles(lit, solution, lower, upper, flow, throttle, flown, product) -> float:
    """Fill ``throttle`` (``numpy.where(lit, solution, 0.0)``) and ``flown``
    (``numpy.minimum(numpy.maximum(throttle, lower), upper)``) and return
    ``(flown * flow).sum()`` [kg/s at g0-normalised flow units, as the caller's]."""
    for i in range(lit.size):
        t = solution[i] if lit[i] else 0.0
        throttle[i] = t
        lo = lower[i]
        # numpy's maximum / minimum: the first argument when it is NaN or beats the
        # second, else the second (a tie of signed zeros gives the second's sign).
        v = t if (t > lo or t != t) else lo
        hi = upper[i]
        v = v if (v < hi or v != v) else hi
        flown[i] = v
        product[i] = v * flow[i]
    return pairwise_sum(product)


def tail(lit, solution, lower, upper, flow):
    """``(throttle, flown, (flown * flow).sum())`` of :func:`flown_throttles`, new arrays."""
    n = lit.size
    throttle, flown, product = np.empty(n), np.empty(n), np.empty(n)
    total = flown_throttles(lit, solution, lower, upper, flow, throttle, flown, product)
    return throttle, flown, total
