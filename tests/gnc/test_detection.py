"""The failure detector against CUSUM theory and on synthetic residuals with a known
change point."""

import math

import numpy as np
import pytest

from gnc.config import DetectionConfig, VehicleConfig
from gnc.detection import OracleDetector, ResidualDetector, cusum_step, lorden_threshold
from gnc.vehicle import PlantModel, engine_geometry, reference_scales
from sysid.regressors import AlignedSample


def run_lengths(m, h, mu, n_runs, rng, max_len=20000):
    """Samples to the first alarm of an LLR CUSUM (shift m) on N(mu, 1) data, per run."""
    g = np.zeros(n_runs)
    alarm = np.full(n_runs, max_len)
    alive = np.ones(n_runs, bool)
    for k in range(1, max_len + 1):
        g = cusum_step(g, rng.normal(mu, 1.0, n_runs), m)
        hit = alive & (g > h)
        alarm[hit] = k
        alive &= ~hit
        g[~alive] = 0.0
        if not alive.any():
            break
    return alarm


def siegmund_arl(mu, m, h):
    """Siegmund's approximation of a CUSUM's average run length (x units: reference m/2,
    threshold h/m), for N(mu, 1) data."""
    d = mu - 0.5 * m
    b = h / m + 1.166
    if abs(d) < 1e-12:
        return b * b
    return (math.exp(-2 * d * b) + 2 * d * b - 1) / (2 * d * d)


@pytest.mark.parametrize("m,h", [(1.0, 3.0), (2.0, 4.0)])
def test_cusum_run_lengths_match_siegmund_and_lordens_bound(m, h):
    rng = np.random.default_rng(1)
    arl0 = run_lengths(m, h, 0.0, 4000, rng).mean()
    arl1 = run_lengths(m, h, m, 4000, rng).mean()
    assert arl0 == pytest.approx(siegmund_arl(0.0, m, h), rel=0.1)
    assert arl1 == pytest.approx(siegmund_arl(m, m, h), rel=0.15)
    assert arl0 >= math.exp(h)  # Lorden: the threshold's false-alarm guarantee


def test_lorden_threshold_meets_the_stated_rate():
    h = lorden_threshold(16, 1e-6, 0.01)
    assert h == pytest.approx(math.log(16 / 0.01 / 1e-6))
    # 16 tests at 100 Hz, each with mean time to false alarm >= e^h samples: rate <= 1e-6/s.
    assert 16 / (math.exp(h) * 0.01) <= 1e-6 * (1 + 1e-12)


GEOM = engine_geometry(VehicleConfig())
SCALES = reference_scales(VehicleConfig())
Q0 = PlantModel.nominal(8).effectiveness(GEOM)
MASS = 46400.0
INERTIA = np.array([2.9e5, 3.6e5, 3.6e5])


def synthetic_flight(failed_engine, mode, efficiency, k0, n, sigma_m, rng, throttle=0.6):
    """Aligned samples of a vehicle whose moments and force are those of the true plant
    (IMU at the CoM, no rates), plus white noise of ``sigma_m`` on the non-dimensional
    moments; the failure starts at sample ``k0``."""
    thr = np.full(8, throttle)
    out = []
    for k in range(n):
        eff = np.ones(8)
        extra = np.zeros(3)
        if k >= k0:
            i = failed_engine - 1
            if mode == "loss":
                eff[i] = 0.0
            elif mode == "partial":
                eff[i] = efficiency
            else:  # stuck at full thrust
                eff[i] = 0.0
                extra = Q0[:, i] * 1.0
        wrench = Q0 @ (thr * eff) + extra
        noise = rng.normal(0.0, sigma_m, 2) * SCALES[1:]
        accel = np.array([wrench[0] / MASS, 0.0, 0.0])
        wdot = np.array([0.0, (wrench[1] + noise[0]) / INERTIA[1],
                         (wrench[2] + noise[1]) / INERTIA[2]])
        out.append(AlignedSample(accel, np.zeros(3), wdot, thr.copy()))
    return out


def detector(**kw):
    cfg = DetectionConfig(holdoff_s=0.0, lag_allowance_s=0.0, **kw)
    return ResidualDetector(cfg, Q0, SCALES, np.zeros(3), INERTIA, MASS, 0.01, np.ones(8))


def fly(det, samples):
    plant = PlantModel.nominal(8)
    for k, s in enumerate(samples):
        det.on_sample(s, k, plant, MASS)
        d = det.poll((k + 1) * 0.01)
        if d is not None:
            return k, d
    return None, None


