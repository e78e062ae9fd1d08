"""SLSFD fidelity: no bias leak with refused samples or a partial window, and standard
errors that hold under white and coloured (AR(1), phi = 0.9) residuals."""

import math
import warnings

import numpy as np
import pytest

from sysid import SLSFD
from sysid.regressors import regressor
from tests.sysid.test_slsfd import DT, Q0, SCALES, excitation, outputs

THETA = np.r_[1, 1, 0, 1, 1, 1, 1, 0.5]
BIAS = np.array([0.03, -0.02, 0.01])  # the suite's own biases: non-zero


def _fit(thr, z, freqs, refuse=(), covariance="sandwich"):
    est = SLSFD(freqs, DT, covariance=covariance)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for k in range(len(thr)):
            if k in refuse:
                est.update(None, None)
            else:
                est.update(regressor(thr[k], Q0, SCALES), z[k])
    return est.solve()


@pytest.mark.parametrize("n_refused", [1, 2, 3, 5])
def test_refused_samples_with_biases_recover_everything_noise_free(n_refused):
    t, thr, freqs = excitation(1.5)
    z = outputs(thr, THETA, BIAS)
    refuse = set(np.random.default_rng(n_refused).choice(np.arange(1, len(t)), n_refused,
                                                         replace=False).tolist())
    r = _fit(thr, z, freqs, refuse)
    assert r.n_rejected == n_refused
    np.testing.assert_allclose(r.theta, THETA, atol=1e-9)
    np.testing.assert_allclose(r.bias, BIAS, atol=1e-9)


def test_a_window_of_0_9_T_with_biases_recovers_everything_noise_free():
    t, thr, freqs = excitation(1.5)
    n = int(round(0.9 * len(t)))
    z = outputs(thr, THETA, BIAS)
    r = _fit(thr[:n], z[:n], freqs)
    np.testing.assert_allclose(r.theta, THETA, atol=1e-9)
    np.testing.assert_allclose(r.bias, BIAS, atol=1e-9)


def test_the_first_sample_refused_is_no_different():
    t, thr, freqs = excitation(1.5)
    z = outputs(thr, THETA, BIAS)
    r = _fit(thr, z, freqs, refuse={0, 1})
    np.testing.assert_allclose(r.theta_all, np.r_[THETA, BIAS], atol=1e-9)


def _ar1(rng, n, phi, sigma):
    e = rng.normal(0.0, sigma, (n, 3))
    if phi == 0.0:
        return e
    out = np.empty_like(e)
    out[0] = e[0] / np.sqrt(1 - phi**2)
    for k in range(1, n):
        out[k] = phi * out[k - 1] + e[k]
    return out * np.sqrt(1 - phi**2)  # the same marginal variance as the white case


@pytest.mark.parametrize("phi", [0.0, 0.9])
def test_standard_errors_are_calibrated_under_white_and_ar1_residuals(phi):
    """Empirical scatter over 300 seeded repeats / reported standard error, for every
    parameter (8 efficiencies and 3 biases): within 0.8-1.25."""
    t, thr, freqs = excitation(1.5)
    z = outputs(thr, THETA, BIAS)
    xs = [regressor(thr[k], Q0, SCALES) for k in range(len(t))]
    rng = np.random.default_rng(20261214 + int(phi * 10))
    est, se = [], []
    for _ in range(300):
        e = _ar1(rng, len(t), phi, 0.005)
        s = SLSFD(freqs, DT)
        for k in range(len(t)):
            s.update(xs[k], z[k] + e[k])
        r = s.solve()
        est.append(r.theta_all)
        se.append(np.r_[r.std_err, r.bias_std_err])
    ratio = np.std(est, axis=0) / np.sqrt(np.mean(np.square(se), axis=0))
    assert r.covariance == "sandwich"
    assert np.all((ratio > 0.8) & (ratio < 1.25)), np.round(ratio, 3)


