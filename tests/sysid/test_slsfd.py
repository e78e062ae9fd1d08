"""SLSFD against signals with known parameters."""

import warnings

import numpy as np
import pytest

from gnc.config import VehicleConfig
from gnc.vehicle import PlantModel, engine_geometry, reference_scales
from sysid import SLSFD, NoEstimate, RecursiveFourier, fit_error, harmonic_frequencies
from sysid.regressors import regressor

DT = 0.01
VEH = VehicleConfig()
GEOM = engine_geometry(VEH)
SCALES = reference_scales(VEH)
Q0 = PlantModel.nominal(8).effectiveness(GEOM)


def excitation(window_s, amp=0.05):
    """Throttles: 0.6 plus one distinct harmonic pair per engine (orthogonal inputs)."""
    t = np.arange(int(round(window_s / DT))) * DT
    freqs = harmonic_frequencies(window_s, 12.0, 2.0 / window_s)
    thr = np.full((t.size, 8), 0.6)
    for i in range(8):
        for f in freqs[i::8]:
            thr[:, i] += amp * np.sin(2 * np.pi * f * t + i)
    return t, thr, freqs


def outputs(thr, theta, bias, stuck=None):
    """True [C_x, C_my, C_mz]; a stuck engine flies full throttle whatever the command."""
    flown, gain = thr.copy(), np.array(theta, float)
    if stuck is not None:
        flown[:, stuck], gain[stuck] = 1.0, 1.0
    return np.array([regressor(f, Q0, SCALES) @ gain for f in flown]) + bias


def estimate(thr, z, freqs, noise=None):
    est = SLSFD(freqs, DT)
    for k in range(len(thr)):
        est.update(regressor(thr[k], Q0, SCALES), z[k] if noise is None else z[k] + noise[k])
    return est.solve()


CASES = {
    "nominal": (np.ones(8), None),
    "engine 3 lost": (np.r_[1, 1, 0, 1, 1, 1, 1, 1.0], None),
    "engine 8 at 50 %": (np.r_[1, 1, 1, 1, 1, 1, 1, 0.5], None),
    "engine 6 stuck": (np.r_[1, 1, 1, 1, 1, 0, 1, 1.0], 5),
}


@pytest.mark.parametrize("case", CASES)
def test_noise_free_recovers_every_parameter(case):
    theta, stuck = CASES[case]
    bias = np.array([0.03, -0.02, 0.01])
    t, thr, freqs = excitation(1.5)
    z = outputs(thr, theta, bias, stuck)
    res = estimate(thr, z, freqs)
    true_bias = bias.copy()
    if stuck is not None:  # a lit stuck engine's constant thrust is carried by the biases
        true_bias += Q0[:, stuck] / SCALES
    np.testing.assert_allclose(res.theta, theta, atol=1e-6)
    np.testing.assert_allclose(res.bias, true_bias, atol=1e-6)
    assert fit_error(res.theta_all, np.r_[theta, true_bias]) < 1e-6


def test_error_shrinks_with_window_and_standard_errors_match_scatter():
    theta, bias, sigma = CASES["engine 3 lost"][0], np.zeros(3), 0.02
    spreads = {}
    for window in (1.5, 4.0):
        t, thr, freqs = excitation(window)
        z = outputs(thr, theta, bias)
        draws, ses = [], []
        for seed in range(200):
            noise = np.random.default_rng(seed).normal(0, sigma, z.shape)
            r = estimate(thr, z, freqs, noise)
            draws.append(r.theta)
            ses.append(r.std_err)
        scatter = np.std(draws, axis=0)
        reported = np.mean(ses, axis=0)
        assert np.all(reported / scatter < 1.5) and np.all(scatter / reported < 1.5)
        spreads[window] = scatter.mean()
    assert spreads[4.0] < 0.8 * spreads[1.5]


def test_recursive_transform_equals_direct_dft():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(700, 4))
    freqs = harmonic_frequencies(7.0, 12.0)
    rf = RecursiveFourier(freqs, DT, (4,))
    for row in x:
        rf.update(row)
    k = np.arange(700)
    direct = np.exp(-2j * np.pi * freqs[:, None] * k[None, :] * DT) @ x
    np.testing.assert_allclose(rf.value, direct, rtol=1e-9, atol=1e-9 * np.abs(direct).max())


def test_non_finite_samples_are_refused_counted_and_harmless():
    theta = CASES["engine 8 at 50 %"][0]
    t, thr, freqs = excitation(1.5)
    z = outputs(thr, theta, np.zeros(3))
    est = SLSFD(freqs, DT)
    with pytest.warns(RuntimeWarning, match="refused"):
        for k in range(len(thr)):
            zk = z[k].copy()
            if k % 37 == 5:
                zk[1] = np.nan
            if k % 53 == 7:
                est.update(None, None)
                continue
            est.update(regressor(thr[k], Q0, SCALES), zk)
    r = est.solve()
    assert r.n_rejected > 5 and np.all(np.isfinite(r.theta))
    np.testing.assert_allclose(r.theta, theta, atol=0.05)


def test_no_excitation_reports_no_estimate_with_condition_number():
    freqs = harmonic_frequencies(1.5, 12.0, 2 / 1.5)
    est = SLSFD(freqs, DT)
    for k in range(150):  # all engines move together: the columns are collinear
        s = 0.6 + 0.05 * np.sin(2 * np.pi * freqs[0] * k * DT)
        est.update(regressor(np.full(8, s), Q0, SCALES), np.zeros(3))
    with pytest.raises(NoEstimate) as info:
        est.solve()
    assert info.value.condition_number > 1e6


def test_known_engine_lag_restores_the_fit():
    tau = 0.03
    theta = CASES["engine 3 lost"][0]
    t, thr, freqs = excitation(1.5)
    # The engines have flown the periodic maneuver for one period before the window (the
    # gain model is exact in periodic steady state; a start-up transient is not in it).
    a = 1 - np.exp(-DT / tau)
    lagged = np.empty_like(thr)
    state = thr[0].copy()
    for _rep in range(2):
        for k in range(len(t)):
            state = state + a * (thr[k] - state)
            lagged[k] = state
    z = outputs(lagged, theta, np.zeros(3))
    est = SLSFD(freqs, DT)
    for k in range(len(t)):
        est.update(regressor(thr[k], Q0, SCALES), z[k])
    plain = est.solve()
    w = 2 * np.pi * freqs
    # The discrete lag the data went through, as a complex gain per analysis frequency.
    gain = a / (1 - (1 - a) * np.exp(-1j * w * DT))
    fixed = est.solve(regressor_gain=gain)
    truth = np.r_[theta, np.zeros(3)]
    assert fit_error(plain.theta_all, truth) > 0.05
    assert fit_error(fixed.theta_all, truth) < 0.01


def test_fit_error_is_eq_23():
    assert fit_error(np.r_[np.ones(8), 0, 0, 0], np.r_[np.ones(7), 0, 0, 0, 0]) == \
        pytest.approx(np.sqrt(1 / 11))
    with pytest.raises(ValueError):
        fit_error(np.ones(3), np.ones(4))
    warnings.simplefilter("default")
