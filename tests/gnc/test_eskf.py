"""The radar models and the error-state Kalman filter: geometry against closed forms,
Jacobians against finite differences, the filter against the strapdown reference, and
consistency (NEES, NIS) over seeded runs, including a filter told the wrong noise."""

import math

import numpy as np
import pytest

from gnc.eskf import BG, TH, ErrorStateKalmanFilter, FilterNoise, InitialSigma
from gnc.fastmath import dcm, from_rotvec, multiply
from gnc.navigation import StrapdownNavigator
from gnc.planet import PlanetModel
from gnc.radar_model import (
    ALTIMETER,
    RadarMeasurement,
    RadarModel,
    off_nadir_rad,
    range_and_jacobian,
    slant_range,
    unit_rows,
)

PLANET = PlanetModel.mars()
R0 = PLANET.site_radius_m


def test_slant_range_closed_forms():
    h = 1234.5
    p = np.array([R0 + h, 0.0, 0.0])
    assert slant_range(p, np.array([-1.0, 0.0, 0.0]), R0) == pytest.approx(h, rel=1e-12)
    # Over a very large sphere the ground is flat: range = h / cos(off-nadir).
    big = 1e12
    p_big = np.array([big + h, 0.0, 0.0])
    for ang in (0.1, 0.5, 1.0):
        u = np.array([-math.cos(ang), math.sin(ang), 0.0])
        assert slant_range(p_big, u, big) == pytest.approx(h / math.cos(ang), rel=1e-6)
        assert off_nadir_rad(p_big, u) == pytest.approx(ang, abs=1e-12)
    # Pointing up or past the limb: no return.
    assert math.isnan(slant_range(p, np.array([1.0, 0.0, 0.0]), R0))
    assert math.isnan(slant_range(p, np.array([0.0, 1.0, 0.0]), R0))


def _q(rotvec):
    return multiply((0.0, 0.0, 0.0, 1.0), from_rotvec(tuple(rotvec)))


def test_range_jacobian_matches_finite_differences():
    p = np.array([R0 + 800.0, 30.0, -20.0])
    q = _q([0.1, -0.2, 0.05])
    c = np.array(dcm(q))
    beam = unit_rows([[-0.9, 0.3, 0.2]])[0]
    offset = np.array([-3.0, 0.4, 0.1])
    rho, d_p, d_th = range_and_jacobian(p, c, beam, offset, R0)
    assert rho == pytest.approx(slant_range(p, c @ beam, R0))
    eps = 1.0  # the range is smooth on metres; smaller steps see its rounding (|p| ~ 3e6)
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = eps
        fd = (slant_range(p + dp, c @ beam, R0) - slant_range(p - dp, c @ beam, R0)) / (2 * eps)
        assert d_p[i] == pytest.approx(fd, rel=1e-6, abs=1e-8)
    e = 1e-5
    for i in range(3):
        dth = np.zeros(3)
        dth[i] = e

        def rng(sign, dth=dth):
            cq = np.array(dcm(multiply(q, from_rotvec(tuple(sign * dth)))))
            # The navigated point is fixed; the antenna moves with the attitude.
            return slant_range(p - c @ offset + cq @ offset, cq @ beam, R0)

        assert d_th[i] == pytest.approx((rng(1) - rng(-1)) / (2 * e), rel=1e-5, abs=1e-6)


def _filter(radar=None, noise=None, sigma=None, omega=(0.02, -0.03, 0.01)):
    noise = noise or FilterNoise(1e-4, 1e-6, 3e-3, 5e-6)
    sigma = sigma or InitialSigma(1.0, 0.1, 1e-3)
    r = np.array([R0 + 900.0, 10.0, 5.0])
    v = np.array([-40.0, 30.0, 2.0])
    return ErrorStateKalmanFilter(PLANET, [0.5, 0.2, -0.1], r, v, _q([0.2, -0.4, 0.1]),
                                  np.array(omega), noise, sigma, radar)


def _radar():
    return RadarModel(np.array([-3.0, 0.0, 0.0]), unit_rows([[-1, 0, 0], [-0.87, 0, 0.5]]),
                      unit_rows([[-0.94, 0.34, 0], [-0.77, 0, 0.64], [-0.77, 0, -0.64]]),
                      0.02, 0.1, 0.05, 1e-3, 0.1)


