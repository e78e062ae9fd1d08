"""The equations of motion against what physics says they conserve."""

import numpy as np
import pytest

from gnc.planet import PlanetModel
from sim.config import load_scenario
from sim.dynamics import (
    N_STATE,
    BodyParams,
    angular_momentum_inertial,
    gravity,
    potential,
    rk4_step,
)
from sim.run import initial_state

MU, RE, J2 = 4.282837e13, 3396190.0, 1.96045e-3


def _params(roll=0.0, inertia=(2.9e5, 3.6e5, 4.1e5)):
    return BodyParams(MU, RE, J2, tuple(np.array(inertia) / 46400.0), (0.5, 0.2, -0.1), roll)


def _state(r, v, w=(0, 0, 0)):
    s = np.zeros(N_STATE)
    s[0:3], s[3:6], s[6:10], s[10:13], s[13] = r, v, (0, 0, 0, 1), w, 46400.0
    return s


def test_gravity_is_minus_gradient_of_potential_and_matches_flight_model():
    r = np.array([2.1e6, -1.7e6, 2.2e6])
    g = np.array(gravity(*r, MU, RE, J2))
    h = 1.0
    grad = [(potential(r + h * e, MU, RE, J2) - potential(r - h * e, MU, RE, J2)) / (2 * h)
            for e in np.eye(3)]
    np.testing.assert_allclose(g, -np.array(grad), rtol=1e-7)
    fsw = PlanetModel(MU, RE, J2, 0.0, RE).gravity(r)
    np.testing.assert_allclose(g, fsw, rtol=1e-13)


def test_thrust_free_flight_conserves_energy_and_polar_angular_momentum():
    # An inclined orbit under J2: specific energy and h_z are the invariants.
    r0 = np.array([RE + 50e3, 0.0, 0.0])
    v0 = np.array([0.0, 3000.0, 1500.0])
    s = _state(r0, v0)
    p = _params()
    energy = lambda s: 0.5 * s[3:6] @ s[3:6] + potential(s[0:3], MU, RE, J2)  # noqa: E731
    hz = lambda s: np.cross(s[0:3], s[3:6])[2]  # noqa: E731
    e0, h0 = energy(s), hz(s)
    for _ in range(3000):
        s = rk4_step(s, 0.1, (0, 0, 0), (0, 0, 0), 0.0, p)
    assert abs(energy(s) - e0) / abs(e0) < 1e-10
    assert abs(hz(s) - h0) / abs(h0) < 1e-10
    # and the J2 term really acted: h_x is not conserved
    assert abs(np.cross(s[0:3], s[3:6])[0] - np.cross(r0, v0)[0]) > 1.0


def test_torque_free_tumbling_conserves_angular_momentum_and_energy():
    p = _params()
    s = _state((RE + 1e5, 0, 0), (0, 3400, 0), w=(0.3, -0.8, 0.5))
    inertia = np.asarray(p.inertia_per_kg) * s[13]
    h0 = angular_momentum_inertial(s, p)
    t0 = 0.5 * s[10:13] @ (inertia * s[10:13])
    for _ in range(2000):
        s = rk4_step(s, 0.01, (0, 0, 0), (0, 0, 0), 0.0, p)
    np.testing.assert_allclose(angular_momentum_inertial(s, p), h0, rtol=1e-9, atol=1e-6)
    assert abs(0.5 * s[10:13] @ (inertia * s[10:13]) - t0) / t0 < 1e-9
    assert not np.allclose(s[10:13], (0.3, -0.8, 0.5), atol=1e-2)  # it does tumble


def test_rk4_converges_at_fourth_order():
    p = _params()
    s0 = _state((RE + 1e4, 0, 0), (0, 3500, 0), w=(0.2, 0.5, -0.3))
    force, moment, mdot = (3e5, 1e4, -2e4), (0.0, 2e4, -1e4), 100.0

    def fly(dt):
        s = s0.copy()
        for _ in range(int(round(2.0 / dt))):
            s = rk4_step(s, dt, force, moment, mdot, p)
        return s

    ref = fly(0.00125)
    errs = [np.linalg.norm(fly(dt)[10:13] - ref[10:13]) for dt in (0.04, 0.02)]
    assert 12.0 < errs[0] / errs[1] < 20.0  # 2^4 = 16


def test_imu_increments_are_specific_force_at_the_imu():
    # Constant body force, no rotation: dv = F/m dt exactly (gravity is not sensed).
    p = _params()
    s = _state((RE + 1e4, 0, 0), (0, 3500, 0))
    out = rk4_step(s, 0.01, (4e5, 0, 0), (0, 0, 0), 0.0, p)
    np.testing.assert_allclose(out[14:17], [4e5 / 46400 * 0.01, 0, 0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("fpa_deg", [-19.9, -60.0])
def test_initial_state_matches_the_planet_relative_spec(fpa_deg):
    scn = load_scenario(None, [f"initial.flight_path_angle_deg={fpa_deg}"])
    init = initial_state(scn)
    pl = PlanetModel(MU, RE, J2, scn.planet.rotation_radps, RE - 2341)
    v_rel = pl.relative_velocity(init.r_m, init.v_mps)
    up = init.r_m / np.linalg.norm(init.r_m)
    assert np.linalg.norm(v_rel) == pytest.approx(471.0)
    assert np.degrees(np.arcsin(v_rel @ up / 471.0)) == pytest.approx(fpa_deg)
    assert pl.altitude(init.r_m) == pytest.approx(3559.0 + 2341.0)
