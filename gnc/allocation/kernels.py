"""Compiled (numba) twins of the allocation front end's numerics.

:class:`gnc.allocation.Allocator` with ``compiled=False`` is the reference, written for
reading (:func:`gnc.allocation.kkt_residual`, :func:`gnc.allocation.polish`, the interior
step); these kernels do the same arithmetic on float64 arrays, in one call per step where
the solver can be called from compiled code (:func:`allocate_pinv`,
:func:`gnc.allocation.daqp_c.allocate`) and in two around a Python solver's (OSQP:
:func:`prepare`, :func:`conclude`), instead of some sixty small numpy calls, which cost
more than the QP solve itself. tests/gnc/test_allocation_kernels.py holds the two paths
together.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# prepare()'s verdicts.
INVALID, INTERIOR, BACKEND = 0, 1, 2
# What became of an answer (conclude(), the whole-allocation kernels): flown, or why not.
OK, OUT_OF_BOUNDS, NOT_OPTIMAL, NOT_FINITE, OVERFLOW, NO_ANSWER = 0, 1, 2, 3, 4, 5
MAX_ENGINES = 47  # the locked-out mask rides in pack()'s answer above bit 16
# Words of constants at the head of a whole-allocation workspace (daqp_c.allocate,
# allocate_pinv): eps, KKT tolerance, rate step, row gain W / S (3), scales S (3), a
# solver's exit flag and the KKT residual.
N_CONSTS = 11


@njit(cache=True)
def offsets(n):
    """Where each part of the front end's workspace for ``n`` engines starts: ``(lo, hi,
    y, a, lo_a, hi_a, pref_a, t, h, f, size)``. One float64 buffer, so that the kernels
    write their results instead of returning new arrays (a returned array costs a third of
    a microsecond, as much as the arithmetic)."""
    o_y = 2 * n
    o_a = o_y + 3
    o_lo_a = o_a + 3 * n
    o_hi_a = o_lo_a + n
    o_pref = o_hi_a + n
    o_t = o_pref + n
    o_h = o_t + n
    o_f = o_h + n * n
    return 0, n, o_y, o_a, o_lo_a, o_hi_a, o_pref, o_t, o_h, o_f, o_f + n


def layout(n: int) -> dict:
    """:func:`offsets` by name."""
    names = ("lo", "hi", "y", "a", "lo_a", "hi_a", "pref_a", "t", "h", "f", "size")
    return dict(zip(names, offsets(n), strict=True))


@njit(cache=True)
def prepare(q, c, lower, upper, bias, preferred, has_preferred, previous, rate_step,
            row_gain, eps, bounded, buf, active):
    """Checks, lockout, rate limit and the interior step of one allocation.

    Parameters
    ----------
    q : (3, n) effectiveness [N, N m]; c, bias : (3,) [N, N m]
    lower, upper : (n,) throttle bounds [-]
    preferred : (n,) t_pref (used when ``has_preferred``) [-]
    previous : (n,) last solution, or an empty array for none [-]
    rate_step : float
        Largest throttle change this step (0 = no rate limit) [-].
    row_gain : (3,) W / S, the scaled rows' gain [1/N, 1/(N m)]
    eps : float
        Regularisation.
    bounded : bool
        Whether the backend respects bounds (only then is the interior step tried).
    buf : float64 workspace of :func:`layout` ``(n)``, written: the rate-limited bounds
        ``lo, hi`` (n), the scaled rows ``a`` (3 x m, row-major) and ``y`` of the m active
        engines, their bounds ``lo_a, hi_a`` and preferred throttles ``pref_a``, the
        interior solution ``t`` and the QP's ``h = 2 (A^T A + eps I)``, ``f``.
    active : (n,) bool, written: engines not locked out.

    Returns
    -------
    verdict : int
        ``INVALID`` (non-finite input or lower > upper: the caller takes the reference
        path, which says so), ``INTERIOR`` (``t`` is the answer) or ``BACKEND``.
    m : int
        Number of active engines.
    """
    n = q.shape[1]
    _, o_hi, o_y, o_a, o_lo_a, o_hi_a, o_pref, o_t, o_h, o_f, _ = offsets(n)
    finite = True
    for i in range(3):
        if not (np.isfinite(c[i]) and np.isfinite(bias[i])):
            finite = False
        for j in range(n):
            if not np.isfinite(q[i, j]):
                finite = False
    m = 0
    for j in range(n):
        lo, hi = lower[j], upper[j]
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
            finite = False
        if has_preferred and not np.isfinite(preferred[j]):
            finite = False
        active[j] = hi > 0.0
        if active[j]:
            m += 1
        if rate_step > 0.0 and previous.shape[0] == n:
            lo = max(lo, min(previous[j] - rate_step, hi))
            hi = min(hi, max(previous[j] + rate_step, lo))
        buf[j] = lo
        buf[o_hi + j] = hi
    if not finite:
        return INVALID, m
    for i in range(3):
        buf[o_y + i] = (c[i] - bias[i]) * row_gain[i]
    k = 0
    for j in range(n):
        if active[j]:
            for i in range(3):
                buf[o_a + i * m + k] = q[i, j] * row_gain[i]
            buf[o_lo_a + k] = max(buf[j], 0.0)
            buf[o_hi_a + k] = buf[o_hi + j]
            buf[o_pref + k] = preferred[j] if has_preferred else 0.5 * (buf[j] + buf[o_hi + j])
            k += 1
    if bounded and eps > 0.0 and _interior(buf, m, o_a, o_y, o_lo_a, o_hi_a, o_pref, o_t,
                                           eps):
        return INTERIOR, m
    # H = 2 (A^T A + eps I), f = -2 (A^T y + eps t_pref), eps floored at 1e-12 so that H is
    # positive definite (as gnc.allocation.qp_daqp builds them).
    e = max(eps, 1e-12)
    for i in range(m):
        fi = 0.0
        for r in range(3):
            fi += buf[o_a + r * m + i] * buf[o_y + r]
        buf[o_f + i] = -2.0 * (fi + e * buf[o_pref + i])
        for j in range(m):
            hij = 0.0
            for r in range(3):
                hij += buf[o_a + r * m + i] * buf[o_a + r * m + j]
            buf[o_h + i * m + j] = 2.0 * (hij + e) if i == j else 2.0 * hij
    return BACKEND, m


@njit(cache=True)
def _interior(buf, m, o_a, o_y, o_lo_a, o_hi_a, o_pref, o_t, eps):
    """The unconstrained optimum ``t = t_pref + A^T (A A^T + eps I)^-1 (y - A t_pref)``
    into ``t``; True when it lies inside the bounds (then it is the QP's answer)."""
    t = buf[o_t:o_t + m]
    _dual(buf[o_a:o_a + 3 * m].reshape((3, m)), buf[o_y:o_y + 3], buf[o_pref:o_pref + m],
          np.zeros(m, np.int64), eps, t)
    inside = True
    for k in range(m):
        if not (buf[o_lo_a + k] <= t[k] <= buf[o_hi_a + k]):  # False for a NaN too
            inside = False
    return inside


@njit(cache=True)
def _gradient(a, y, t, preferred, eps, g):
    """Half the QP's gradient, ``A^T (A t - y) + eps (t - t_pref)``, into ``g``."""
    rows, n = a.shape
    res = np.empty(rows)
    for i in range(rows):
        v = -y[i]
        for k in range(n):
            v += a[i, k] * t[k]
        res[i] = v
    for k in range(n):
        v = eps * (t[k] - preferred[k])
        for i in range(rows):
            v += a[i, k] * res[i]
        g[k] = v


@njit(cache=True)
def kkt_residual(a, y, t, lower, upper, preferred, eps):
    """:func:`gnc.allocation.kkt_residual`, compiled."""
    rows, n = a.shape
    g = np.empty(n)
    _gradient(a, y, t, preferred, eps, g)
    worst = 0.0
    scale = 0.0
    for k in range(n):
        aty = 0.0
        for i in range(rows):
            aty += a[i, k] * y[i]
        scale = max(scale, abs(aty))
        tol = 1e-9 * (1.0 + abs(upper[k] - lower[k]))
        at_lo = t[k] <= lower[k] + tol
        at_hi = t[k] >= upper[k] - tol
        if at_lo and at_hi:
            v = 0.0
        elif at_lo:
            v = max(-g[k], 0.0)
        elif at_hi:
            v = max(g[k], 0.0)
        else:
            v = abs(g[k])
        worst = max(worst, v)
    return worst / (1.0 + scale)


@njit(cache=True)
def polish(a, y, t0, lower, upper, preferred, eps, iterations):
    """:func:`gnc.allocation.polish` (the primal active-set method), compiled."""
    rows, n = a.shape
    t = np.empty(n)
    side = np.zeros(n, np.int64)
    for k in range(n):
        t[k] = min(max(t0[k], lower[k]), upper[k])
        tol = 1e-9 * (1.0 + abs(upper[k] - lower[k]))
        if upper[k] - lower[k] <= 0 or t[k] <= lower[k] + tol:
            side[k] = -1
            t[k] = lower[k]
        elif t[k] >= upper[k] - tol:
            side[k] = 1
            t[k] = upper[k]
    reg = max(eps, 1e-12)
    if iterations < 0:
        iterations = 4 * n + 4
    sol = np.empty(n)
    rest = np.empty(rows)
    g = np.empty(n)
    for _ in range(iterations):
        nf = 0
        for k in range(n):
            if side[k] == 0:
                nf += 1
        if nf > 0:
            for i in range(rows):
                v = y[i]
                for k in range(n):
                    if side[k] != 0:
                        v -= a[i, k] * t[k]
                rest[i] = v
            _reduced(a, rest, preferred, side, nf, reg, sol)
            best = np.inf
            kb = -1
            down = False
            for k in range(n):
                if side[k] != 0:
                    continue
                d = sol[k] - t[k]
                if d < 0:
                    r = (lower[k] - t[k]) / d
                elif d > 0:
                    r = (upper[k] - t[k]) / d
                else:
                    r = np.inf
                if r < best:
                    best, kb, down = r, k, d < 0
            if best < 1.0:
                step = max(best, 0.0)
                for k in range(n):
                    if side[k] == 0:
                        t[k] = min(max(t[k] + step * (sol[k] - t[k]), lower[k]), upper[k])
                side[kb] = -1 if down else 1
                t[kb] = lower[kb] if down else upper[kb]
                continue
            for k in range(n):
                if side[k] == 0:
                    t[k] = min(max(sol[k], lower[k]), upper[k])
        _gradient(a, y, t, preferred, eps, g)
        kp = -1
        most = 0.0
        for k in range(n):
            if side[k] < 0 and upper[k] - lower[k] > 0:
                p = -g[k]
            elif side[k] > 0:
                p = g[k]
            else:
                p = 0.0
            if kp < 0 or p > most:
                kp, most = k, p
        if most <= 0.0:
            return t
        side[kp] = 0
    return t


@njit(cache=True)
def _reduced(a, rest, preferred, side, nf, reg, sol):
    """The free engines' (``side == 0``) optimum with the others held, ``min |A_F t -
    rest|^2 + reg |t - t_pref|^2``, into ``sol``, in the better-conditioned of its two
    equal forms (:func:`gnc.allocation.reduced_solve`). Three rows, so either form is at
    most a 3 x 3 system (a smaller one padded with identity rows)."""
    n = a.shape[1]
    if nf > 3:
        _dual(a, rest, preferred, side, reg, sol)
        return
    # Primal: (A_F^T A_F + reg I) t = A_F^T rest + reg t_pref, on up to three engines.
    f0 = f1 = f2 = -1
    for k in range(n):
        if side[k] == 0:
            if f0 < 0:
                f0 = k
            elif f1 < 0:
                f1 = k
            else:
                f2 = k
    m = np.eye(3)
    rhs = np.zeros(3)
    idx = (f0, f1, f2)
    for p in range(3):
        kp = idx[p]
        if kp < 0:
            continue
        rhs[p] = reg * preferred[kp] + a[0, kp] * rest[0] + a[1, kp] * rest[1] + \
            a[2, kp] * rest[2]
        for r in range(3):
            kr = idx[r]
            if kr < 0:
                continue
            m[p, r] = a[0, kp] * a[0, kr] + a[1, kp] * a[1, kr] + a[2, kp] * a[2, kr] + \
                (reg if p == r else 0.0)
    z = _solve3(m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2], rhs[0], rhs[1],
                rhs[2])
    for p in range(3):
        if idx[p] >= 0:
            sol[idx[p]] = z[p]


