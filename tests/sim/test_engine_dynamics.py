"""Engine dynamics (truth): exact first-order lag for any step size, dead time, slew
limit, per-engine dispersion, and the config section."""

import math

import numpy as np
import pytest

from gnc.config import ConfigError, VehicleConfig
from gnc.vehicle import engine_geometry
from sim.config import load_scenario
from sim.engines import Engines
from sim.run import engine_lags

GEOM = engine_geometry(VehicleConfig())
LIT = np.ones(8, bool)


def _fly(engines, commands, dt):
    return np.array([engines.step(c, LIT, k * dt, dt).throttle for k, c in
                     enumerate(commands)])


@pytest.mark.parametrize("dt", [0.01, 0.002, 0.037])
def test_lag_is_exact_for_any_step_against_the_analytic_step_response(dt):
    """A step 0.3 -> 0.8 at t = 0 through tau = 0.1 s: x(t) = 0.8 - 0.5 e^{-t/tau}. The
    thrust flown over each step must be that step's exact mean (the impulse is exact)."""
    tau = 0.1
    eng = Engines(GEOM, tau)
    eng.step(np.full(8, 0.3), LIT, 0.0, dt)  # settled on 0.3
    n = int(round(1.0 / dt))
    flown = _fly(eng, [np.full(8, 0.8)] * n, dt)[:, 0]
    t0 = np.arange(n) * dt
    exact_mean = 0.8 - 0.5 * tau / dt * (np.exp(-t0 / tau) - np.exp(-(t0 + dt) / tau))
    np.testing.assert_allclose(flown, exact_mean, rtol=0, atol=1e-12)
    # The state at the end equals the analytic response.
    assert eng.state[0] == pytest.approx(0.8 - 0.5 * math.exp(-n * dt / tau), abs=1e-12)


def test_dead_time_delays_by_whole_steps_and_holds_the_first_command():
    eng = Engines(GEOM, 0.0, delay_steps=3)
    cmds = [np.full(8, v) for v in (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)]
    flown = _fly(eng, cmds, 0.01)[:, 0]
    np.testing.assert_allclose(flown, [0.3, 0.3, 0.3, 0.3, 0.4, 0.5])


def test_slew_limit_bounds_the_rate():
    eng = Engines(GEOM, 0.0, rate_limit_per_s=2.0)
    flown = _fly(eng, [np.full(8, 0.2)] + [np.full(8, 1.0)] * 50, 0.01)[:, 0]
    assert np.abs(np.diff(flown)).max() <= 0.02 + 1e-12
    assert flown[-1] == pytest.approx(1.0)
    assert flown[20] == pytest.approx(0.2 + 20 * 0.02)


def test_a_failed_engine_has_the_same_dynamics_before_its_failure_mode_applies():
    from gnc.config import FailureConfig

    eng = Engines(GEOM, 0.05, failure=FailureConfig(engine=3, mode="partial", time_s=0.0,
                                                    efficiency=0.5))
    eng.step(np.full(8, 0.3), LIT, 0.0, 0.01)
    out = eng.step(np.full(8, 0.8), LIT, 0.01, 0.01)
    assert out.throttle[2] == pytest.approx(0.5 * out.throttle[0])


def test_per_engine_lags_are_dispersed_from_the_seed():
    scn = load_scenario(None, ["engine_dynamics.lag_s=0.05", "engine_dynamics.lag_spread=0.2"])
    a = engine_lags(scn.engine_dynamics, 8)
    assert np.unique(a).size == 8 and np.all(a > 0)
    assert np.array_equal(a, engine_lags(scn.engine_dynamics, 8))
    other = load_scenario(None, ["engine_dynamics.lag_s=0.05",
                                 "engine_dynamics.lag_spread=0.2", "engine_dynamics.seed=1"])
    assert not np.array_equal(a, engine_lags(other.engine_dynamics, 8))
    assert abs(np.mean(a) / 0.05 - 1.0) < 0.3


def test_config_section_and_the_moved_key():
    with pytest.raises(ConfigError, match="moved to engine_dynamics.lag_s"):
        load_scenario(None, ["vehicle.engine_lag_s=0.05"])
    with pytest.raises(ConfigError, match="multiple of 1 / sim.rate_hz"):
        load_scenario(None, ["engine_dynamics.delay_s=0.015"])
    with pytest.raises(ConfigError, match="engine_dynamics.lag_s"):
        load_scenario(None, ["engine_dynamics.lag_s=-1"])