def test_the_papers_pooled_covariance_is_kept_and_misses_under_ar1():
    """Why the sandwich is the default: the paper's Eq. 7 is off by more than 25 % on some
    efficiency under AR(1) 0.9 residuals (the issue's finding, up to 38 %)."""
    t, thr, freqs = excitation(1.5)
    z = outputs(thr, THETA, BIAS)
    xs = [regressor(thr[k], Q0, SCALES) for k in range(len(t))]
    rng = np.random.default_rng(7)
    est, se = [], []
    for _ in range(300):
        e = _ar1(rng, len(t), 0.9, 0.005)
        s = SLSFD(freqs, DT, covariance="paper")
        for k in range(len(t)):
            s.update(xs[k], z[k] + e[k])
        r = s.solve()
        est.append(r.theta)
        se.append(r.std_err)
    ratio = np.std(est, axis=0) / np.sqrt(np.mean(np.square(se), axis=0))
    assert r.covariance == "paper"
    assert ratio.max() > 1.25 or ratio.min() < 0.8


@pytest.mark.parametrize("kw", [dict(dt=np.nan), dict(dt=np.inf), dict(dt=0.0),
                                dict(freqs_hz=[1.0, np.nan]), dict(freqs_hz=[np.inf]),
                                dict(freqs_hz=[]), dict(freqs_hz=[60.0]),
                                dict(covariance="robust")])
def test_bad_construction_is_refused(kw):
    args = dict(freqs_hz=[1.0, 2.0], dt=DT) | kw
    with pytest.raises(ValueError):
        SLSFD(args.pop("freqs_hz"), args.pop("dt"), **args)


@pytest.mark.parametrize("tau", [0.0, 0.02, 0.05, 0.12])
def test_noise_free_identification_of_efficiencies_and_lag(tau):
    """Variable projection on a simulated lagged plant (engines start settled): the lag
    and every efficiency and bias to 1e-6."""
    from sysid import fit_with_lag, lag_filter

    t, thr, freqs = excitation(1.5)
    z = outputs(lag_filter(thr, tau, DT), THETA, BIAS)
    fit = fit_with_lag(freqs, DT, thr, z, lambda u: regressor(u, Q0, SCALES))
    assert abs(fit.lag_s - tau) < 1e-6
    np.testing.assert_allclose(fit.result.theta_all, np.r_[THETA, BIAS], atol=1e-6)
    assert fit.status == ("at bound" if tau == 0.0 else "estimated")


@pytest.mark.parametrize("tau", [0.05, 0.1])
def test_a_failure_tail_through_the_lag_is_carried_by_the_transient_columns(tau):
    """Engine 3 fails 10 samples before the window: its thrust decays through the lag into
    the window. With the transient columns the fit is exact (the tail is exp(-t / tau)
    along engine 3's column); without them the tail biases the efficiencies."""
    from sysid import fit_with_lag, lag_filter

    t, thr, freqs = excitation(1.5)
    pre = np.repeat(thr[:1], 50, axis=0)
    u = np.vstack([pre, thr])
    u_true = u.copy()
    u_true[40:, 2] = 0.0  # engine 3 lost: its command no longer reaches its thrust
    healthy = THETA.copy()
    healthy[2] = 1.0
    z = outputs(lag_filter(u_true, tau, DT)[50:], healthy, BIAS)

    def fit(transient):
        return fit_with_lag(freqs, DT, thr, z, lambda x: regressor(x, Q0, SCALES),
                            pre_throttles=pre, transient=transient)

    with_tail = fit(True)
    assert abs(with_tail.lag_s - tau) < 1e-6
    np.testing.assert_allclose(with_tail.result.theta_all, np.r_[THETA, BIAS], atol=1e-6)
    without = fit(False)
    assert np.abs(without.result.theta_all - np.r_[THETA, BIAS]).max() > 1e-3