@njit(cache=True)
def _dual(a, rest, preferred, side, reg, sol):
    """``sol_F = t_pref + A_F^T (A_F A_F^T + reg I)^-1 (rest - A_F t_pref)`` on the engines
    with ``side == 0`` (the others' ``sol`` untouched): a 3 x 3 symmetric positive
    definite system whatever the number of engines."""
    n = a.shape[1]
    r0, r1, r2 = rest[0], rest[1], rest[2]
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for k in range(n):
        if side[k] == 0:
            a0, a1, a2, p = a[0, k], a[1, k], a[2, k], preferred[k]
            r0 -= a0 * p
            r1 -= a1 * p
            r2 -= a2 * p
            m00 += a0 * a0
            m01 += a0 * a1
            m02 += a0 * a2
            m11 += a1 * a1
            m12 += a1 * a2
            m22 += a2 * a2
    z0, z1, z2 = _solve3(m00 + reg, m01, m02, m11 + reg, m12, m22 + reg, r0, r1, r2)
    for k in range(n):
        if side[k] == 0:
            sol[k] = preferred[k] + a[0, k] * z0 + a[1, k] * z1 + a[2, k] * z2


@njit(cache=True)
def _solve3(m00, m01, m02, m11, m12, m22, r0, r1, r2):
    """The symmetric positive definite 3 x 3 system ``M x = r`` by Cholesky, on scalars
    (a LAPACK call through numba costs a microsecond of overhead on a 3 x 3)."""
    l00 = np.sqrt(m00)
    l10 = m01 / l00
    l20 = m02 / l00
    l11 = np.sqrt(m11 - l10 * l10)
    l21 = (m12 - l20 * l10) / l11
    l22 = np.sqrt(m22 - l20 * l20 - l21 * l21)
    z0 = r0 / l00
    z1 = (r1 - l10 * z0) / l11
    z2 = (r2 - l20 * z0 - l21 * z1) / l22
    x2 = z2 / l22
    x1 = (z1 - l21 * x2) / l11
    x0 = (z0 - l10 * x1 - l20 * x2) / l00
    return x0, x1, x2