@pytest.mark.parametrize("engine,mode,eff", [(3, "loss", 0.0), (6, "stuck", 0.0),
                                             (8, "partial", 0.5), (1, "partial", 0.7)])
def test_known_change_point_is_found_fast_and_isolated(engine, mode, eff):
    rng = np.random.default_rng(engine)
    k0 = 300
    det = detector(model_sigma_moment=0.02)
    k, d = fly(det, synthetic_flight(engine, mode, eff, k0, 600, 0.02, rng))
    assert k is not None and k >= k0, (k, d)
    # The alarm takes a sample or two; naming the engine, isolation_samples + 2 more.
    assert k - k0 <= det.cfg.isolation_samples + 2 + 3
    assert d.engine == engine
    assert d.mode == ("partial" if mode == "partial" else mode)


def test_no_false_alarm_on_noise_at_the_stated_rate():
    """20 000 samples of white noise as large as the stated sigma (so that the tuned shift
    is only ~1.5 sigma): the Lorden threshold (rate 1e-6/s) gives no alarm, while one for
    0.5/s alarms (the test is live)."""
    rng = np.random.default_rng(7)
    samples = synthetic_flight(1, "loss", 0.0, 10**9, 20000, 0.3, rng)
    k, _ = fly(detector(model_sigma_moment=0.3), samples)
    assert k is None
    k, _ = fly(detector(model_sigma_moment=0.3, false_alarm_rate_per_s=0.5), samples)
    assert k is not None


def test_the_oracle_announces_once_at_the_onset():
    o = OracleDetector((20.0,))
    assert o.poll(19.98) is None
    d = o.poll(20.0)
    assert d is not None and d.time_s == 20.0 and d.engine is None
    assert o.poll(20.02) is None


@pytest.mark.parametrize("compiled", [False, True])
def test_a_model_with_biases_sees_no_jump_at_steady_throttle(compiled):
    """The stencil's jump allowance compares predicted moments; the throttles ahead are
    predicted with the model's biases as the past ones are. Without them an estimated
    model's biases (0.02-0.03 here after an adaptation) read as a jump every sample and
    doubled the residual's sigma after a re-arm."""
    cfg = DetectionConfig(holdoff_s=0.0, lag_allowance_s=0.0)
    det = ResidualDetector(cfg, Q0, SCALES, np.zeros(3), INERTIA, MASS, 0.01, np.ones(8),
                           compiled=compiled)
    plant = PlantModel(np.ones(8), np.array([0.01, 0.03, -0.02]))
    thr = np.full(8, 0.6)
    wrench = plant.effectiveness(GEOM) @ thr + plant.bias * SCALES
    sample = AlignedSample(np.array([wrench[0] / MASS, 0.0, 0.0]), np.zeros(3),
                           np.r_[0.0, wrench[1:] / INERTIA[1:]], thr)
    seen = []
    orig = det._widen

    def spy(cols, t, cov, sig_f, sig_m, jump):
        seen.append(np.array(jump, float))
        return orig(cols, t, cov, sig_f, sig_m, jump)

    det._widen = spy
    for k in range(10):
        det.on_sample(sample, k, plant, MASS, ahead=(thr, thr))
        if compiled:  # one compiled call: the jump it widened with is in its output
            seen.append(det._out[4:6].copy())
    assert len(seen) == 10 and np.abs(np.array(seen)).max() < 1e-12


@pytest.mark.parametrize("compiled", [False, True])
def test_the_engine_model_carries_a_dead_time_and_each_engines_lag(compiled):
    """Commands varying every sample through a 30 ms dead time and lags of 0.03-0.07 s:
    with the identified model (``delay_s``, ``lag`` per engine) the residual is zero;
    without the dead time it is not."""
    from sysid.lag import engine_response

    rng = np.random.default_rng(3)
    cmds = rng.uniform(0.4, 0.9, (80, 8))
    lags = np.linspace(0.03, 0.07, 8)
    thrust = engine_response(cmds, lags, 0.01, 0.03)

    def residuals(delay_s):
        cfg = DetectionConfig(holdoff_s=0.0, lag_allowance_s=0.0)
        det = ResidualDetector(cfg, Q0, SCALES, np.zeros(3), INERTIA, MASS, 0.01,
                               np.ones(8), compiled=compiled)
        det.lag, det.delay_s = lags.copy(), delay_s
        plant = PlantModel.nominal(8)
        for k in range(len(cmds)):
            w = Q0 @ thrust[k]
            s = AlignedSample(np.array([w[0] / MASS, 0.0, 0.0]), np.zeros(3),
                              np.r_[0.0, w[1:] / INERTIA[1:]], cmds[k])
            det.on_sample(s, k, plant, MASS)
        return np.array([r for _, r, _, _ in det.buffer])

    assert np.abs(residuals(0.03)).max() < 1e-12
    assert np.abs(residuals(0.0)).max() > 1e-2


