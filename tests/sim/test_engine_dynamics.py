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


# Measured and left for the engine-dynamics issue: lag 0.15 s (touchdown 1.04 m/s, 5.3
# deg) and a 2 /s slew limit with lag 0.05 s (0.63 m/s, 4.6 deg) do not land yet.
@pytest.mark.parametrize("sets", [["engine_dynamics.lag_s=0.05"],
                                  ["engine_dynamics.lag_s=0.1"],
                                  ["engine_dynamics.lag_s=0.05",
                                   "engine_dynamics.delay_s=0.02"]])
def test_nominal_landing_with_engine_dynamics(sets):
    from sim.run import Simulation

    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["landed"], s