# The lag is unknown to the flight software in every case (a nominal flight identifies
# nothing). Before the vertical descent ran at its own bandwidth, 0.15 s (1.04 m/s, 5.3 deg)
# and every lag with a 2 /s slew limit (0.62-0.95 m/s) did not land.
@pytest.mark.parametrize("sets", [["engine_dynamics.lag_s=0.05"],
                                  ["engine_dynamics.lag_s=0.15"],
                                  ["engine_dynamics.lag_s=0.15",
                                   "engine_dynamics.delay_s=0.02"],
                                  ["engine_dynamics.rate_limit_per_s=2"],
                                  ["engine_dynamics.lag_s=0.1",
                                   "engine_dynamics.rate_limit_per_s=2",
                                   "allocation.rate_limit_per_s=2"]])
def test_nominal_landing_with_engine_dynamics(sets):
    from sim.run import Simulation

    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["landed"], s
    assert not s["false_alarm"], s


def test_flight_software_models_the_slew_it_is_told():
    """Told the slew limit, the flight software bounds each step's throttles by it, and an
    engine it shuts ramps down at the limit (its thrust is allocated around) instead of
    dropping to zero; an engine lit from zero slews up from zero. The model matches the
    truth's slew limiter step for step."""
    from gnc.flight_software import FlightSoftware

    class _Stub:  # only the attributes _slew_bounds reads
        slew_per_step = 0.04

    fsw = _Stub()
    fsw._held = np.array([0.6, 0.6, 0.21, 0.0, 0.9, 0.02, 0.5, 0.5])
    lit = np.array([True, True, True, True, True, False, False, True])
    lo = np.where(lit, 0.2, 0.0)
    hi = np.where(lit, 1.0, 0.0)
    lo_r, hi_r, ramp = FlightSoftware._slew_bounds(fsw, lit, lo, hi)
    np.testing.assert_allclose(lo_r, [0.56, 0.56, 0.2, 0.04, 0.86, 0.0, 0.0, 0.46])
    np.testing.assert_allclose(hi_r, [0.64, 0.64, 0.25, 0.04, 0.94, 0.0, 0.0, 0.54])
    np.testing.assert_allclose(ramp, [0, 0, 0, 0, 0, 0.0, 0.46, 0])
    # The truth's limiter, stepped over the same flight-software step, lands inside.
    for cmd in (np.zeros(8), np.ones(8)):
        eng = Engines(GEOM, 0.0, rate_limit_per_s=2.0)
        eng.step(fsw._held.copy(), np.ones(8, bool), 0.0, 0.01)
        eng._slewed = fsw._held.copy()  # where the limiter is (a ramp included)
        eng.step(np.where(lit, cmd, 0.0), lit, 0.01, 0.01)
        thr = eng.step(np.where(lit, cmd, 0.0), lit, 0.02, 0.01).throttle
        flown = np.where(lit, np.clip(np.where(lit, np.clip(cmd, 0.2, 1.0), 0), lo_r, hi_r),
                         ramp)
        np.testing.assert_allclose(thr, flown, atol=1e-12)


def test_vertical_descent_runs_the_loop_at_its_own_bandwidth():
    from gnc.config import ControlConfig
    from gnc.control import AttitudeController

    cfg = ControlConfig(natural_frequency_radps=2.0, vd_natural_frequency_radps=1.5)
    assert ControlConfig().vd_natural_frequency_radps == 1.75
    c = AttitudeController(cfg, (1e5, 1e5, 1e5), 1e4)
    assert c.gains.kp == pytest.approx(4.0)
    c.use_vertical_descent_gains()
    assert c.gains.kp == pytest.approx(2.25)
    assert c.gains.kd == pytest.approx(2.0 * 0.8 * 1.5)
    assert c.gains.ki == pytest.approx(2.25 * 1.5 * 0.2)


def test_a_check_out_maneuver_identifies_the_lag_on_a_healthy_vehicle():
    """``adaptation.checkout_at_s``: the maneuver flown without a failure identifies the
    lag (and finds every engine healthy), and the loop compensates it from then on."""
    from sim.run import Simulation

    s = Simulation(load_scenario(None, ["engine_dynamics.lag_s=0.12",
                                        "adaptation.checkout_at_s=10"]),
                   history=False).run().summary
    assert s["landed"], s
    assert s["maneuvers"] == 1 and s["locked_out_engines"] == []
    assert abs(s["engine_lag_estimate_s"] - 0.12) < 0.01 * 0.12
    assert s["control_compensated_lag_s"] == pytest.approx(s["engine_lag_estimate_s"])
    assert not s["false_alarm"]