def test_the_lag_standard_error_matches_the_scatter_over_200_noisy_repeats():
    from sysid import fit_with_lag, lag_filter

    t, thr, freqs = excitation(1.5)
    clean = outputs(lag_filter(thr, 0.05, DT), THETA, BIAS)
    rng = np.random.default_rng(14)
    est, se = [], []
    for _ in range(200):
        z = clean + rng.normal(0.0, 0.03, clean.shape)
        fit = fit_with_lag(freqs, DT, thr, z, lambda u: regressor(u, Q0, SCALES))
        est.append(fit.lag_s)
        se.append(fit.lag_std_err_s)
    ratio = np.std(est) / np.sqrt(np.mean(np.square(se)))
    assert 1 / 1.5 < ratio < 1.5, ratio
    assert abs(np.mean(est) - 0.05) < 3 * np.std(est) / np.sqrt(200) + 1e-3


def test_the_lag_search_is_guarded():
    """A bounded range, and a clear status when the data cannot tell: buried in noise,
    the lag is reported as not identifiable (and the paper's model, lag 0, is used)."""
    from sysid import fit_with_lag, lag_filter

    t, thr, freqs = excitation(1.5)
    z = outputs(lag_filter(thr, 0.05, DT), THETA, BIAS)
    with pytest.raises(ValueError, match="lag_range_s"):
        fit_with_lag(freqs, DT, thr, z, lambda u: regressor(u, Q0, SCALES), (0.2, 0.1))
    noisy = z + np.random.default_rng(3).normal(0.0, 20.0, z.shape)
    fit = fit_with_lag(freqs, DT, thr, noisy, lambda u: regressor(u, Q0, SCALES), (0.0, 0.3))
    assert fit.status == "not identifiable" and fit.lag_s == 0.0
    assert np.isnan(fit.lag_std_err_s)


def test_dead_time_is_the_held_inputs_shifted():
    """Whole samples shift the sequence (held at the first before it); a fraction of a
    sample mixes neighbours in proportion (the exact interval mean of a zero-order hold)."""
    from sysid.lag import dead_time

    u = np.arange(10.0)[:, None] * np.ones((1, 2))
    np.testing.assert_array_equal(dead_time(u, 0.02, DT)[:, 0], np.r_[0, 0, 0:8])
    # u[k - 1.3] as a held sequence: 0.7 u[k-1] + 0.3 u[k-2]
    k = np.arange(10)
    expect = 0.7 * np.maximum(k - 1, 0) + 0.3 * np.maximum(k - 2, 0)
    np.testing.assert_allclose(dead_time(u, 0.013, DT)[:, 0], expect, atol=1e-12)
    np.testing.assert_array_equal(dead_time(u, 0.0, DT), u)


def test_lag_filter_is_the_recursion():
    from sysid import lag_filter

    rng = np.random.default_rng(4)
    u = rng.uniform(0.2, 1.0, (60, 3))
    tau = 0.05
    decay = np.exp(-DT / tau)
    gain = tau / DT * (1 - decay)
    x = u[0].copy()
    expect = []
    for uk in u:
        expect.append(uk + (x - uk) * gain)
        x = uk + (x - uk) * decay
    np.testing.assert_allclose(lag_filter(u, tau, DT), expect, rtol=0, atol=1e-14)


@pytest.mark.parametrize("shape", [(300, 8), (57,), (1, 8), (2, 3)])
@pytest.mark.parametrize("tau", [0.001, 0.05, 3.0])
def test_lag_filter_is_scipys_lfilter_to_the_bit(shape, tau):
    """The compiled recursion against the formulation it replaced (scipy.signal.lfilter
    with the settled initial state): the same numbers, not merely close ones, so that
    every lag fit flown before reads the same."""
    from scipy.signal import lfilter

    from sysid import lag_filter

    u = np.random.default_rng(11).uniform(0.0, 1.0, shape)
    decay = math.exp(-DT / tau)
    x_next, _ = lfilter([1.0 - decay], [1.0, -decay], u, axis=0,
                        zi=(decay * u[0])[None, ...])
    x = np.concatenate([u[:1], x_next[:-1]])
    np.testing.assert_array_equal(lag_filter(u, tau, DT), u + (x - u) * (tau / DT * (1 - decay)))