@pytest.mark.parametrize("compiled", [False, True])
def test_engines_each_with_its_own_lag_in_the_allowance_raise_no_alarm(compiled):
    """A differential throttle step (half the engines up, half down) through lags spread
    over 0.03-0.12 s, the flight software knowing none: every lag is inside the 0.15 s
    allowance, so no alarm. The common-lag dead zone alone (the engines' parts nearly
    cancel in their sum) alarmed on this; a real loss after it is still found."""
    from sysid.lag import engine_response

    n = 400
    cmds = np.full((n, 8), 0.6)
    cmds[100:, :4] = 0.95
    cmds[100:, 4:] = 0.25
    lags = np.array([0.03, 0.12, 0.05, 0.10, 0.11, 0.04, 0.09, 0.06])
    thrust = engine_response(cmds, lags, 0.01)
    thrust[300:, 1] = 0.0  # engine 2 lost at sample 300, long after the step settled
    rng = np.random.default_rng(2)
    cfg = DetectionConfig(holdoff_s=0.0, model_sigma_moment=0.02)
    det = ResidualDetector(cfg, Q0, SCALES, np.zeros(3), INERTIA, MASS, 0.01, np.ones(8),
                           compiled=compiled)
    plant = PlantModel.nominal(8)
    first = None
    for k in range(n):
        w = Q0 @ thrust[k]
        noise = rng.normal(0.0, 0.002, 2) * SCALES[1:]
        s = AlignedSample(np.array([w[0] / MASS, 0.0, 0.0]), np.zeros(3),
                          np.r_[0.0, (w[1:] + noise) / INERTIA[1:]], cmds[k])
        det.on_sample(s, k, plant, MASS)
        d = det.poll((k + 1) * 0.01)
        if d is not None and first is None:
            first = (k, d)
    assert first is not None and first[0] >= 300, first
    assert first[1].engine == 2 and first[1].mode == "loss"


@pytest.mark.parametrize("compiled", [False, True])
def test_an_engine_modelled_a_little_weak_is_not_read_as_stuck(compiled):
    """An adapted model reads engine 8 6 % weak at 0.7 throttle (within an LN-200 fit's
    error): a fixed offset along engine 8's stuck direction. Tuned to 30 % of the room to
    full, the stuck test integrated it into an alarm; tuned to the whole room (what
    sticking gains), 30 s pass without one, and engine 8 then sticking is found and named."""
    n, k_fail = 3200, 3000
    cmds = np.full(8, 0.7)
    model = PlantModel(np.r_[1, 1, 1, 1, 1, 1, 1, 0.94], np.zeros(3))
    rng = np.random.default_rng(5)
    det = ResidualDetector(DetectionConfig(holdoff_s=0.0, model_sigma_moment=0.02), Q0,
                           SCALES, np.zeros(3), INERTIA, MASS, 0.01, np.ones(8),
                           compiled=compiled)
    det.rearm(model, holdoff_s=0.0)
    first = None
    for k in range(n):
        thrust = cmds.copy()
        if k >= k_fail:
            thrust[7] = 1.0
        w = Q0 @ thrust
        noise = rng.normal(0.0, 0.01, 2) * SCALES[1:]
        s = AlignedSample(np.array([w[0] / MASS, 0.0, 0.0]), np.zeros(3),
                          np.r_[0.0, (w[1:] + noise) / INERTIA[1:]], cmds)
        det.on_sample(s, k, model, MASS)
        d = det.poll((k + 1) * 0.01)
        if d is not None and first is None:
            first = (k, d)
    assert first is not None and first[0] >= k_fail, first
    assert first[0] - k_fail < 20 and first[1].engine == 8 and first[1].mode == "stuck"


