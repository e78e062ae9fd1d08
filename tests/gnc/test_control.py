"""The attitude controller's engine-lag compensation: the discrete lead against its
continuous transfer function, and the loop margins it buys (python-control)."""

import cmath
import math
from dataclasses import replace

import numpy as np
import pytest

from gnc.config import ControlConfig
from gnc.control import AttitudeController
from gnc.linear.loops import LoopSpec, unit_loop
from gnc.linear.margins import margins
from gnc.linear.operating_point import Setup


def _response(ctrl, f_hz, n_periods=20):
    """Gain and phase of the lead at ``f_hz`` from a driven sinusoid (steady state)."""
    dt = ctrl.dt
    n = int(round(n_periods / f_hz / dt))
    t = np.arange(n) * dt
    x = np.sin(2 * math.pi * f_hz * t)
    y = np.array([ctrl._lead(np.array([0.0, xi, 0.0]))[1] for xi in x])
    half = n // 2  # drop the start-up transient
    basis = np.exp(-2j * math.pi * f_hz * t[half:])
    return complex(y[half:] @ basis) / complex(x[half:] @ basis)


@pytest.mark.parametrize("tau", [0.05, 0.1, 0.15])
def test_lead_matches_its_transfer_function(tau):
    ctrl = AttitudeController(ControlConfig(), [2.9e5, 3.6e5, 3.6e5], 46400.0)
    ctrl.set_engine_lag(tau)
    r = ctrl.lead_ratio
    for f in (0.2, 0.5, 1.0):
        s = 2j * math.pi * f
        want = (tau * s + 1) / (r * tau * s + 1)
        got = _response(ctrl, f)
        # Tustin warps frequency by (2/dt) tan(w dt / 2): 0.3 % at 1 Hz and 50 Hz.
        assert abs(got) == pytest.approx(abs(want), rel=0.01)
        assert cmath.phase(got) == pytest.approx(cmath.phase(want), abs=0.01)


def test_no_lag_no_compensation_and_bad_lag_refused():
    ctrl = AttitudeController(ControlConfig(), [2.9e5, 3.6e5, 3.6e5], 46400.0)
    a = np.array([0.0, 0.3, -0.2])
    np.testing.assert_array_equal(ctrl._lead(a), a)
    with pytest.raises(ValueError, match="lag_s"):
        ctrl.set_engine_lag(float("nan"))


@pytest.mark.parametrize("lag", [0.05, 0.1, 0.15])
def test_compensation_keeps_45_degrees_where_the_plain_loop_loses_it(lag):
    compensated = LoopSpec.from_setup(Setup(), engine_lag_s=lag)
    plain = replace(compensated, compensated_lag_s=0.0)
    pm_c = margins(unit_loop(compensated))["phase_margin_deg"]
    pm_p = margins(unit_loop(plain))["phase_margin_deg"]
    assert pm_c >= 55.0
    assert pm_p < pm_c - 0.5 * math.degrees(math.atan(3.2 * lag))
    if lag >= 0.15:
        assert pm_p < 45.0  # the uncompensated loop misses the requirement


def test_integral_does_not_wind_up_on_an_axis_the_allocation_missed():
    """Conditional integration: with pitch reported unmet, a pitch error of the integral's
    own sign no longer grows it; yaw integrates as before, and pitch resumes once met."""
    from gnc.config import ControlConfig
    from gnc.control import AttitudeController

    c = AttitudeController(ControlConfig(), (1e5, 1e5, 1e5), 1e4)
    d = np.array([np.cos(0.05), np.sin(0.05) * np.sqrt(0.5), np.sin(0.05) * np.sqrt(0.5)])
    for _ in range(5):
        c.moment_command(d, np.eye(3), np.zeros(3), 1e4)
    held = c.integral.copy()
    assert held[1] != 0.0 and held[2] != 0.0
    c.saturated = np.array([False, True, False])
    for _ in range(5):
        c.moment_command(d, np.eye(3), np.zeros(3), 1e4)
    assert c.integral[1] == held[1]
    assert abs(c.integral[2]) > abs(held[2])
    c.saturated = np.zeros(3, bool)
    c.moment_command(d, np.eye(3), np.zeros(3), 1e4)
    assert abs(c.integral[1]) > abs(held[1])


def test_compiled_controller_is_the_reference_step_by_step():
    """Random directions, attitudes and rates; the integral's anti-windup, the rate
    feed-forward limit, the lead on and off, a reset and a non-finite input on the way."""
    from scipy.spatial.transform import Rotation

    from gnc.config import ControlConfig

    rng = np.random.default_rng(4)
    inertia, mass = np.array([2.9e5, 3.6e5, 3.6e5]), 46400.0
    ref, fast = (AttitudeController(ControlConfig(), inertia, mass, compiled=c)
                 for c in (False, True))
    direction = np.array([1.0, 0.0, 0.0])
    for k in range(400):
        direction = direction + rng.normal(0, 0.02 if k % 50 else 0.5, 3)
        direction /= np.linalg.norm(direction)
        dcm = Rotation.from_rotvec(rng.normal(0, 0.2, 3)).as_matrix()
        omega = rng.normal(0, 0.05, 3)
        if k == 100:
            for c in (ref, fast):
                c.set_engine_lag(0.05)
        if k == 250:
            for c in (ref, fast):
                c.reset_integrator()
                c.set_engine_lag(0.0)
        sat = None if k % 7 == 0 else rng.random(3) < 0.3
        ref.saturated = fast.saturated = sat
        if k == 300:
            omega = np.array([0.0, np.nan, 0.0])
        m_ref = ref.moment_command(direction, dcm, omega, mass - 10.0 * k)
        m_fast = fast.moment_command(direction, dcm, omega, mass - 10.0 * k)
        np.testing.assert_allclose(m_fast, m_ref, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(fast.integral, ref.integral, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(fast.last_error, ref.last_error, rtol=1e-12,
                                   atol=1e-15)
    assert np.abs(ref.integral).max() > 1e-3  # the integral was exercised


@pytest.mark.parametrize("compiled", [False, True])
def test_the_lead_does_not_amplify_the_rate_feed_forward(compiled):
    """A guidance direction that jitters by a hundredth of a degree each step (a navigated
    velocity's noise in the vertical descent's direction) is differentiated by the
    feed-forward; with a lag compensated the moment it commands is no more than the
    uncompensated loop's (the feed-forward smoothed before the lead), not the lead's four
    times that at the Nyquist rate (measured: through the lead, 100 kN m flipping sign each
    step on the four-engine descent, which then climbed)."""
    inertia, mass = np.array([2.9e5, 3.6e5, 3.6e5]), 46400.0
    dcm, omega = np.eye(3), np.zeros(3)
    jitter = []
    for lag_s in (0.0, 0.1):
        ctrl = AttitudeController(ControlConfig(), inertia, mass, compiled=compiled)
        ctrl.use_vertical_descent_gains()
        ctrl.set_engine_lag(lag_s)
        out = []
        for k in range(200):
            tilt = math.radians(0.01) * (1 if k % 2 else -1)
            out.append(ctrl.moment_command(np.array([math.cos(tilt), math.sin(tilt), 0.0]),
                                           dcm, omega, mass)[2])
        jitter.append(np.abs(np.diff(out[100:])).mean())
    plain, compensated = jitter
    assert plain > 1e3  # N m: the feed-forward's answer to the jitter is there at all
    assert 0.3 * plain < compensated <= plain
