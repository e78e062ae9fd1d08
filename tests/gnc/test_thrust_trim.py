import math

import pytest

from gnc.thrust_trim import TRIM_LIMIT, TurnThrustTrim


def _fly(trim, key, measured, expected, steps, samples=2, dt=0.01):
    """``steps`` flight-software steps of ``samples`` IMU samples each, the accelerometer
    reading ``measured`` [m/s^2] along body +x for a modelled ``expected``."""
    out = []
    for _ in range(steps):
        out.append(trim.update(key))
        trim.flown(expected)
        for _ in range(samples):
            trim.on_imu(measured * dt, dt)
    return out


def test_the_scale_is_a_first_order_lag_of_the_measured_over_the_modelled_acceleration():
    """The engines give 0.982 of the model's 9.5 m/s^2, read every 0.02 s with tau 1 s:
    the scale after n closed intervals is 1 + (0.982 - 1)(1 - (1 - 0.02)^n)."""
    trim, key = TurnThrustTrim(1.0), object()
    scales = _fly(trim, key, 0.982 * 9.5, 9.5, 200)
    for n, s in enumerate(scales):
        # The first update meets the key (no interval to close), each later one closes one.
        assert s == pytest.approx(1.0 + (0.982 - 1.0) * (1.0 - 0.98 ** n), rel=1e-12)
    assert scales[-1] == pytest.approx(0.982, abs=1e-3)


def test_a_new_model_restarts_at_one_and_steps_not_to_learn_from_leave_it():
    trim, a, b = TurnThrustTrim(0.5), object(), object()
    _fly(trim, a, 1.03 * 9.0, 9.0, 100)
    learned = trim.update(a)
    assert learned == pytest.approx(1.03, abs=1e-3)
    # A step not to learn from (a maneuver, an unmet axis): the interval it flew is skipped.
    trim.flown(None)
    trim.on_imu(0.5 * 9.0 * 0.01, 0.01)
    assert trim.update(a) == learned
    # Engines shut (nothing modelled), a corrupt sample: skipped too.
    trim.flown(0.0)
    trim.on_imu(0.3, 0.01)
    assert trim.update(a) == learned
    trim.flown(9.0)
    trim.on_imu(math.nan, 0.01)
    assert trim.update(a) == learned
    assert trim.update(b) == 1.0  # another model: what was learned was the old one's


def test_the_scale_stays_within_its_limit_and_off_is_one():
    trim = TurnThrustTrim(0.1)
    assert _fly(trim, None, 0.5 * 9.0, 9.0, 100)[-1] == pytest.approx(1.0 - TRIM_LIMIT)
    assert _fly(trim, None, 2.0 * 9.0, 9.0, 100)[-1] == pytest.approx(1.0 + TRIM_LIMIT)
    off = TurnThrustTrim(0.0)
    assert set(_fly(off, None, 0.9 * 9.0, 9.0, 50)) == {1.0}


def test_guidance_predicts_with_the_scaled_thrust(nominal_fsw):
    """The turn's predictor flies the model's thrust times the scale: a scale of 0.98 asks
    for the throttle the model would ask of 0.98 of its thrust, and the command stays in
    the model's units."""
    import numpy as np

    g = nominal_fsw.guidance
    nav = nominal_fsw.nav.state()
    mass, isp = nominal_fsw.mass_kg, 320.0
    h = g.planet.altitude(nav.r_m)
    v_rel = g.planet.relative_velocity(nav.r_m, nav.v_mps)
    thr = np.linspace(0.4, 0.8, 9)
    full = 8e5
    scaled = g._turn_miss(nav, mass, full, isp, v_rel, h, 2.5, 0.98)(thr)
    # The flow stays the model's: the same miss as a model of 0.98 of the thrust and the
    # model's flow (isp scaled up to keep it).
    model = g._turn_miss(nav, mass, 0.98 * full, isp * 0.98, v_rel, h, 2.5)(thr)
    assert np.allclose(scaled, model, rtol=1e-12, atol=1e-9)
    g.thrust_scale = 0.98
    a = g.command(nav, mass, full, isp)
    g2 = type(g)(g.cfg, g.planet, g.normal0)
    b = g2.command(nav, mass, full, isp)
    assert a.throttle > b.throttle
    assert a.thrust_n == pytest.approx(a.throttle * full, rel=1e-12)


def test_a_healthy_flight_flies_as_it_did_without_the_trims():
    """No failure, an LN-200 (whose accelerometer reads the design model's thrust a little
    off): the trims learn only on an estimate and near the ceiling, so the flight is the
    one flown with both off, to the bit."""
    import json

    from sim.config import load_scenario
    from sim.run import Simulation

    base = ["imu.preset=ln200", "imu.seed=3"]
    off = ["guidance.gt_thrust_trim_time_s=0", "guidance.gt_ceiling_trim_time_s=0"]
    on = Simulation(load_scenario(None, base), history=False).run().summary
    ref = Simulation(load_scenario(None, base + off), history=False).run().summary
    assert on["landed"] and on["ceiling_trims"] == 0
    assert json.dumps(on, sort_keys=True, default=str) == json.dumps(ref, sort_keys=True,
                                                                     default=str)
