"""SLSFD fidelity: no bias leak with refused samples or a partial window, and standard
errors that hold under white and coloured (AR(1), phi = 0.9) residuals."""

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