@pytest.mark.parametrize("tau, delay", [(0.05, 0.02), (0.0, 0.02), (0.08, 0.013),
                                        (0.12, 0.04), (0.05, 0.0)])
def test_noise_free_identification_of_lag_and_dead_time(tau, delay):
    """A lag alone cannot stand for a dead time at the maneuver's 12 Hz; searched together,
    both and every efficiency and bias to 1e-6; a dead time absent stays out."""
    from sysid import fit_with_lag
    from sysid.lag import engine_response

    t, thr, freqs = excitation(1.5)
    pre = np.repeat(thr[:1], 50, axis=0)
    z = outputs(engine_response(np.vstack([pre, thr]), tau, DT, delay)[50:], THETA, BIAS)

    def fit(delay_range):
        return fit_with_lag(freqs, DT, thr, z, lambda u: regressor(u, Q0, SCALES),
                            pre_throttles=pre, transient=True, delay_range_s=delay_range)

    both = fit((0.0, 0.06))
    assert abs(both.lag_s - tau) < 1e-6 and abs(both.delay_s - delay) < 1e-6
    np.testing.assert_allclose(both.result.theta_all, np.r_[THETA, BIAS], atol=1e-6)
    if delay == 0.0:  # noise-free, "none" and "at the lower end" are the same fit
        assert both.delay_status in ("not identifiable", "at bound")
    else:
        assert both.delay_status == "estimated" and both.delay_std_err_s > 0
        lag_only = fit((0.0, 0.0))
        assert lag_only.delay_status == "not searched"
        assert np.abs(lag_only.result.theta_all - np.r_[THETA, BIAS]).max() > 0.05


def test_a_dead_time_is_not_read_into_noise_without_one():
    """No dead time in the data: over 30 noisy repeats the likelihood-ratio test keeps
    the lag-only model in most (95 % nominal; at most 6 of 30 allowed for the scatter)."""
    from sysid import fit_with_lag, lag_filter

    t, thr, freqs = excitation(1.5)
    clean = outputs(lag_filter(thr, 0.05, DT), THETA, BIAS)
    rng = np.random.default_rng(21)
    kept = 0
    for _ in range(30):
        z = clean + rng.normal(0.0, 0.03, clean.shape)
        fit = fit_with_lag(freqs, DT, thr, z, lambda u: regressor(u, Q0, SCALES),
                           delay_range_s=(0.0, 0.06))
        kept += fit.delay_status == "not identifiable" and fit.delay_s == 0.0
    assert kept >= 24, kept


def test_the_delay_range_is_checked():
    from sysid import fit_with_lag, lag_filter

    t, thr, freqs = excitation(1.5)
    z = outputs(lag_filter(thr, 0.05, DT), THETA, BIAS)
    with pytest.raises(ValueError, match="delay_range_s"):
        fit_with_lag(freqs, DT, thr, z, lambda u: regressor(u, Q0, SCALES),
                     delay_range_s=(0.05, 0.01))


@pytest.mark.parametrize("delay", [0.0, 0.02])
def test_each_engines_lag_noise_free(delay):
    """Lags dispersed by 20 %: the common fit reads efficiencies far off; the Gauss-Newton
    per-engine step recovers every lag, the dead time and every parameter to 1e-6."""
    from sysid import fit_with_lag, per_engine_lags
    from sysid.lag import engine_response

    t, thr, freqs = excitation(1.5)
    pre = np.repeat(thr[:1], 50, axis=0)
    lags = 0.05 * (1.0 + 0.2 * np.random.default_rng(5).normal(size=8))
    z = outputs(engine_response(np.vstack([pre, thr]), lags, DT, delay)[50:], THETA, BIAS)
    reg = lambda u: regressor(u, Q0, SCALES)  # noqa: E731
    common = fit_with_lag(freqs, DT, thr, z, reg, pre_throttles=pre, transient=True,
                          delay_range_s=(0.0, 0.06))
    assert np.abs(common.result.theta_all - np.r_[THETA, BIAS]).max() > 0.1
    taus, d, res, accepted = per_engine_lags(freqs, DT, thr, z, reg, common,
                                             pre_throttles=pre, transient=True,
                                             delay_max_s=0.06)
    assert accepted and abs(d - delay) < 1e-6
    lit = THETA > 0.2  # engine 3 is out: no thrust to show its lag
    np.testing.assert_allclose(taus[lit], lags[lit], atol=1e-6)
    np.testing.assert_allclose(res.theta_all, np.r_[THETA, BIAS], atol=1e-6)


