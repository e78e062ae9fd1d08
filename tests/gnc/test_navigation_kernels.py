"""The compiled strapdown step against the reference navigator (gnc.navigation)."""

import numpy as np

from gnc.navigation import StrapdownNavigator
from gnc.planet import PlanetModel


def _pair(rng):
    planet = PlanetModel(4.2828e13, 3.3962e6, 1.96e-3, 7.088e-5, 3.3962e6)
    r = np.array([3.3962e6 + rng.uniform(0, 5000.0), rng.normal() * 1e3, rng.normal() * 1e3])
    v = rng.normal(size=3) * 100.0
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w = rng.normal(size=3) * 0.1
    lever = np.array([0.4, 0.1, -0.2])
    return [StrapdownNavigator(planet, lever, r, v, tuple(q), w, compiled=c)
            for c in (False, True)]


def test_a_thousand_steps_equal_the_reference():
    rng = np.random.default_rng(4)
    for _ in range(5):
        ref, fast = _pair(rng)
        for _ in range(1000):
            dv = rng.normal(size=3) * 0.08
            dth = rng.normal(size=3) * 1e-3
            ref.update(dv, dth, 0.01)
            fast.update(dv, dth, 0.01)
        a, b = ref.state(), fast.state()
        np.testing.assert_allclose(b.r_m, a.r_m, rtol=1e-13)
        np.testing.assert_allclose(b.v_mps, a.v_mps, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(b.q, a.q, atol=1e-13)
        np.testing.assert_allclose(b.omega_radps, a.omega_radps, atol=1e-15)
        assert b.time_s == a.time_s


def test_the_compiled_centre_of_mass_state_equals_the_reference():
    """The same IMU-point state read out both ways: position, velocity (the lever arm's
    rotation term) and the rotation matrix."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        ref, fast = _pair(rng)
        fast.r, fast.v, fast.q, fast.omega = ref.r, ref.v, ref.q, rng.normal(size=3)
        ref.omega = fast.omega
        a, b = ref.state(), fast.state()
        np.testing.assert_allclose(b.dcm, a.dcm, rtol=0, atol=1e-15)
        np.testing.assert_allclose(b.r_m, a.r_m, rtol=1e-15)
        np.testing.assert_allclose(b.v_mps, a.v_mps, rtol=1e-13, atol=1e-13)
        assert not np.allclose(b.v_mps, ref.v)  # the lever arm term is there to check