@pytest.mark.parametrize("compiled", [False, True])
def test_an_adapted_models_fixed_error_is_tracked_and_a_failure_still_found(compiled):
    """After an adaptation with an LN-200 the model may be off by 0.1-0.27 (engine 8 read
    20 % high, engine 2 10 % low here): a fixed offset that the CUSUM integrates into an alarm
    however the spread is widened (``baseline_time_s = 0``). Tracked as the residual's
    slow mean (3 s) it raises none in 30 s, and a 50 % loss of engine 5 afterwards is
    found in the usual few samples and named."""
    def fly(baseline_time_s):
        n, k_fail = 3200, 3000
        cmds = np.full(8, 0.6)
        model = PlantModel(np.r_[1.0, 0.9, 1, 1, 1, 1, 1, 1.2], np.zeros(3))
        cov = np.diag(np.r_[np.full(8, 0.05 ** 2), np.full(3, 0.01 ** 2)])
        rng = np.random.default_rng(5)
        cfg = DetectionConfig(holdoff_s=0.0, model_sigma_moment=0.02,
                              baseline_time_s=baseline_time_s)
        det = ResidualDetector(cfg, Q0, SCALES, np.zeros(3), INERTIA, MASS, 0.01,
                               np.ones(8), compiled=compiled)
        det.rearm(model, cov, holdoff_s=0.0)
        for k in range(n):
            eff = np.ones(8)
            if k >= k_fail:
                eff[4] = 0.5
            w = Q0 @ (cmds * eff)
            noise = rng.normal(0.0, 0.01, 2) * SCALES[1:]
            s = AlignedSample(np.array([w[0] / MASS, 0.0, 0.0]), np.zeros(3),
                              np.r_[0.0, (w[1:] + noise) / INERTIA[1:]], cmds)
            det.on_sample(s, k, model, MASS)
            d = det.poll((k + 1) * 0.01)
            if d is not None:
                return k - k_fail, d
        return None, None

    late, d = fly(3.0)
    assert late is not None and 0 <= late < 20, (late, d)
    assert d.engine == 5 and d.mode == "partial"
    early, _ = fly(0.0)
    assert early is not None and early < 0  # the untracked offset alarmed before the loss


def _lost_while_a_neighbour_steps_up(lost: int, stepper: int, lag_s: float, compiled: bool):
    """The first detection of: four engines lit (1, 4, 5, 8), ``lost`` at its floor (0.2)
    lost at 0.8 s as ``stepper`` steps from 0.3 to 0.75; every engine lagging ``lag_s``
    behind a 30 ms dead time (none if 0), the detector's model with no lag (none is
    identified yet)."""
    from sysid.lag import engine_response

    n, k0 = 150, 80
    cmds = np.zeros((n, 8))
    cmds[:, [0, 3, 4, 7]] = 0.45
    cmds[:, lost - 1] = 0.2
    cmds[:k0, stepper - 1], cmds[k0:, stepper - 1] = 0.3, 0.75
    thrust = engine_response(cmds, np.full(8, lag_s), 0.01, 0.03 if lag_s else 0.0)
    thrust[k0:, lost - 1] = 0.0
    det = ResidualDetector(DetectionConfig(), Q0, SCALES, np.zeros(3), INERTIA, MASS, 0.01,
                           np.ones(8), compiled=compiled)
    plant = PlantModel.nominal(8)
    for k in range(n):
        w = Q0 @ thrust[k]
        det.on_sample(AlignedSample(np.array([w[0] / MASS, 0.0, 0.0]), np.zeros(3),
                                    np.r_[0.0, w[1:] / INERTIA[1:]], cmds[k]), k, plant, MASS)
        d = det.poll(k * 0.01)
        if d is not None:
            return d
    return None


@pytest.mark.parametrize("lost, stepper", [(1, 8), (4, 5), (5, 4), (8, 1)])
@pytest.mark.parametrize("compiled", [False, True])
def test_an_engine_lost_at_its_floor_beside_a_lagging_neighbour_is_named(lost, stepper,
                                                                         compiled, monkeypatch):
    """A neighbour stepping up on engines lagging 0.15 s (the allowed lag) gives less than its
    command for a few samples, as a partial loss would: with the model's lag alone the
    isolation names it at a third of its thrust; with the engines' common lag fitted beside
    the failure (``ISOLATION_LAGS``) it names the lost engine. Without a lag it names the
    lost engine either way."""
    import gnc.detection as detection

    for lag_s in (0.0, 0.15):
        d = _lost_while_a_neighbour_steps_up(lost, stepper, lag_s, compiled)
        assert (d.engine, d.mode, d.efficiency) == (lost, "loss", 0.0)
    monkeypatch.setattr(detection, "ISOLATION_LAGS", (0.0,))
    assert _lost_while_a_neighbour_steps_up(lost, stepper, 0.0, compiled).engine == lost
    d = _lost_while_a_neighbour_steps_up(lost, stepper, 0.15, compiled)
    assert (d.engine, d.mode) == (stepper, "partial")