@njit(cache=True)
def certify(a, y, t, lower, upper, preferred, eps, exact, kkt_tol, iterations):
    """The front end's check of a backend's answer (``Allocator._certify``), compiled.

    Returns ``(code, t, residual)``: code 0 optimal (``t`` the answer to fly), 1 out of
    bounds (an exact backend's answer outside the box by more than 1e-6), 2 not optimal
    after the polish (``t`` the clipped raw answer, ``residual`` its KKT residual).
    """
    m = t.shape[0]
    if exact:
        for k in range(m):
            if t[k] < lower[k] - 1e-6 or t[k] > upper[k] + 1e-6:
                return 1, t, 0.0
    tc = np.minimum(np.maximum(t, lower), upper)
    tp = polish(a, y, tc, lower, upper, preferred, eps, iterations)
    r = kkt_residual(a, y, tp, lower, upper, preferred, eps)
    if r <= kkt_tol:
        return 0, tp, r
    return 2, tc, r


@njit(cache=True)
def finish(q, bias, c, t_active, active, lower, upper, clip, scales, throttle, achieved):
    """Throttles of every engine into ``throttle``, what they achieve into ``achieved``.

    ``clip``: an unbounded backend's throttles are flown clipped by the engines, so the
    achieved force and moments are those of the clipped throttles. Returns
    ``(unmet_bits, finite)``: bit i set when axis i misses its command by more than 1e-3
    of its scale; ``finite`` False when the unclipped ``Q t + b`` overflows (absurd
    commands into pinv), which is refused.
    """
    n = q.shape[1]
    k = 0
    for j in range(n):
        if active[j]:
            throttle[j] = t_active[k]
            k += 1
        else:
            throttle[j] = 0.0
    bits = 0
    finite = True
    for i in range(3):
        v = bias[i]
        raw = bias[i]
        for j in range(n):
            t = throttle[j]
            raw += q[i, j] * t
            if clip:
                top = max(upper[j], 0.0)
                bottom = max(lower[j], 0.0) if upper[j] > 0 else 0.0
                t = min(max(t, bottom), top)
            v += q[i, j] * t
        achieved[i] = v
        if not np.isfinite(raw):
            finite = False
        if abs(v - c[i]) / scales[i] > 1e-3:
            bits |= 1 << i
    return bits, finite