def test_velocimeter_row_matches_finite_differences():
    f = _filter(_radar())
    f.update(np.array([0.05, 0.0, 0.001]), np.array([2e-4, -3e-4, 1e-4]), 0.01)
    beam = f.radar.velocimeter_beams[1]

    def predict(g):
        c = np.array(dcm(g.core.q))
        return g._velocity_row(g.core.r + c @ g._offset, c, beam)

    y0, h = predict(f)
    # Perturb the nominal state along each error direction and difference the prediction.
    for idx, apply, eps in [
            (0, lambda g, e: setattr(g.core, "r", g.core.r + np.array([e, 0, 0])), 1e-2),
            (4, lambda g, e: setattr(g.core, "v", g.core.v + np.array([0, e, 0])), 1e-4),
            (6, lambda g, e: setattr(g.core, "q", multiply(g.core.q, from_rotvec((e, 0, 0)))),
             1e-7),
            (8, lambda g, e: setattr(g.core, "q", multiply(g.core.q, from_rotvec((0, 0, e)))),
             1e-7),
            (13, lambda g, e: setattr(g.core, "omega", g.core.omega - np.array([0, e, 0])),
             1e-6)]:
        vals = []
        for sgn in (1, -1):
            g = _filter(_radar())
            g.update(np.array([0.05, 0.0, 0.001]), np.array([2e-4, -3e-4, 1e-4]), 0.01)
            apply(g, sgn * eps)
            vals.append(predict(g)[0])
        assert h[idx] == pytest.approx((vals[0] - vals[1]) / (2 * eps), rel=1e-4, abs=1e-7), idx
    assert y0 == pytest.approx(predict(f)[0])
    assert h[BG].any() and h[TH].any()


def test_filter_without_aiding_is_the_strapdown_navigator():
    f = _filter()
    ref = StrapdownNavigator(PLANET, [0.5, 0.2, -0.1], np.array([R0 + 900.0, 10.0, 5.0]),
                             np.array([-40.0, 30.0, 2.0]), _q([0.2, -0.4, 0.1]),
                             np.array([0.02, -0.03, 0.01]))
    rng = np.random.default_rng(3)
    for _ in range(300):
        dv, dth = rng.normal(0, 0.05, 3), rng.normal(0, 1e-3, 3)
        f.update(dv, dth, 0.01)
        ref.update(dv, dth, 0.01)
    a, b = f.state(), ref.state()
    np.testing.assert_array_equal(a.r_m, b.r_m)
    np.testing.assert_array_equal(a.v_mps, b.v_mps)
    # Covariance grows and stays symmetric positive definite.
    assert np.allclose(f.P, f.P.T)
    assert np.linalg.eigvalsh(f.P[:15, :15]).min() > 0  # (no radar: no altimeter bias)
    assert f.P[0, 0] > 1.0


def test_update_pulls_toward_the_measured_range_and_refuses_outliers():
    f = _filter(_radar())
    c = np.array(dcm(f.core.q))
    p = f.core.r + c @ f._offset
    true_rho = slant_range(p, c @ f.radar.altimeter_beams[0], R0)
    f.on_radar(RadarMeasurement(ALTIMETER, 0.0, (0,), np.array([true_rho + 0.5])))
    p2 = f.core.r + np.array(dcm(f.core.q)) @ f._offset
    new_rho = slant_range(p2, np.array(dcm(f.core.q)) @ f.radar.altimeter_beams[0], R0)
    assert true_rho < new_rho + f.bias_altimeter_m < true_rho + 0.5
    assert f.updates[ALTIMETER] == 1
    f.on_radar(RadarMeasurement(ALTIMETER, 0.0, (0,), np.array([true_rho + 500.0])))
    assert f.refused[ALTIMETER] == 1 and f.updates[ALTIMETER] == 1


@pytest.fixture(scope="module")
def consistent_runs():
    from sim.nav_consistency import run_consistency

    return run_consistency(n_runs=100, seed=0)


def test_nees_and_nis_inside_their_95_percent_bounds(consistent_runs):
    r = consistent_runs
    assert r.nees.shape == (100, 300)
    assert r.fraction_inside("nees") >= 0.9
    assert r.fraction_inside("nis") >= 0.9
    assert 0.9 < r.average("nees") < 1.1
    assert 0.95 < r.average("nis") < 1.05


@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_a_filter_told_the_wrong_radar_noise_fails_the_check(scale):
    from sim.nav_consistency import run_consistency

    r = run_consistency(n_runs=30, seed=1, radar_noise_scale=scale)
    assert r.fraction_inside("nis") < 0.5
    assert r.fraction_inside("nees") < 0.5
