"""The IMU error model (sim.imu): the increments it reports against the model's formula
and the datasheet's statistics."""

import numpy as np
import pytest

from sim.config import imu_errors, load_scenario
from sim.imu import NOISE_BLOCK, Imu

ERRORS = imu_errors(load_scenario(None, ["imu.preset=ln200"]).imu)


def test_each_sample_is_the_error_model_with_one_draw_per_sample():
    """``dv = (1 + sf) dv_true + b dt + N sqrt(dt) n`` with a fresh standard normal per
    sample and axis from the unit's noise stream, over more samples than one noise block
    and across a change of the interval: the block draws are that stream."""
    imu = Imu(ERRORS, seed=3)
    _, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(3).spawn(2))
    rng = np.random.default_rng(1)
    e = ERRORS
    for k in range(NOISE_BLOCK * 2 + 100):
        dt = 0.01 if k < 1500 else 0.005
        dv_true, dth_true = rng.normal(size=3), rng.normal(size=3) * 1e-3
        dv, dth = imu.measure(dv_true, dth_true, dt)
        n = noise_rng.standard_normal(6)
        want_dv = (1.0 + imu.accel_sf) * dv_true + imu.accel_bias * dt \
            + e["accel_noise_mps2_rthz"] * np.sqrt(dt) * n[:3]
        want_dth = (1.0 + imu.gyro_sf) * dth_true + imu.gyro_bias * dt \
            + e["gyro_noise_radps_rthz"] * np.sqrt(dt) * n[3:]
        np.testing.assert_array_equal(dv, want_dv)
        np.testing.assert_array_equal(dth, want_dth)


def test_the_noise_and_bias_have_the_datasheet_statistics():
    """At rest (zero true increments) the increments' mean is the bias times the interval
    and their spread the noise density times sqrt(interval), per axis: 20 000 samples put
    the spread within 3 % and the mean within 4 standard errors."""
    imu = Imu(ERRORS, seed=9)
    dt, m = 0.01, 20_000
    zero = np.zeros(3)
    x = np.array([np.r_[imu.measure(zero, zero, dt)] for _ in range(m)])
    sigma = np.repeat([ERRORS["accel_noise_mps2_rthz"], ERRORS["gyro_noise_radps_rthz"]], 3) \
        * np.sqrt(dt)
    bias = np.r_[imu.accel_bias, imu.gyro_bias] * dt
    np.testing.assert_allclose(x.std(axis=0), sigma, rtol=0.03)
    assert (np.abs(x.mean(axis=0) - bias) < 4.0 * sigma / np.sqrt(m)).all()
    assert (np.abs(bias) > 4.0 * sigma / np.sqrt(m)).any()  # the bias is there to see


def test_a_perfect_imu_reports_the_truth_as_new_arrays():
    imu = Imu({k: 0.0 for k in ERRORS}, seed=0)
    dv_true, dth_true = np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3])
    dv, dth = imu.measure(dv_true, dth_true, 0.01)
    np.testing.assert_array_equal(dv, dv_true)
    np.testing.assert_array_equal(dth, dth_true)
    assert dv is not dv_true and dth is not dth_true


@pytest.mark.parametrize("seed", [0, 1])
def test_the_same_seed_gives_the_same_unit_and_noise(seed):
    a, b = Imu(ERRORS, seed=seed), Imu(ERRORS, seed=seed)
    x = np.ones(3)
    for _ in range(5):
        np.testing.assert_array_equal(np.r_[a.measure(x, x, 0.01)], np.r_[b.measure(x, x, 0.01)])
    c = Imu(ERRORS, seed=seed + 10)
    assert not np.array_equal(c.accel_bias, a.accel_bias)