@pytest.mark.parametrize("fast, level, stepped", [(0.008, 1.0, 10), (0.012, 0.99, 20),
                                                 (0.017, 1.0, 20)])
def test_an_engine_far_from_the_common_lag_is_found_by_the_coarse_search(fast, level,
                                                                         stepped,
                                                                         monkeypatch):
    """Lags dispersed by 30 %, and engine 5 four to eight times faster than the rest,
    stepped up to its ceiling ``stepped`` samples before the window and flying the
    maneuver clipped there (a turn after a loss: six engines of 0.017-0.099 s flew this
    way). Gauss-Newton from the common lag leaves engine 5 there (its excitation clipped,
    the lag is in the step's tail) and its efficiency out of bounds; solved again from the
    coarse search of each engine's lag alone (``COARSE_LAGS``), every lag and every
    parameter is recovered to 1e-6, noise-free."""
    import sysid.lag as lag_module
    from sysid import fit_with_lag, per_engine_lags
    from sysid.lag import engine_response

    t, thr, freqs = excitation(1.5)
    thr[:, 4] = np.minimum(thr[:, 4] - 0.6 + level, 1.0)
    pre = np.repeat(thr[:1], 50, axis=0)
    pre[:-stepped, 4], pre[-stepped:, 4] = 0.6, 1.0
    lags = np.array([0.089, 0.067, 0.099, 0.067, fast, 0.042, 0.075, 0.06])
    z = outputs(engine_response(np.vstack([pre, thr]), lags, DT, 0.0)[50:], THETA, BIAS)
    reg = lambda u: regressor(u, Q0, SCALES)  # noqa: E731
    common = fit_with_lag(freqs, DT, thr, z, reg, pre_throttles=pre, transient=True)
    assert common.result.theta[4] > 1.3  # the common lag reads the fast engine high
    kw = dict(pre_throttles=pre, transient=True)
    taus, _, res, accepted = per_engine_lags(freqs, DT, thr, z, reg, common, **kw)
    lit = THETA > 0.2
    assert accepted
    np.testing.assert_allclose(taus[lit], lags[lit], atol=1e-6)
    np.testing.assert_allclose(res.theta_all, np.r_[THETA, BIAS], atol=1e-6)

    monkeypatch.setattr(lag_module, "COARSE_LAGS", 0)  # Gauss-Newton from the common lag
    taus, _, res, _ = per_engine_lags(freqs, DT, thr, z, reg, common, **kw)
    assert abs(taus[4] - fast) > 0.03 and res.theta[4] > 1.25  # out of bounds, kept


def test_each_engines_lag_is_not_taken_from_noise():
    """One lag for all in the data: the per-engine lags are refused (5 standard errors
    from the common lag, and the likelihood ratio) in most noisy repeats (at most 6 of 30
    taken)."""
    from sysid import fit_with_lag, lag_filter, per_engine_lags

    t, thr, freqs = excitation(1.5)
    clean = outputs(lag_filter(thr, 0.05, DT), THETA, BIAS)
    rng = np.random.default_rng(8)
    taken = 0
    for _ in range(30):
        z = clean + rng.normal(0.0, 0.03, clean.shape)
        reg = lambda u: regressor(u, Q0, SCALES)  # noqa: E731
        fit = fit_with_lag(freqs, DT, thr, z, reg)
        taken += per_engine_lags(freqs, DT, thr, z, reg, fit)[3]
    assert taken <= 6, taken


