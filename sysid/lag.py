"""Engine lag identified with the plant: variable projection over SLSFD.

The plant model is linear in the efficiencies and biases for a fixed engine lag, and the lag
enters only through the regressors (the throttles passed through a first-order lag). So the
lag is found by a 1-D search that solves the linear SLSFD problem inside (variable
projection): the lag minimising the frequency-domain residual, with the efficiencies and
biases of that solve. Its standard error comes from the curvature of the residual sum of
squares there (``var = 2 sigma^2 / SSE''``, the profile of a Gaussian least squares).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sysid.slsfd import SLSFD, SlsfdResult

__all__ = ["LagFit", "fit_with_lag", "lag_filter"]

LR_95 = 3.841  # chi-square(1) 95 % point


def lag_filter(u, tau_s: float, dt_s: float) -> np.ndarray:
    """Interval means of a first-order lag's response to the held inputs ``u`` (N, n),
    starting settled on ``u[0]`` (exact for a zero-order hold)."""
    u = np.asarray(u, float)
    if tau_s <= 0.0:
        return u.copy()
    decay = math.exp(-dt_s / tau_s)
    gain = tau_s / dt_s * (1.0 - decay)
    out = np.empty_like(u)
    x = u[0].copy()
    for k in range(len(u)):
        out[k] = u[k] + (x - u[k]) * gain
        x = u[k] + (x - u[k]) * decay
    return out


@dataclass(frozen=True)
class LagFit:
    """An SLSFD estimate with the engine lag identified alongside.

    Attributes
    ----------
    result : SlsfdResult
        Efficiencies, biases and their covariance at the identified lag.
    lag_s : float
        Identified lag [s].
    lag_std_err_s : float
        Its standard error [s] (NaN when it cannot be told).
    status : str
        ``"estimated"``, ``"at bound"`` (the best lag is an end of the range: the data say
        the lag is there or beyond), or ``"not identifiable"`` (the residual is flat in the
        lag: the lag is reported as the range's lower end and not used).
    """

    result: SlsfdResult
    lag_s: float
    lag_std_err_s: float
    status: str


# Shortest time constant of the transient regressors (two IMU samples at 100 Hz): below
# it the decay is over within a sample, and after differencing its column is a constant
# the frequency-domain fit cannot see.
TRANSIENT_MIN_S = 0.02


def _solve(freqs, dt, u, z, regressor, tau, pre=0, fixed=None, transient=False,
           covariance="sandwich"):
    est = SLSFD(freqs, dt, covariance=covariance)
    xs = np.array([regressor(uk) for uk in lag_filter(u, tau, dt)[pre:]])
    n_par = xs.shape[2]
    if transient:
        # A failure just before the window leaves the failed engine's thrust decaying
        # through the lag into it: exp(-t / tau) along some output direction, the same
        # shape whatever the onset (the exponential forgets it). One column per output
        # with that shape carries it, so it does not bias the efficiencies.
        n_out = xs.shape[1]
        shape = np.exp(-np.arange(len(xs)) * dt / max(tau, TRANSIENT_MIN_S))
        extra = shape[:, None, None] * np.eye(n_out)[None]
        xs = np.concatenate([xs, extra], axis=2)
    est.update(xs[0], z[0])
    est.update_batch(xs[1:], z[1:])
    res = est.solve(fixed=fixed)
    a, _ = est.stacked()
    dof = a.shape[0] - (a.shape[1] - len(fixed or {}))
    if transient:
        res = replace(res, theta=res.theta[:n_par], cov=res.cov[:n_par, :n_par],
                      std_err=res.std_err[:n_par])
    return res, res.residual_variance * dof, dof


def fit_with_lag(freqs_hz, dt_s: float, throttles, measurements, regressor,
                 lag_range_s=(0.0, 0.3), grid: int = 16, iterations: int = 30,
                 pre_throttles=None, fixed=None, transient: bool = False,
                 covariance: str = "sandwich") -> LagFit:
    """Efficiencies, biases and the engine lag from one maneuver's samples.

    Parameters
    ----------
    freqs_hz : analysis frequencies [Hz]
    dt_s : sample interval [s]
    throttles : (N, n) throttles flown (commanded, as held) [-]
    measurements : (N, n_out) measured outputs
    regressor : callable
        ``regressor(throttle (n,)) -> (n_out, n_params)``.
    lag_range_s : (lo, hi)
        Bounded search range [s].
    grid, iterations : int
        Coarse scan points, then golden-section iterations.
    pre_throttles : (M, n), optional
        Throttles flown just before the window: the lag filter runs through them first,
        so that the window does not start on engines assumed settled.
    fixed : dict, optional
        Parameters not estimated (index -> value), see :meth:`SLSFD.solve`.
    transient : bool
        Also fit a decaying transient ``exp(-t / lag)`` per output from the window's start
        (a thrust change just before the window still settling through the lag, e.g. the
        failure that started the maneuver); its coefficients are not reported.
    covariance : {"sandwich", "paper"}
        Form of the reported covariance (see :class:`sysid.SLSFD`).

    Raises
    ------
    sysid.NoEstimate
        If SLSFD cannot estimate (no excitation).
    """
    lo, hi = (float(x) for x in lag_range_s)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ValueError(f"lag_range_s = {lag_range_s}: need 0 <= lo < hi, finite [s]")
    z = np.asarray(measurements, float)
    u = np.asarray(throttles, float)
    pre = 0
    if pre_throttles is not None and len(pre_throttles):
        pre = len(pre_throttles)
        u = np.concatenate([np.asarray(pre_throttles, float), u])
    taus = np.linspace(lo, hi, grid)
    sse = np.array([_solve(freqs_hz, dt_s, u, z, regressor, t, pre, fixed, transient)[1]
                    for t in taus])
    k = int(np.argmin(sse))
    a, b = taus[max(k - 1, 0)], taus[min(k + 1, grid - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)

    def f(t):
        return _solve(freqs_hz, dt_s, u, z, regressor, t, pre, fixed, transient)[1]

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
    res, s_min, dof = _solve(freqs_hz, dt_s, u, z, regressor, tau, pre, fixed, transient,
                             covariance)
    if sse.min() < s_min:  # the grid point was better (flat or multimodal)
        tau = float(taus[k])
        res, s_min, dof = _solve(freqs_hz, dt_s, u, z, regressor, tau, pre, fixed, transient,
                                 covariance)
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
    telling = (float(sse.max()) - s_min) / sigma2 > LR_95
    if not telling or not math.isfinite(se) or se > 0.5 * (hi - lo):
        res0, _, _ = _solve(freqs_hz, dt_s, u, z, regressor, lo, pre, fixed, transient,
                           covariance)
        return LagFit(res0, lo, math.nan, "not identifiable")
    return LagFit(res, float(tau), float(se), "at bound" if at_bound else "estimated")

