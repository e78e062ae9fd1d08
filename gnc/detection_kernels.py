"""Compiled (numba) twins of the residual detector's per-sample arithmetic.

:func:`gnc.detection.widen_sigmas` and :func:`gnc.detection.cusum_update` are the reference,
written for reading; these do the same arithmetic on float64 arrays without numpy's per-call
overhead (the detector runs on every IMU sample, and its handful of small array operations
cost more in dispatch than in arithmetic). tests/gnc/test_detection_kernels.py holds the two
together on random inputs and over a whole flight.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _widen(cols, thr, cov, sig_f, sig_m, jump):
    n = cols.shape[1]
    out = np.empty(2)
    for a in range(2):
        out[a] = math.hypot(sig_m[a], jump[a])
    if cov.shape[0] == 0:
        return sig_f, out
    # pred_i = x_i cov x_i^T with x_i = [cols[i] * thr, e_i] (d z_hat / d theta).
    m = n + 3
    x = np.zeros(m)
    pred = np.empty(3)
    for i in range(3):
        for j in range(n):
            x[j] = cols[i, j] * thr[j]
        for j in range(3):
            x[n + j] = 1.0 if j == i else 0.0
        acc = 0.0
        for j in range(m):
            row = 0.0
            for k in range(m):
                row += cov[j, k] * x[k]
            acc += x[j] * row
        pred[i] = acc
    sig_f = math.hypot(sig_f, 3.0 * math.sqrt(max(pred[0], 0.0)))
    for a in range(2):
        out[a] = math.hypot(out[a], 3.0 * math.sqrt(max(pred[1 + a], 0.0)))
    return sig_f, out


def widen_sigmas(cols, thr, cov, sig_f: float, sig_m, jump):
    """Compiled :func:`gnc.detection.widen_sigmas` (same arguments, same result)."""
    return _widen(cols, np.ascontiguousarray(thr, dtype=np.float64), cov, float(sig_f),
                  np.asarray(sig_m, dtype=np.float64), np.asarray(jump, dtype=np.float64))


@njit(cache=True)
def _cusum(cols, thr, eff, slow, r, sig_m, frac, tmax, g, start, count):
    n = cols.shape[1]
    x0 = r[1] / sig_m[0]
    x1 = r[2] / sig_m[1]
    # Each engine's part of the lag nuisance, whitened (the reference's ``each``).
    n0 = np.empty(n)
    n1 = np.empty(n)
    for j in range(n):
        w = (slow[j] - thr[j]) * eff[j]
        n0[j] = cols[1, j] * w / sig_m[0]
        n1[j] = cols[2, j] * w / sig_m[1]
    d0 = n0.sum()
    d1 = n1.sum()
    size = math.hypot(d0, d1)
    if np.abs(n0).sum() + np.abs(n1).sum() > 1e-12:  # the zonotope's box (the reference)
        v0, v1 = (d0 / size, d1 / size) if size > 1e-12 else (1.0, 0.0)
        for axis in range(2):
            e0, e1 = (v0, v1) if axis == 0 else (-v1, v0)
            reach = np.abs(e0 * n0 + e1 * n1).sum()
            along = min(max(e0 * x0 + e1 * x1, -reach), reach)
            x0 = x0 - along * e0
            x1 = x1 - along * e1
    best = 0.0
    for j in range(n):
        c0 = cols[1, j] / sig_m[0]
        c1 = cols[2, j] / sig_m[1]
        nrm = math.sqrt(c0 * c0 + c1 * c1)
        proj = (c0 / nrm) * x0 + (c1 / nrm) * x1
        m_loss = max(frac * thr[j] * eff[j] * nrm, 1e-9)
        m_stuck = max(max(tmax[j] - thr[j], frac) * nrm, 1e-9)
        for side in range(2):
            x = -proj if side == 0 else proj
            m = m_loss if side == 0 else m_stuck
            new = max(0.0, g[side, j] + m * (x - 0.5 * m))
            if g[side, j] == 0.0 and new > 0.0:
                start[side, j] = count
            g[side, j] = new
            if new > best:  # every statistic is >= 0: the largest of them
                best = new
    return best


def cusum_update(cols, thr, eff, slow, r, sig_m, frac: float, tmax, g, start,
                 count: int) -> float:
    """Compiled :func:`gnc.detection.cusum_update` (same arguments, same effect)."""
    return float(_cusum(cols, np.asarray(thr, dtype=np.float64),
                        np.asarray(eff, dtype=np.float64), slow, r, sig_m, float(frac),
                        tmax, g, start, int(count)))


@njit(cache=True)
def _residual(cols, thr, accel, omega, omega_dot, mass, inertia_per_kg, rho, scales, eff,
              bias, hist, ahead0, ahead1, n_ahead, accel_sigma, wdot_sigma, model_sigma_force,
              model_sigma_moment, out):
    n = cols.shape[1]
    # Force and moment about the CoM from the IMU (sysid.regressors.force_moment).
    wd1, wd2 = omega_dot[1], omega_dot[2]  # only F_x, M_y, M_z are used
    w0, w1, w2 = omega[0], omega[1], omega[2]
    r0, r1, r2 = rho[0], rho[1], rho[2]
    c1, c2 = w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # w x rho (y, z)
    ax = accel[0] - (wd1 * r2 - wd2 * r1) - (w1 * c2 - w2 * c1)
    i0, i1, i2 = inertia_per_kg[0] * mass, inertia_per_kg[1] * mass, inertia_per_kg[2] * mass
    h0, h1, h2 = i0 * w0, i1 * w1, i2 * w2
    my = i1 * wd1 + (w2 * h0 - w0 * h2)
    mz = i2 * wd2 + (w0 * h1 - w1 * h0)
    z = (mass * ax / scales[0], my / scales[1], mz / scales[2])
    k = int(hist[3, 0])  # the last three predicted moments, oldest first; their count
    if k == 3:
        for a in range(2):
            hist[0, a], hist[1, a] = hist[1, a], hist[2, a]
        k = 2
    hist[3, 0] = k + 1
    for i in range(3):
        zh = bias[i]
        for j in range(n):
            zh += cols[i, j] * thr[j] * eff[j]
        out[i] = z[i] - zh
        if i > 0:
            hist[k, i - 1] = zh
    count = int(hist[3, 0])
    for a in range(2):
        prev = hist[0, a]
        total = 0.0
        for k in range(1, count):
            total += abs(hist[k, a] - prev)
            prev = hist[k, a]
        for m in range(n_ahead):
            t = ahead0 if m == 0 else ahead1
            p = bias[a + 1]
            for j in range(n):
                p += cols[a + 1, j] * t[j] * eff[j]
            total += abs(p - prev)
            prev = p
        out[3 + a] = total
    out[5] = math.hypot(mass * accel_sigma / scales[0], model_sigma_force)
    for a in range(2):
        s = math.hypot(inertia_per_kg[a + 1] * mass * wdot_sigma / scales[a + 1],
                       model_sigma_moment)
        out[6 + a] = max(s, 1e-9)


# Where :func:`sample_kernel` stopped (what the detector does next).
FILTERED, NOT_ARMED, WIDENED, TESTED = 0, 1, 2, 3


@njit(cache=True)
def sample_kernel(thr_in, lag_on, lag, filt, stop, cols, accel, omega, omega_dot, mass,
                  inertia_per_kg, rho, scales, eff, bias, hist, ahead0, ahead1, n_ahead,
                  consts, baseline_on, baseline, armed, cov, alarm, tmax, g, start, count,
                  thr, r, out):
    """One sample of :meth:`gnc.detection.ResidualDetector.on_sample` from its engine
    model to its CUSUM update in one compiled call (the reference is that method's plain
    path; the delayed commands, the isolation and the alarm stay in Python). Returns
    where it stopped: ``FILTERED`` (suspended: the engine model and slow commands only),
    ``NOT_ARMED`` (in a hold-off), ``WIDENED`` (an alarm collecting samples) or
    ``TESTED``; fills ``thr`` (the modelled throttles), ``r`` (the residual, its
    slowly varying moment offset removed) and ``out`` = [sig_f, sig_m (2), statistic,
    the commanded-moment jump the stencil sees (2)].

    ``lag`` (2, n): the lag model's per-sample decay and gain; ``filt`` (3, n): the
    lagged and slow commands and their started flags (row 2); ``accel``, ``omega``,
    ``omega_dot``: the aligned sample's; ``ahead0``, ``ahead1``: the throttles of the
    ``n_ahead`` (0-2) intervals after it (``thr_in`` where missing); ``consts`` =
    [accel_sigma, wdot_sigma, model_sigma_force, model_sigma_moment, slow gain, baseline
    gain, min_thrust_change].
    """
    n = thr_in.shape[0]
    # The engine lag model (lag = [decay, gain]) and the slow commands (filt = [lagged,
    # slow, started flags in filt[2, 0:2]]), as the reference's first lines.
    if lag_on:
        if filt[2, 0] == 0.0:
            filt[0, :] = thr_in
            filt[2, 0] = 1.0
        for i in range(n):
            x0, t = filt[0, i], thr_in[i]
            filt[0, i] = t + (x0 - t) * lag[0, i]
            thr[i] = t + (x0 - t) * lag[1, i]
    else:
        thr[:] = thr_in
    if filt[2, 1] == 0.0:
        filt[1, :] = thr
        filt[2, 1] = 1.0
    a = consts[4]
    if a > 0.0:
        for i in range(n):
            filt[1, i] = filt[1, i] + a * (thr[i] - filt[1, i])
    else:
        filt[1, :] = thr
    if stop:
        return FILTERED
    res = np.empty(8)
    _residual(cols, thr, accel, omega, omega_dot, mass, inertia_per_kg, rho, scales, eff,
              bias, hist, ahead0, ahead1, n_ahead, consts[0], consts[1], consts[2],
              consts[3], res)
    for i in range(3):
        r[i] = res[i]
    if baseline_on:
        for k in range(2):
            r[1 + k] -= baseline[k]
        for k in range(2):
            baseline[k] += consts[5] * r[1 + k]
    if not armed:
        g[:, :] = 0.0
        start[:, :] = count
        return NOT_ARMED
    sig_f, sig_m = _widen(cols, thr, cov, res[5], res[6:8], res[3:5])
    out[0], out[1], out[2] = sig_f, sig_m[0], sig_m[1]
    out[4], out[5] = res[3], res[4]
    if alarm:
        return WIDENED
    out[3] = _cusum(cols, thr, eff, filt[1], r, sig_m, consts[6], tmax, g, start, count)
    return TESTED


# Bits of :func:`sample_packed`'s ``flags``.
LAG_ON, STOP, BASELINE_ON, ARMED, ALARM = 1, 2, 4, 8, 16


def packed_sizes(n: int) -> tuple[int, int]:
    """Lengths of :func:`sample_packed`'s constants and state arrays for n engines (the
    ends of :func:`_offsets`' layouts)."""
    c, s = _offsets(n)
    return c[-1], s[-1]


