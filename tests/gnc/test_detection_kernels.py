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


@pytest.mark.parametrize("lag_allowance_s, baseline_time_s", [(0.15, 2.0), (0.0, 0.0)])
def test_a_sample_stream_through_the_compiled_detector_is_the_reference_one(
        lag_allowance_s, baseline_time_s):
    """The whole per-sample path, sample by sample, on a stream that visits every branch:
    the hold-off, the test, an alarm and its isolation (an engine's thrust lost from sample
    250), a re-arm on a model with a covariance, a lag model and a dead time set mid-stream,
    a phase change's hold-off and a suspension. Statistic, CUSUMs, change points, the
    isolation buffer and the detections the same either way."""
    from gnc.config import DetectionConfig, VehicleConfig
    from gnc.vehicle import PlantModel, engine_geometry, reference_scales
    from sysid.regressors import AlignedSample

    veh = VehicleConfig()
    geom = engine_geometry(veh)
    cfg = DetectionConfig(lag_allowance_s=lag_allowance_s, baseline_time_s=baseline_time_s)
    args = (cfg, PlantModel.nominal(geom.n).effectiveness(geom), reference_scales(veh),
            veh.imu_position_m, veh.inertia_full_kgm2, veh.mass_kg, 0.01, geom.throttle_max,
            1e-4, 1e-5)
    ref_det, fast_det = (ref.ResidualDetector(*args, compiled=c) for c in (False, True))
    plant = PlantModel.nominal(geom.n)
    q = plant.effectiveness(geom)
    rng = np.random.default_rng(5)
    held = [rng.uniform(0.4, 0.9, geom.n) for _ in range(3)]
    found = {False: [], True: []}
    for k in range(700):
        thr = held[0]
        true_thr = thr.copy()
        if 250 <= k < 400:
            true_thr[2] = 0.0  # engine 3 lost: the alarm and its isolation
        mass = veh.mass_kg - 5.0 * k
        f = q @ true_thr
        inertia = np.asarray(veh.inertia_full_kgm2)
        sample = AlignedSample(np.array([f[0] / mass, 0.0, 0.0]) + rng.normal(0, 1e-3, 3),
                               rng.normal(0, 1e-3, 3),
                               np.array([0.0, f[1] / inertia[1], f[2] / inertia[2]])
                               + rng.normal(0, 1e-3, 3), thr)
        cov = np.diag(rng.uniform(1e-6, 1e-4, geom.n + 3))
        for det in (ref_det, fast_det):
            if k == 420:
                det.rearm(plant, cov=cov, holdoff_s=0.2)
            if k == 480:
                det.lag = np.linspace(0.02, 0.09, geom.n)
            if k == 520:
                det.delay_s = 0.015
            if k == 560:
                det.hold_off()
            det.suspended = 600 <= k < 640
            det.on_sample(sample, k, plant, mass, ahead=held[1:])
            d = det.poll(k * 0.01)
            if d is not None:
                found[det is fast_det].append((d.time_s, d.engine, d.mode))
                det.rearm(plant)
        assert fast_det.statistic == pytest.approx(ref_det.statistic, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(fast_det.g, ref_det.g, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(fast_det.start, ref_det.start)
        assert fast_det.count == ref_det.count
        assert len(fast_det.buffer) == len(ref_det.buffer)
        if ref_det.buffer:
            (ka, ra, ta, sa), (kb, rb, tb, sb) = ref_det.buffer[-1], fast_det.buffer[-1]
            assert ka == kb
            np.testing.assert_allclose(rb, ra, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(tb, ta, rtol=1e-12)
            np.testing.assert_allclose(sb, sa, rtol=1e-12)
        held = held[1:] + [np.clip(held[-1] + rng.normal(0, 0.02, geom.n), 0.4, 0.9)]
    assert found[True] == found[False]
    assert any(e == 3 and m == "loss" for _, e, m in found[False])  # the alarm was reached
    assert ref_det.max_statistic > ref_det.threshold


def test_the_compiled_detectors_arrays_are_views_of_what_its_kernel_reads():
    """The compiled detector hands its kernel two packed arrays (constants, float state);
    its named arrays must be views of them, with the values they were built with, so that
    what the Python side writes in place (a CUSUM reset, a baseline cleared) is what the
    kernel reads next."""
    from gnc.config import DetectionConfig, VehicleConfig
    from gnc.vehicle import PlantModel, engine_geometry, reference_scales

    veh = VehicleConfig()
    geom = engine_geometry(veh)
    args = (DetectionConfig(), PlantModel.nominal(geom.n).effectiveness(geom),
            reference_scales(veh), veh.imu_position_m, veh.inertia_full_kgm2, veh.mass_kg,
            0.01, geom.throttle_max, 1e-4, 1e-5)
    plain, packed = (ref.ResidualDetector(*args, compiled=c) for c in (False, True))
    for name, base in (("cols", "_params"), ("inertia_per_kg", "_params"), ("rho", "_params"),
                       ("scales", "_params"), ("_consts", "_params"), ("tmax", "_params"),
                       ("_filt", "_state"), ("_hist", "_state"), ("_baseline", "_state"),
                       ("g", "_state"), ("_out", "_state")):
        assert np.shares_memory(getattr(packed, name), getattr(packed, base)), name
        np.testing.assert_array_equal(getattr(packed, name), getattr(plain, name))
    packed.g[1, 3] = 7.0
    assert 7.0 in packed._state
