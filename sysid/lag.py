"""Engine lag and dead time identified with the plant: variable projection over SLSFD.

The plant model is linear in the efficiencies and biases for a fixed engine response, and
the response (a dead time, then a first-order lag) enters only through the regressors. So
the lag is found by a 1-D search that solves the linear SLSFD problem inside (variable
projection): the lag minimising the frequency-domain residual, with the efficiencies and
biases of that solve. Its standard error comes from the curvature of the residual sum of
squares there (``var = 2 sigma^2 / SSE''``, the profile of a Gaussian least squares).

A dead time is searched with it when ``delay_range_s`` is open: a lag alone cannot stand
for it at the maneuver's frequencies (up to 12 Hz a 20 ms dead time is 86 deg of phase and
no loss of gain, where the lag that matches the phase halves the gain, and the fit then
reads every efficiency 25-45 % high). The search is a grid over (lag, dead time), then
Nelder-Mead; the dead time is kept only if the data tell it from none (a likelihood
ratio against chi-square(1) at 95 %), so an engine without one keeps the lag-only model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from scipy.optimize import minimize

from sysid.regressors import stencil_matched
from sysid.slsfd import SLSFD, NoEstimate, SlsfdResult

__all__ = ["LagFit", "dead_time", "engine_response", "fit_with_lag", "lag_filter",
           "lag_filter_each", "per_engine_lags", "window_regressors"]

LR_95 = 3.841  # chi-square(1) 95 % point


def _lr(rise: float, sigma2: float) -> float:
    """The likelihood-ratio statistic ``rise / sigma2`` of an SSE rise over the residual
    variance; with a perfect fit (``sigma2`` 0: noise-free data the model holds exactly,
    a perfect IMU in the vertical descent) its limit, infinite for any rise and 0 for none,
    instead of a ZeroDivisionError that ended the flight."""
    if sigma2 > 0.0:
        return rise / sigma2
    return math.inf if rise > 0.0 else 0.0


def lag_filter(u, tau_s: float, dt_s: float) -> np.ndarray:
    """Interval means of a first-order lag's response to the held inputs ``u`` (N, n),
    starting settled on ``u[0]`` (exact for a zero-order hold)."""
    u = np.asarray(u, float)
    if tau_s <= 0.0 or len(u) == 0:
        return u.copy()
    decay = math.exp(-dt_s / tau_s)
    gain = tau_s / dt_s * (1.0 - decay)
    # x_{k+1} = decay x_k + (1 - decay) u_k from x_0 = u_0; the interval mean is
    # u_k + (x_k - u_k) gain.
    flat = u.reshape(len(u), -1)
    x = np.empty_like(flat)
    _lag_states(flat, decay, x)
    return u + (x.reshape(u.shape) - u) * gain


@njit(cache=True)
def _lag_states(u, decay, x):
    """The states ``x_k`` of ``x_{k+1} = (1 - decay) u_k + decay x_k`` from ``x_0 = u_0``,
    each column of ``u`` (N, m). scipy.signal.lfilter's recursion in its order of
    operations (the same numbers to the bit, tests/sysid/test_slsfd_fidelity.py), without
    importing scipy.signal, which cost half a second of every process that fitted a lag."""
    b = 1.0 - decay
    for j in range(u.shape[1]):
        z = decay * u[0, j]
        x[0, j] = u[0, j]
        for k in range(u.shape[0] - 1):
            y = b * u[k, j] + z
            z = decay * y
            x[k + 1, j] = y


def lag_filter_each(u, taus_s, dt_s: float) -> np.ndarray:
    """:func:`lag_filter` with each column of ``u`` (N, n) through its own lag
    ``taus_s`` (n,)."""
    u = np.asarray(u, float)
    taus = np.broadcast_to(np.asarray(taus_s, float), u.shape[1:])
    out = np.empty_like(u)
    for i, tau in enumerate(taus):
        out[:, i] = lag_filter(u[:, i], float(tau), dt_s)
    return out


def dead_time(u, delay_s: float, dt_s: float) -> np.ndarray:
    """Interval means of the held inputs ``u`` (N, n) delayed by ``delay_s`` (the inputs
    before the first held at ``u[0]``); exact for a zero-order hold, a fraction of an
    interval included."""
    u = np.asarray(u, float)
    if delay_s <= 0.0:
        return u.copy()
    shift = delay_s / dt_s
    m = int(math.floor(shift + 1e-9))
    f = max(shift - m, 0.0)
    idx = np.arange(len(u)) - m
    a = u[np.maximum(idx, 0)]
    if f < 1e-9:
        return a
    return (1.0 - f) * a + f * u[np.maximum(idx - 1, 0)]


def engine_response(u, tau_s, dt_s: float, delay_s: float = 0.0) -> np.ndarray:
    """Interval means of the engines' response to the held commands ``u`` (N, n): the
    dead time ``delay_s``, then the first-order lag ``tau_s`` (a number, or one per
    engine), in the order of ``sim.engines``, starting settled on ``u[0]``."""
    delayed = dead_time(u, delay_s, dt_s)
    if np.ndim(tau_s):
        return lag_filter_each(delayed, tau_s, dt_s)
    return lag_filter(delayed, float(tau_s), dt_s)


@dataclass(frozen=True)
class LagFit:
    """An SLSFD estimate with the engine lag (and dead time) identified alongside.

    Attributes
    ----------
    result : SlsfdResult
        Efficiencies, biases and their covariance at the identified lag and dead time.
    lag_s : float
        Identified lag [s].
    lag_std_err_s : float
        Its standard error [s] (NaN when it cannot be told).
    status : str
        ``"estimated"``, ``"at bound"`` (the best lag is an end of the range: the data say
        the lag is there or beyond), or ``"not identifiable"`` (the residual is flat in the
        lag: the lag is reported as the range's lower end and not used).
    delay_s : float
        Identified dead time [s] (the range's lower end when it is not searched or the
        data do not tell it from that).
    delay_std_err_s : float
        Its standard error [s] (NaN when not estimated).
    delay_status : str
        ``"not searched"`` (a closed range), ``"estimated"``, ``"at bound"`` or ``"not
        identifiable"`` (no better than the lower end: the lag-only fit is kept).
    lags_s : tuple of float, optional
        Each engine's own lag [s] when :func:`per_engine_lags` found the data tell them
        apart (``None``: every engine has ``lag_s``).
    """

    result: SlsfdResult
    lag_s: float
    lag_std_err_s: float
    status: str
    delay_s: float = 0.0
    delay_std_err_s: float = math.nan
    delay_status: str = "not searched"
    lags_s: tuple | None = None


# Shortest time constant of the transient regressors (two IMU samples at 100 Hz): below
# it the decay is over within a sample, and after differencing its column is a constant
# the frequency-domain fit cannot see.
TRANSIENT_MIN_S = 0.02


def _regressors(regressor, u, broadcasts: bool | None = None) -> np.ndarray:
    """``regressor`` over every row of ``u`` (N, n) -> (N, n_out, n_par): one broadcast
    call when the callable broadcasts (``broadcasts``: known, or None to check it on two
    rows against per-row calls, :func:`_check_broadcast`), else row by row."""
    if broadcasts is None:
        broadcasts, batch = _check_broadcast(regressor, u)
        if broadcasts:
            return batch
    elif broadcasts:
        return np.asarray(regressor(u[:, None, :]), float)
    return np.array([np.asarray(regressor(uk), float) for uk in u])


def _check_broadcast(regressor, u) -> tuple[bool, np.ndarray | None]:
    """Whether ``regressor`` broadcasts over rows of ``u`` (its batch call gives what
    per-row calls give on the first two), and that batch."""
    first = [np.asarray(regressor(uk), float) for uk in u[:2]]
    try:
        batch = np.asarray(regressor(u[:, None, :]), float)
    except (ValueError, TypeError, IndexError):
        return False, None
    ok = bool(first) and batch.shape == (len(u),) + first[0].shape and \
        all(np.array_equal(batch[k], first[k]) for k in range(len(first)))
    return ok, batch


def window_regressors(regressor, response, pre: int, count: int, rows=(),
                      broadcasts: bool | None = None) -> np.ndarray:
    """The window's regressors (count, n_out, n_par) from ``regressor`` over the engines'
    response (N, n): ``pre`` intervals before the window, the window and any after it; the
    outputs ``rows`` through the rate stencil (:func:`sysid.regressors.stencil_matched`,
    which reaches two intervals either side). ``broadcasts``: whether ``regressor``
    takes every row in one call, if known (None: checked)."""
    if not rows:
        return _regressors(regressor, response[pre:pre + count], broadcasts)
    lo = max(pre - 2, 0)
    xs = _regressors(regressor, response[lo:pre + count + 2], broadcasts)
    return stencil_matched(xs, pre - lo, count, rows)


def _with_transient(xs, tau, dt):
    """``xs`` (N, n_out, n_par) with one transient column per output appended. A failure
    just before the window leaves the failed engine's thrust decaying through the lag into
    it: exp(-t / tau) along some output direction, the same shape whatever the onset (the
    exponential forgets it). One column per output with that shape carries it, so it does
    not bias the efficiencies."""
    n_out = xs.shape[1]
    shape = np.exp(-np.arange(len(xs)) * dt / max(tau, TRANSIENT_MIN_S))
    return np.concatenate([xs, shape[:, None, None] * np.eye(n_out)[None]], axis=2)


def _fit(freqs, dt, xs, z, fixed, covariance):
    """SLSFD on the stacked regressors ``xs``: ``(result, residual sum of squares, dof)``."""
    est = SLSFD(freqs, dt, covariance=covariance)
    est.update(xs[0], z[0])
    est.update_batch(xs[1:], z[1:])
    res = est.solve(fixed=fixed)
    a, _ = est.stacked()
    dof = a.shape[0] - (a.shape[1] - len(fixed or {}))
    return res, res.residual_variance * dof, dof


def _first(res, n_par):
    """``res`` without the parameters after the first ``n_par`` (the transient's)."""
    return replace(res, theta=res.theta[:n_par], cov=res.cov[:n_par, :n_par],
                   std_err=res.std_err[:n_par])


def _solve(freqs, dt, u, z, regressor, tau, pre=0, fixed=None, transient=False,
           covariance="sandwich", delay=0.0, rows=()):
    xs = window_regressors(regressor, engine_response(u, tau, dt, delay), pre, len(z),
                           rows)
    n_par = xs.shape[2]
    if transient:
        xs = _with_transient(xs, tau, dt)
    res, sse, dof = _fit(freqs, dt, xs, z, fixed, covariance)
    return (_first(res, n_par) if transient else res), sse, dof


class _SearchResidual:
    """The search's objective: the frequency-domain residual sum of squares of the SLSFD
    solve at a (lag, dead time), the same number as ``_solve(...)[1]``, computed without
    the estimator's covariance and time-domain bookkeeping (the search calls it some 150
    times; the winner is solved in full). The measurements' transform and the phasors
    are computed once."""

    def __init__(self, freqs_hz, dt_s, u, z, regressor, pre, fixed, transient, rows=()):
        self.args = (freqs_hz, dt_s, u, z, regressor, pre, fixed, transient)
        self.dt, self.u, self.regressor, self.pre = dt_s, u, regressor, pre
        self.rows, self.count = tuple(rows), len(z)
        self.fixed, self.transient = dict(fixed or {}), transient
        # Checked once here, not on each of the search's calls.
        self.broadcasts = _check_broadcast(regressor, u)[0]
        n = len(z)
        omega = 2.0 * np.pi * np.atleast_1d(np.asarray(freqs_hz, float))
        # exp(-j w t) as two real matrices: real products are several times faster than
        # a complex one with a real operand.
        phase = np.outer(omega, np.arange(n) * dt_s)  # (n_f, N)
        self.cos, self.sin = np.cos(phase), np.sin(phase)
        dz = z - z[0]
        self.y = np.concatenate([(self.cos @ dz).reshape(-1), (-self.sin @ dz).reshape(-1)])

    def __call__(self, tau, delay) -> float:
        xs = window_regressors(self.regressor,
                               engine_response(self.u, tau, self.dt, delay),
                               self.pre, self.count, self.rows, self.broadcasts)
        if self.transient:
            xs = _with_transient(xs, tau, self.dt)
        if not np.isfinite(xs).all():  # the estimator refuses such samples: solve in full
            return _solve(*self.args[:5], tau, self.pre, self.fixed, self.transient,
                          delay=delay, rows=self.rows)[1]
        n_par = xs.shape[-1]
        dx = (xs - xs[0]).reshape(len(xs), -1)
        a = np.vstack([(self.cos @ dx).reshape(-1, n_par),
                       (-self.sin @ dx).reshape(-1, n_par)])
        y = self.y
        free = [i for i in range(n_par) if i not in self.fixed]
        if self.fixed:
            theta_fixed = np.zeros(n_par)
            for i, v in self.fixed.items():
                theta_fixed[int(i)] = float(v)
            y = y - a @ theta_fixed
        a = a[:, free]
        if a.shape[0] <= a.shape[1]:
            raise NoEstimate(f"too little data: {a.shape[0]} equations for {a.shape[1]} "
                             "parameters")
        theta, _, _, sv = np.linalg.lstsq(a, y, rcond=None)
        if not (sv[-1] > 0 and sv[0] / sv[-1] <= 1e6):
            return _solve(*self.args[:5], tau, self.pre, self.fixed, self.transient,
                          delay=delay, rows=self.rows)[1]  # the estimator's own verdict
        r = y - a @ theta
        return float(r @ r)


def _window(throttles, measurements, pre_throttles, post_throttles=None):
    """``(u, z, pre)``: the throttles with those flown before the window first (``pre``
    of them) and any flown after it last, and the measurements, as float arrays."""
    u = np.asarray(throttles, float)
    pre = 0
    if pre_throttles is not None and len(pre_throttles):
        pre = len(pre_throttles)
        u = np.concatenate([np.asarray(pre_throttles, float), u])
    if post_throttles is not None and len(post_throttles):
        u = np.concatenate([u, np.asarray(post_throttles, float).reshape(-1, u.shape[1])])
    return u, np.asarray(measurements, float), pre


def _range(name, rng, closed_ok):
    lo, hi = (float(x) for x in rng)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo and
            (lo <= hi if closed_ok else lo < hi)):
        raise ValueError(f"{name} = {tuple(rng)}: need 0 <= lo {'<=' if closed_ok else '<'} "
                         "hi, finite [s]")
    return lo, hi


def fit_with_lag(freqs_hz, dt_s: float, throttles, measurements, regressor,
                 lag_range_s=(0.0, 0.3), grid: int = 16, iterations: int = 30,
                 pre_throttles=None, fixed=None, transient: bool = False,
                 covariance: str = "sandwich", delay_range_s=(0.0, 0.0),
                 post_throttles=None, stencil_rows=()) -> LagFit:
    """Efficiencies, biases, the engine lag and (optionally) a dead time from one
    maneuver's samples.

    Parameters
    ----------
    freqs_hz : analysis frequencies [Hz]
    dt_s : sample interval [s]
    throttles : (N, n) throttles flown (commanded, as held) [-]
    measurements : (N, n_out) measured outputs
    regressor : callable
        ``regressor(throttle (n,)) -> (n_out, n_params)``.
    lag_range_s : (lo, hi)
        Bounded search range of the lag [s].
    grid, iterations : int
        Coarse scan points, then golden-section iterations (of the lag search).
    pre_throttles : (M, n), optional
        Throttles flown just before the window: the engine model runs through them first,
        so that the window does not start on engines assumed settled (and a dead time
        reaches back into them).
    fixed : dict, optional
        Parameters not estimated (index -> value), see :meth:`SLSFD.solve`.
    transient : bool
        Also fit a decaying transient ``exp(-t / lag)`` per output from the window's start
        (a thrust change just before the window still settling through the lag, e.g. the
        failure that started the maneuver); its coefficients are not reported.
    covariance : {"sandwich", "paper"}
        Form of the reported covariance (see :class:`sysid.SLSFD`).
    delay_range_s : (lo, hi)
        Search range of the dead time [s]; ``lo == hi`` (the default (0, 0)) fixes it.
    post_throttles : (P, n), optional
        Throttles flown just after the window (the rate stencil reaches two ahead).
    stencil_rows : sequence of int
        Outputs measured through the five-point rate stencil (the moments of
        :mod:`sysid.regressors`): their regressors pass through the same
        (:func:`sysid.regressors.stencil_matched`); empty: none.

    Raises
    ------
    sysid.NoEstimate
        If SLSFD cannot estimate (no excitation).
    ValueError
        If a range is not ``0 <= lo < hi`` (the lag) or ``0 <= lo <= hi`` (the dead
        time), finite.
    """
    lo, hi = _range("lag_range_s", lag_range_s, closed_ok=False)
    dlo, dhi = _range("delay_range_s", delay_range_s, closed_ok=True)
    u, z, pre = _window(throttles, measurements, pre_throttles, post_throttles)
    rows = tuple(stencil_rows)
    sse = _SearchResidual(freqs_hz, dt_s, u, z, regressor, pre, fixed, transient, rows)

    def final(tau, delay):
        return _solve(freqs_hz, dt_s, u, z, regressor, tau, pre, fixed, transient,
                      covariance, delay=delay, rows=rows)

    base = _lag_search(sse, final, lo, hi, grid, iterations, dlo)
    if dhi <= dlo:
        return base
    return _with_delay(sse, final, base, lo, hi, dlo, dhi, grid, dt_s)


def _lag_search(sse, final, lo, hi, grid, iterations, delay) -> LagFit:
    """The lag by a grid and golden section at a fixed dead time ``delay``."""
    taus = np.linspace(lo, hi, grid)
    scan = np.array([sse(t, delay) for t in taus])
    k = int(np.argmin(scan))
    a, b = taus[max(k - 1, 0)], taus[min(k + 1, grid - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)

    def f(t):
        return sse(t, delay)

    fc, fd = f(c), f(d)
    for _ in range(iterations):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    tau = c if fc < fd else d
    res, s_min, dof = final(tau, delay)
    if scan.min() < s_min:  # the grid point was better (flat or multimodal)
        tau = float(taus[k])
        res, s_min, dof = final(tau, delay)
    h = max(1e-3 * (hi - lo), 0.02 * tau)
    t_lo, t_hi = max(lo, tau - h), min(hi, tau + h)
    if t_hi - t_lo < 1.5 * h:  # at an end: one-sided second difference
        t_lo, t_hi = (lo, lo + 2 * h) if tau - lo < hi - tau else (hi - 2 * h, hi)
    tm = 0.5 * (t_lo + t_hi)
    s_l, s_m, s_h = f(t_lo), f(tm), f(t_hi)
    curv = (s_l - 2.0 * s_m + s_h) / ((0.5 * (t_hi - t_lo)) ** 2)
    sigma2 = s_min / max(dof - 1, 1)
    se = math.sqrt(2.0 * sigma2 / curv) if curv > 0 else math.nan
    at_bound = tau <= lo + 1e-3 * (hi - lo) or tau >= hi - 1e-3 * (hi - lo)
    # Can the data tell? The likelihood-ratio statistic of "the lag matters" over the
    # range against chi-square(1) at 95 % (a flat residual cannot name a lag).
    telling = _lr(float(scan.max()) - s_min, sigma2) > LR_95
    if not telling or not math.isfinite(se) or se > 0.5 * (hi - lo):
        res0, _, _ = final(lo, delay)
        return LagFit(res0, lo, math.nan, "not identifiable", delay)
    return LagFit(res, float(tau), float(se), "at bound" if at_bound else "estimated",
                  delay)


def _with_delay(sse, final, base, lo, hi, dlo, dhi, grid, dt_s) -> LagFit:
    """Lag and dead time together: a coarse grid over both (the dead time in steps of a
    sample), Nelder-Mead from its best point, standard errors from the 2 x 2 curvature;
    ``base`` (the lag alone, at ``dlo``) is kept unless the dead time tells."""
    taus = np.linspace(lo, hi, max(grid // 2, 4))
    delays = np.unique(np.r_[np.arange(dlo, dhi, dt_s), dhi])

    def safe(t, d):  # a corner of the range the data cannot be solved at is no optimum
        try:
            return sse(t, d)
        except NoEstimate:
            return math.inf

    scan = np.array([[safe(t, d) for t in taus] for d in delays])
    if not np.isfinite(scan).any():
        return replace(base, delay_status="not identifiable")
    i, j = np.unravel_index(int(np.argmin(scan)), scan.shape)
    span = np.array([hi - lo, dhi - dlo])
    origin = np.array([lo, dlo])

    def f(x):
        p = origin + np.clip(x, 0.0, 1.0) * span
        return safe(p[0], p[1])

    x0 = (np.array([taus[j], delays[i]]) - origin) / span
    opt = minimize(f, x0, method="Nelder-Mead", bounds=[(0.0, 1.0), (0.0, 1.0)],
                   options=dict(xatol=1e-8, fatol=0.0, maxfev=200,
                                initial_simplex=[x0, x0 + [0.02, 0.0], x0 + [0.0, 0.02]]
                                if (x0 < 0.98).all() else None))
    x = np.clip(opt.x, 0.0, 1.0) if opt.fun <= scan[i, j] else x0
    tau, delay = (float(v) for v in origin + x * span)
    res, s_min, dof = final(tau, delay)
    sigma2 = s_min / max(dof - 2, 1)
    s_base = float(final(base.lag_s, dlo)[1])
    if _lr(s_base - s_min, sigma2) <= LR_95:
        return replace(base, delay_status="not identifiable")
    hess = _hessian(f, x, 0.01)
    with np.errstate(all="ignore"):
        cov = 2.0 * sigma2 * np.linalg.inv(hess) if np.all(np.isfinite(hess)) and \
            np.linalg.det(hess) > 0 and hess[0, 0] > 0 else np.full((2, 2), np.nan)
    se = np.sqrt(np.diag(cov)) * span
    edge = 1e-3

    def status(v, ok):
        if not ok:
            return "not identifiable"
        return "at bound" if v <= edge or v >= 1.0 - edge else "estimated"

    telling_lag = _lr(float(scan[i].max()) - s_min, sigma2) > LR_95
    lag_ok = telling_lag and math.isfinite(se[0]) and se[0] <= 0.5 * (hi - lo)
    return LagFit(res, tau, float(se[0]) if lag_ok else math.nan, status(x[0], lag_ok),
                  delay, float(se[1]) if math.isfinite(se[1]) else math.nan,
                  status(x[1], True))


def _hessian(f, x, h) -> np.ndarray:
    """Second differences of ``f`` at ``x`` in [0, 1]^2, the stencil moved inside."""
    c = np.clip(x, h, 1.0 - h)
    e = np.eye(2) * h
    f0 = f(c)
    out = np.empty((2, 2))
    for a in range(2):
        out[a, a] = (f(c + e[a]) - 2.0 * f0 + f(c - e[a])) / h ** 2
    out[0, 1] = out[1, 0] = (f(c + e[0] + e[1]) - f(c + e[0] - e[1]) - f(c - e[0] + e[1])
                             + f(c - e[0] - e[1])) / (4.0 * h ** 2)
    return out


# An engine's own lag is kept when it is this many standard errors from the common one:
# 5, not 3, because with an LN-200 the sandwich errors of the top harmonics' engines come
# out about half the scatter (lags 45-55 % off at 3.7-4.5 of them flew a crash).
SIGNIFICANT = 5.0
# The coarse search that starts each engine's Gauss-Newton again when the lags from the
# common one leave an efficiency out of bounds: this many lags, spaced by factors of two
# down from the top of the range (per_engine_lags).
COARSE_LAGS = 6
# Out of bounds: an efficiency beyond [0, 1] by more than this.
BOUND_MARGIN = 0.1


def per_engine_lags(freqs_hz, dt_s: float, throttles, measurements, regressor,
                    fit: LagFit, pre_throttles=None, fixed=None, transient: bool = False,
                    covariance: str = "sandwich", lag_range_s=(0.0, 0.3),
                    iterations: int = 10, min_efficiency: float = 0.2,
                    delay_max_s: float | None = None, post_throttles=None,
                    stencil_rows=()):
    """Each engine's own lag, from a common-lag ``fit`` (:func:`fit_with_lag`) of the same
    data, by Gauss-Newton: one extra column per engine, the derivative of its regressor
    column with respect to its lag (``theta_i x_i(tau + d_i) ~ theta_i x_i(tau) + theta_i
    d_i x_i'(tau)``, linear in ``c_i = theta_i d_i``), the step ``d_i = c_i / theta_i``,
    repeated at the updated lags until the steps are below 1e-7 s (at most
    ``iterations``); a dead time the fit estimated moves with them (one more column).
    When that leaves an efficiency out of bounds (``BOUND_MARGIN`` beyond [0, 1]), it is
    solved again with each engine started where a coarse search of its lag alone
    (``COARSE_LAGS`` lags, the others at the common one) fits best, and that is kept if
    it is accepted, in bounds and fits better.
    Why: engines dispersed by 20 % in lag differ by 30-50 % in gain at the maneuver's top
    frequencies, which a common lag turns into efficiencies 10-15 % wrong. Dispersed by
    30 % (six engines, 0.017-0.099 s) the fastest engine, read on the common 0.075 s, came
    out at 2.2 +- 0.4; Gauss-Newton from the common lag never reached its own 0.02 s,
    where the fit's residual is 2.6 times smaller and the engine reads 1.07.

    Engines fixed, not lit or below ``min_efficiency`` keep the common lag (a lost
    engine's lag has no thrust to show it), and so does an engine whose own lag is within
    ``SIGNIFICANT`` (5) standard errors of the common one. ``regressor``'s column i must
    depend on engine i's throttle only (true of Eq. 10d's).

    Returns
    -------
    (taus_s (n,), delay_s, SlsfdResult, accepted : bool)
        The lags, the dead time (refined with them when ``fit`` estimated one, within 0
        and ``delay_max_s``) and the estimate at them. ``accepted``: some engine kept its
        own lag and the likelihood ratio of the per-engine lags against the common one
        passes (chi-square with one degree per engine kept, 95 %); when False the caller
        keeps ``fit``. ``post_throttles`` and ``stencil_rows`` as in :func:`fit_with_lag`.
    """
    lo, hi = _range("lag_range_s", lag_range_s, closed_ok=False)
    u, z, pre = _window(throttles, measurements, pre_throttles, post_throttles)
    rows, count = tuple(stencil_rows), len(z)
    fixed = dict(fixed or {})
    n = u.shape[1]
    free = np.array([i not in fixed and fit.result.theta[i] > min_efficiency
                     for i in range(n)])
    if not free.any():
        return np.full(n, fit.lag_s), fit.delay_s, fit.result, False
    taus = np.full(n, float(fit.lag_s))
    delay = float(fit.delay_s)
    move_delay = fit.delay_status in ("estimated", "at bound")
    dmax = delay_max_s if delay_max_s is not None else max(2.0 * delay, 0.0)
    theta_now = np.asarray(fit.result.theta, float)[:n]
    h = 1e-4

    def solve(taus, delay, derivatives, free=free):
        delayed = dead_time(u, delay, dt_s)
        x = window_regressors(regressor, lag_filter_each(delayed, taus, dt_s), pre, count,
                              rows)
        cols = [x]
        extra_fixed = dict(fixed)
        n_par = x.shape[2]
        if derivatives:
            t_lo = np.maximum(taus - h, 0.0)
            dx = (lag_filter_each(delayed, taus + h, dt_s) -
                  lag_filter_each(delayed, t_lo, dt_s)) / (taus + h - t_lo)
            cols.append(window_regressors(regressor, dx, pre, count, rows)[:, :, :n])
            extra_fixed.update({n_par + i: 0.0 for i in range(n) if not free[i]})
            # The common dead time's column: the model's change with it at the current
            # efficiencies (Gauss-Newton in the one parameter shared by every engine).
            d_lo = max(delay - h, 0.0)
            dd = (lag_filter_each(dead_time(u, delay + h, dt_s), taus, dt_s) -
                  lag_filter_each(dead_time(u, d_lo, dt_s), taus, dt_s)) / (delay + h - d_lo)
            xd = window_regressors(regressor, dd, pre, count, rows)[:, :, :n] @ theta_now
            cols.append(xd[:, :, None])
            if not move_delay:
                extra_fixed[n_par + n] = 0.0
        xs = np.concatenate(cols, axis=2)
        if transient:
            xs = _with_transient(xs, float(np.mean(taus)), dt_s)
        return (n_par, *_fit(freqs_hz, dt_s, xs, z, extra_fixed, covariance))

    def gauss_newton(taus, delay, theta_now, free):
        for _ in range(iterations):
            before = (taus.copy(), delay)
            n_par, res, _, _ = solve(taus, delay, True, free)
            theta = res.theta[:n]
            c = res.theta[n_par:n_par + n]
            ok = free & (theta > min_efficiency)
            step = np.where(ok, c / np.where(ok, theta, 1.0), 0.0)
            taus = np.where(free, np.clip(taus + step, lo, hi), taus)
            if move_delay:
                delay = float(np.clip(delay + res.theta[n_par + n], 0.0, dmax))
            theta_now = np.where(ok, theta, theta_now)
            if np.abs(taus - before[0]).max() < 1e-7 and abs(delay - before[1]) < 1e-7:
                break
        return taus, delay, theta_now

    def coarse(taus):
        """Each free engine's lag alone, the others at ``taus``: the best of a coarse
        grid where it fits better than ``taus`` do."""
        s_now = solve(taus, delay, False)[2]
        start = taus.copy()
        for i in np.flatnonzero(free):
            best = s_now
            for t in hi / 2.0 ** np.arange(COARSE_LAGS):
                if t <= lo:
                    break
                trial = taus.copy()
                trial[i] = t
                s_trial = solve(trial, delay, False)[2]
                if s_trial < best:
                    best, start[i] = s_trial, t
        return start

    common = float(fit.lag_s)
    unchanged = np.full(n, common), fit.delay_s, fit.result, False

    theta_start = theta_now.copy()

    def attempt(start):
        """Gauss-Newton from the lags ``start``, then the engines the data tell apart."""
        # solve() weighs the dead time's column by the efficiencies of the latest step.
        nonlocal theta_now
        theta_now = theta_start.copy()
        try:
            taus, delay, theta_now = gauss_newton(start, float(fit.delay_s), theta_now,
                                                  free)
            # Which engines' own lags the data tell from the common one: each lag's
            # standard error from its derivative column (the sandwich covariance, which
            # holds under a real IMU's coloured residuals; the likelihood ratio alone took
            # lags 55 % off with an LN-200), an engine kept on its own lag only when that
            # is more than SIGNIFICANT of them away; the rest share the common lag and the
            # step is solved again for those kept.
            n_par, res, _, _ = solve(taus, delay, True)
            gain = np.maximum(res.theta[:n], min_efficiency)
            se = np.abs(res.std_err[n_par:n_par + n] / gain)
            own = free & (np.abs(taus - common) > SIGNIFICANT * se)
            k = int(own.sum())
            if k == 0:
                return unchanged
            if k < n:
                taus, delay, theta_now = gauss_newton(np.where(own, taus, common),
                                                      float(fit.delay_s), theta_now, own)
            n_par, res, s_per, dof = solve(taus, delay, False)
            if transient:
                res = _first(res, n_par)
            s_common = solve(np.full(n, common), float(fit.delay_s), False)[2]
            sigma2 = s_per / max(dof - k, 1)
            from scipy.stats import chi2  # here: importing scipy.stats costs every start-up

            accepted = _lr(s_common - s_per, sigma2) > chi2.ppf(0.95, k)
            return taus, delay, res, bool(accepted)
        except NoEstimate:  # the derivative columns leave it ill-conditioned: the data
            return unchanged  # cannot tell the lags apart

    first = attempt(taus)
    if COARSE_LAGS <= 0 or not _out_of_bounds(first[2], free):
        return first
    try:
        again = attempt(coarse(taus))
    except NoEstimate:
        return first
    better = again[2].residual_variance < first[2].residual_variance
    return again if again[3] and better and not _out_of_bounds(again[2], free) else first


def _out_of_bounds(result, engines) -> bool:
    """Whether an efficiency of ``engines`` is beyond [0, 1] by more than ``BOUND_MARGIN``
    (the model-form error of a good fit: no engine gives more than its full thrust)."""
    theta = np.asarray(result.theta, float)[:len(engines)]
    return bool(np.any(engines & ((theta < -BOUND_MARGIN) | (theta > 1.0 + BOUND_MARGIN))))