@njit(cache=True)
def conclude(q, bias, c, x, buf, active, m, eps, exact, kkt_tol, bounded, check, scales,
             throttle, achieved):
    """:func:`certify` (when ``check``: a bounded backend's answer) then :func:`finish` on
    the workspace of :func:`prepare`, writing ``throttle`` (n) and ``achieved`` (3).

    Returns ``(code, unmet_bits, residual)``: ``OK``, ``NOT_FINITE`` (``x``),
    ``OUT_OF_BOUNDS`` or ``NOT_OPTIMAL`` (:func:`certify`, ``residual`` the KKT residual),
    or ``OVERFLOW`` (``Q t + b`` not finite).
    """
    n = q.shape[1]
    _, _, o_y, o_a, o_lo_a, o_hi_a, o_pref, _, _, _, _ = offsets(n)
    a = buf[o_a:o_a + 3 * m].reshape((3, m))
    y = buf[o_y:o_y + 3]
    lo_a = buf[o_lo_a:o_lo_a + m]
    hi_a = buf[o_hi_a:o_hi_a + m]
    for k in range(m):
        if not np.isfinite(x[k]):
            return NOT_FINITE, 0, 0.0
    t = x
    r = 0.0
    if check:
        code, t, r = certify(a, y, x, lo_a, hi_a, buf[o_pref:o_pref + m], eps, exact,
                             kkt_tol, -1)
        if code != 0:
            return OUT_OF_BOUNDS if code == 1 else NOT_OPTIMAL, 0, r
    bits, finite = finish(q, bias, c, t, active, buf[:n], buf[n:2 * n], not bounded, scales,
                          throttle, achieved)
    return (OK if finite else OVERFLOW), bits, r


