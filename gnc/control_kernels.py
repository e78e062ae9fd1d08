"""Compiled (numba) twin of the attitude controller's step.

:meth:`gnc.control.AttitudeController.moment_command` is the reference, written for
reading; this is the same arithmetic in the same order on float64 arrays (the step's
dozen 3-vector numpy operations cost some 40 us in dispatch, the arithmetic well under one).
The controller's state lives in one array (:data:`STATE`), which the reference attributes
``integral`` and ``last_error`` view. tests/gnc/test_control.py holds the two together.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Layout of the state array.
INTEGRAL, PREV_DIR, HAS_PREV, LEAD_IN, LEAD_OUT, HAS_LEAD, LAST_ERROR, FEED = (
    0, 3, 6, 7, 10, 13, 14, 17)
STATE = 20


@njit(cache=True)
def moment_command(direction, dcm, omega, mass, kp, ki, kd, dt, ff_limit, int_limit,
                   inertia_per_kg, saturated, has_saturated, tau, lead_ratio, ff_time_s, st,
                   moment):
    """One controller step into ``moment`` (body, x = 0) [N m]; ``st`` updated in place.
    Returns False (and NaN moment, state untouched) on a non-finite input."""
    for i in range(3):
        if not (np.isfinite(direction[i]) and np.isfinite(omega[i])):
            moment[:] = np.nan
            return False
    # d_body = C^T d, its pointing error (gnc.control.pointing_error).
    d0 = dcm[0, 0] * direction[0] + dcm[1, 0] * direction[1] + dcm[2, 0] * direction[2]
    d1 = dcm[0, 1] * direction[0] + dcm[1, 1] * direction[1] + dcm[2, 1] * direction[2]
    d2 = dcm[0, 2] * direction[0] + dcm[1, 2] * direction[1] + dcm[2, 2] * direction[2]
    nd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    d0, d1, d2 = d0 / nd, d1 / nd, d2 / nd
    s = math.sqrt(d2 * d2 + d1 * d1)
    if s < 1e-12:
        e0, e1, e2 = 0.0, (0.0 if d0 > 0 else math.pi), 0.0
    else:
        ang = math.atan2(s, d0)
        e0, e1, e2 = 0.0, -d2 / s * ang, d1 / s * ang
    st[LAST_ERROR], st[LAST_ERROR + 1], st[LAST_ERROR + 2] = e0, e1, e2
    wi0 = wi1 = wi2 = 0.0
    if st[HAS_PREV] > 0.0:
        p0, p1, p2 = st[PREV_DIR], st[PREV_DIR + 1], st[PREV_DIR + 2]
        q0, q1, q2 = direction[0], direction[1], direction[2]
        wi0 = (p1 * q2 - p2 * q1) / dt
        wi1 = (p2 * q0 - p0 * q2) / dt
        wi2 = (p0 * q1 - p1 * q0) / dt
        rate = math.sqrt(wi0 * wi0 + wi1 * wi1 + wi2 * wi2)
        if rate > ff_limit:
            f = ff_limit / rate
            wi0, wi1, wi2 = wi0 * f, wi1 * f, wi2 * f
    st[PREV_DIR], st[PREV_DIR + 1], st[PREV_DIR + 2] = direction[0], direction[1], direction[2]
    st[HAS_PREV] = 1.0
    err = (e0, e1, e2)
    alpha = np.empty(3)
    leading = tau > 0.0 and lead_ratio < 1.0
    smooth = dt / (ff_time_s + dt)
    for i in range(3):
        wd = dcm[0, i] * wi0 + dcm[1, i] * wi1 + dcm[2, i] * wi2
        step = err[i] * dt
        if has_saturated and saturated[i] and np.sign(err[i]) == np.sign(st[INTEGRAL + i]):
            step = 0.0
        st[INTEGRAL + i] = min(max(st[INTEGRAL + i] + step, -int_limit), int_limit)
        if leading:  # the feed-forward smoothed before the lead (started settled)
            ff = kd * wd
            if st[HAS_LEAD] == 0.0:
                st[FEED + i] = ff
            else:
                st[FEED + i] = st[FEED + i] + smooth * (ff - st[FEED + i])
            alpha[i] = kp * err[i] + ki * st[INTEGRAL + i] - kd * omega[i] + st[FEED + i]
        else:
            alpha[i] = kp * err[i] + ki * st[INTEGRAL + i] + kd * (wd - omega[i])
    # The lead (tau s + 1) / (r tau s + 1), Tustin, started settled.
    if not leading:
        st[HAS_LEAD] = 0.0
    else:
        if st[HAS_LEAD] == 0.0:
            for i in range(3):
                st[LEAD_IN + i] = alpha[i]
                st[LEAD_OUT + i] = alpha[i]
            st[HAS_LEAD] = 1.0
        a = 2.0 * tau / dt
        b = 2.0 * lead_ratio * tau / dt
        for i in range(3):
            out = ((1.0 + a) * alpha[i] + (1.0 - a) * st[LEAD_IN + i]
                   - (1.0 - b) * st[LEAD_OUT + i]) / (1.0 + b)
            st[LEAD_IN + i] = alpha[i]
            st[LEAD_OUT + i] = out
            alpha[i] = out
    i0, i1, i2 = (inertia_per_kg[0] * mass, inertia_per_kg[1] * mass,
                  inertia_per_kg[2] * mass)
    w0, w1, w2 = omega[0], omega[1], omega[2]
    h0, h1, h2 = i0 * w0, i1 * w1, i2 * w2
    moment[0] = 0.0
    moment[1] = i1 * alpha[1] + (w2 * h0 - w0 * h2)
    moment[2] = i2 * alpha[2] + (w0 * h1 - w1 * h0)
    return True
