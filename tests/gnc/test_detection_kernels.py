"""The compiled detector arithmetic against its numpy reference (gnc.detection)."""

import numpy as np
import pytest

from gnc import detection as ref
from gnc import detection_kernels as fast


def _case(rng, n=8, with_cov=True):
    cols = rng.normal(size=(3, n))
    thr = rng.uniform(0.0, 1.0, n)
    eff = rng.uniform(0.3, 1.0, n)
    slow = thr + rng.normal(scale=0.05, size=n)
    r = rng.normal(size=3)
    sig_m = rng.uniform(0.1, 2.0, 2)
    jump = rng.uniform(0.0, 1.0, 2)
    if with_cov:
        a = rng.normal(size=(n + 3, n + 3)) * 1e-2
        cov = a @ a.T
    else:
        cov = np.zeros((0, 0))
    g = np.where(rng.random((2, n)) < 0.4, 0.0, rng.uniform(0.0, 10.0, (2, n)))
    start = rng.integers(0, 100, (2, n))
    return cols, thr, eff, slow, r, sig_m, jump, cov, g, start


@pytest.mark.parametrize("with_cov", [True, False])
def test_widen_equals_the_reference(with_cov):
    rng = np.random.default_rng(1)
    for _ in range(200):
        cols, thr, _, _, _, sig_m, jump, cov, _, _ = _case(rng, with_cov=with_cov)
        sf_r, sm_r = ref.widen_sigmas(cols, thr, cov, 0.7, sig_m, jump)
        sf_c, sm_c = fast.widen_sigmas(cols, thr, cov, 0.7, sig_m, jump)
        assert sf_c == pytest.approx(sf_r, rel=1e-12)
        np.testing.assert_allclose(sm_c, sm_r, rtol=1e-12)


def test_cusum_update_equals_the_reference():
    rng = np.random.default_rng(2)
    for k in range(300):
        cols, thr, eff, slow, r, sig_m, _, _, g, start = _case(rng, n=int(rng.integers(4, 9)))
        if k % 3 == 0:
            slow = thr.copy()  # no lag nuisance: the dead zone is off
        g_r, s_r, g_c, s_c = g.copy(), start.copy(), g.copy(), start.copy()
        stat_r = ref.cusum_update(cols, thr, eff, slow, r * 5, sig_m, 0.3, np.ones(len(thr)),
                                  g_r, s_r, 1000 + k)
        stat_c = fast.cusum_update(cols, thr, eff, slow, r * 5, sig_m, 0.3,
                                   np.ones(len(thr)), g_c, s_c, 1000 + k)
        np.testing.assert_allclose(g_c, g_r, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(s_c, s_r)
        assert stat_c == pytest.approx(stat_r, rel=1e-12)
        assert stat_r == g_r.max()


def test_a_detected_failure_is_the_same_either_way():
    """A whole flight with the residual detector: the detection (time, engine, mode) and
    the landing are the same with the compiled arithmetic as with the reference."""
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.engine=6", "failure.mode=stuck", "imu.preset=ln200"]
    runs = [Simulation(load_scenario(None, sets + [f"sim.compiled={c}"]), history=False).run()
            .summary for c in ("false", "true")]
    assert runs[0]["detected_engine"] == 6 and runs[0]["detected_mode"] == "stuck"
    for key in ("detection_time_s", "detected_engine", "detected_mode", "landed"):
        assert runs[0][key] == runs[1][key], key
    assert runs[1]["detection_max_statistic"] == pytest.approx(
        runs[0]["detection_max_statistic"], rel=1e-9)
    assert runs[1]["touchdown_speed_mps"] == pytest.approx(runs[0]["touchdown_speed_mps"],
                                                           rel=1e-9)
