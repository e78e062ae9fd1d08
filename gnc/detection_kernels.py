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
    d0 = 0.0
    d1 = 0.0
    for j in range(n):
        w = (slow[j] - thr[j]) * eff[j]
        d0 += cols[1, j] * w
        d1 += cols[2, j] * w
    d0 /= sig_m[0]
    d1 /= sig_m[1]
    size = math.hypot(d0, d1)
    if size > 1e-12:
        v0 = d0 / size
        v1 = d1 / size
        along = min(max(v0 * x0 + v1 * x1, -size), size)
        x0 = x0 - along * v0
        x1 = x1 - along * v1
    best = 0.0
    for j in range(n):
        c0 = cols[1, j] / sig_m[0]
        c1 = cols[2, j] / sig_m[1]
        nrm = math.sqrt(c0 * c0 + c1 * c1)
        proj = (c0 / nrm) * x0 + (c1 / nrm) * x1
        m_loss = max(frac * thr[j] * eff[j] * nrm, 1e-9)
        m_stuck = max(frac * max(tmax[j] - thr[j], frac) * nrm, 1e-9)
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