@pytest.mark.parametrize("transient, fixed", [(False, None), (True, {2: 0.0, 5: 0.8})])
def test_the_search_objective_is_the_estimators_residual(transient, fixed):
    """The search's fast residual (real products, no covariance) is the full SLSFD
    solve's frequency-domain residual sum of squares, at any lag and dead time."""
    from sysid.lag import _SearchResidual, _solve

    t, thr, freqs = excitation(1.5)
    pre = np.repeat(thr[:1], 20, axis=0)
    u = np.vstack([pre, thr])
    z = outputs(thr, THETA, BIAS) + np.random.default_rng(1).normal(0.0, 0.02, (len(thr), 3))
    reg = lambda x: regressor(x, Q0, SCALES)  # noqa: E731
    fast = _SearchResidual(freqs, DT, u, z, reg, 20, fixed, transient)
    for tau, delay in [(0.0, 0.0), (0.05, 0.013), (0.2, 0.04)]:
        full = _solve(freqs, DT, u, z, reg, tau, 20, fixed, transient, delay=delay)[1]
        assert fast(tau, delay) == pytest.approx(full, rel=1e-9)


def test_per_engine_lags_the_data_cannot_tell_apart_keep_the_common_fit():
    """One sine per engine is too little to tell each engine's gain from its lag: the
    derivative columns leave the solve ill-conditioned, and the common fit is kept (this
    raised out of the flight software's identification before)."""
    from sysid import fit_with_lag, per_engine_lags
    from sysid.lag import engine_response

    rng = np.random.default_rng(0)
    freqs = np.arange(2, 19) / 1.5
    q = rng.uniform(-1.0, 1.0, (3, 8))
    t = np.arange(200) * DT
    u = 0.6 + 0.05 * np.sin(2 * np.pi * np.outer(t, freqs[:8]) + rng.uniform(0, 6, 8))
    z = np.einsum("oi,ki->ko", q, engine_response(u, 0.05, DT, 0.02))[50:]
    reg = lambda th: q * th  # noqa: E731
    fit = fit_with_lag(freqs, DT, u[50:], z, reg, pre_throttles=u[:50], transient=True,
                       delay_range_s=(0.0, 0.06))
    taus, delay, res, accepted = per_engine_lags(freqs, DT, u[50:], z, reg, fit,
                                                 pre_throttles=u[:50], transient=True)
    assert not accepted and res is fit.result and np.all(taus == fit.lag_s)


def test_a_perfect_fit_is_a_statistic_not_a_division_by_zero():
    """A residual of exactly zero (noise-free data the model holds exactly: eight engines,
    engine 3 stuck that cannot shut at 53.8 s on the dispersed lags, a perfect IMU) made
    the likelihood-ratio test divide by a zero variance and ended the flight with a
    ZeroDivisionError. Its limit instead: any rise of the residual over the range tells the
    lag, a flat one does not."""
    from sysid.lag import LR_95, _lag_search, _lr

    assert _lr(2.0, 0.5) == 4.0 and _lr(1e-30, 0.0) == math.inf and _lr(0.0, 0.0) == 0.0
    assert _lr(1.0, 0.0) > LR_95 >= _lr(0.0, 0.0)

    def final(t, d):
        return "fit", 0.0, 40  # the residual at the optimum: exactly zero

    fit = _lag_search(lambda t, d: 1e3 * (t - 0.05) ** 2, final, 0.0, 0.3, 31, 40, 0.0)
    assert fit.status == "estimated" and abs(fit.lag_s - 0.05) < 1e-6
    assert fit.lag_std_err_s == 0.0
    flat = _lag_search(lambda t, d: 0.0, final, 0.0, 0.3, 31, 40, 0.0)
    assert flat.status == "not identifiable" and flat.lag_s == 0.0