def packed_views(params: np.ndarray, state: np.ndarray, n: int) -> dict:
    """The detector's arrays as views of the packed constants and state, by name (the
    order :func:`sample_packed` reads them in)."""
    c, s = _offsets(n)
    return dict(
        cols=params[c[0]:c[1]].reshape(3, n), inertia_per_kg=params[c[1]:c[2]],
        rho=params[c[2]:c[3]], scales=params[c[3]:c[4]], consts=params[c[4]:c[5]],
        tmax=params[c[5]:c[6]], filt=state[s[0]:s[1]].reshape(3, n),
        hist=state[s[1]:s[2]].reshape(4, 2), baseline=state[s[2]:s[3]],
        g=state[s[3]:s[4]].reshape(2, n), out=state[s[4]:s[5]])


@njit(cache=True)
def _offsets(n):
    c = (0, 3 * n, 3 * n + 3, 3 * n + 6, 3 * n + 9, 3 * n + 16, 4 * n + 16)
    s = (0, 3 * n, 3 * n + 8, 3 * n + 10, 5 * n + 10, 5 * n + 18)
    return c, s


@njit(cache=True)
def sample_packed(thr_in, flags, lag, params, state, accel, omega, omega_dot, mass, eff, bias,
                  ahead0, ahead1, n_ahead, cov, start, count, thr, r):
    """:func:`sample_kernel` with its constants in one array (``params``: cols, inertia
    per kg, rho, scales, consts, tmax), its float state in another (``state``: filt, hist,
    baseline, g, out) and its switches in the bits of ``flags``: numba's dispatch costs
    some 60 ns an array and 40 ns a flag, and this runs at the IMU rate. The detector's
    named arrays are views of the two (:func:`packed_views`)."""
    n = thr_in.shape[0]
    c, s = _offsets(n)
    return sample_kernel(
        thr_in, flags & LAG_ON != 0, lag, state[s[0]:s[1]].reshape((3, n)),
        flags & STOP != 0, params[c[0]:c[1]].reshape((3, n)), accel, omega, omega_dot, mass,
        params[c[1]:c[2]], params[c[2]:c[3]], params[c[3]:c[4]], eff, bias,
        state[s[1]:s[2]].reshape((4, 2)), ahead0, ahead1, n_ahead, params[c[4]:c[5]],
        flags & BASELINE_ON != 0, state[s[2]:s[3]], flags & ARMED != 0, cov,
        flags & ALARM != 0, params[c[5]:c[6]], state[s[3]:s[4]].reshape((2, n)), start, count,
        thr, r, state[s[4]:s[5]])