@njit(cache=True)
def locked_mask(active):
    """Bit j set for engine j locked out (``active[j]`` False)."""
    mask = 0
    for j in range(active.shape[0]):
        if not active[j]:
            mask |= 1 << j
    return mask


@njit(cache=True)
def pack(verdict, m, code, bits, locked):
    """``verdict | bits << 2 | code << 5 | m << 8 | locked << 16``: a whole-allocation
    kernel's answer in one integer (a tuple costs a third of a microsecond to box);
    ``locked`` from :func:`locked_mask`, for at most :data:`MAX_ENGINES` engines."""
    return verdict | bits << 2 | code << 5 | m << 8 | locked << 16


def unpack(word: int) -> tuple:
    """:func:`pack`'s ``(verdict, m, code, unmet_bits, locked_mask)``."""
    return word & 3, word >> 8 & 255, word >> 5 & 7, word >> 2 & 7, word >> 16


PINV_CACHE = 2  # words before the cached pseudo-inverse: (m of the cache, valid)
PINV_MIN_SINGULAR = 0.02  # gnc.allocation.PINV_MIN_SINGULAR (a test holds them equal)


def pinv_cache_words(n: int) -> int:
    """Scratch words :func:`allocate_pinv` needs for n engines."""
    return PINV_CACHE + 6 * n


@njit(cache=True)
def allocate_pinv(q, c, lower, upper, bias, preferred, previous, work, throttle, achieved):
    """The paper's allocation (Eq. 11, guarded: :func:`gnc.allocation.guarded_pinv`) in one
    compiled call, on the workspace of :func:`gnc.allocation.daqp_c.allocate` (its scratch
    holds the pseudo-inverse, kept until the scaled effectiveness changes). Returns the
    same packed answer (:func:`pack`)."""
    n = q.shape[1]
    size = offsets(n)[10]
    buf = work[N_CONSTS:N_CONSTS + size]
    cache = work[N_CONSTS + size:]
    active = np.empty(n, np.bool_)
    verdict, m = prepare(q, c, lower, upper, bias, lower, False, previous, work[2],
                         work[3:6], work[0], False, buf, active)
    locked = locked_mask(active)
    if verdict == INVALID:
        return pack(verdict, m, OK, 0, locked)
    scales = work[6:9]
    # Q / S of the active engines against the cached one (pinv's own scaling: the rows
    # without the weights, as gnc.allocation.pinv computes it).
    o_q = PINV_CACHE
    o_p = o_q + 3 * m
    same = cache[0] == m and cache[1] > 0.0
    for i in range(3):
        k = 0
        for j in range(n):
            if active[j]:
                v = q[i, j] / scales[i]
                if cache[o_q + i * m + k] != v:
                    same = False
                    cache[o_q + i * m + k] = v
                k += 1
    if not same:
        qs = cache[o_q:o_q + 3 * m].reshape((3, m)).copy()
        u, sv, vt = np.linalg.svd(qs, full_matrices=False)
        cut = max(1e-6 * (sv[0] if sv.shape[0] > 0 else 0.0), PINV_MIN_SINGULAR)
        for r in range(m):
            for i in range(3):
                v = 0.0
                for k in range(sv.shape[0]):
                    if sv[k] > cut:
                        v += vt[k, r] / sv[k] * u[i, k]
                cache[o_p + r * 3 + i] = v
        cache[0] = m
        cache[1] = 1.0
    x = np.empty(m)
    for r in range(m):
        v = 0.0
        for i in range(3):
            v += cache[o_p + r * 3 + i] * ((c[i] - bias[i]) / scales[i])
        x[r] = v
    bits, finite = finish(q, bias, c, x, active, buf[:n], buf[n:2 * n], True, work[6:9],
                          throttle, achieved)
    return pack(verdict, m, OK if finite else OVERFLOW, bits, locked)

