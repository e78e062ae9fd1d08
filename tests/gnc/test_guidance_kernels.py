"""The compiled gravity-turn predictor against its numpy reference (gnc.guidance)."""

import numpy as np
import pytest

from gnc.guidance import predict_gate_miss
from gnc.guidance_kernels import predict_gate_miss as fast


def test_predictor_equals_the_reference():
    rng = np.random.default_rng(3)
    for _ in range(100):
        thr = np.sort(rng.uniform(0.3, 1.0, int(rng.integers(1, 10))))
        args = (rng.uniform(5.0, 150.0), rng.uniform(0.0, 1.4), rng.uniform(0.0, 2000.0),
                rng.uniform(2.5e4, 4.6e4), 8e5, 8e5 / (325 * 9.81), 3.71, 3.39e6,
                rng.uniform(1.0, 4.0))
        ref = predict_gate_miss(thr, *args)
        got = fast(thr, *args)
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-9)
        assert np.isfinite(got).all()


def test_both_regimes_are_exercised():
    """A miss of each sign (too little thrust reaches the gate fast, too much stops above
    it), continuous through the root, in both paths."""
    thr = np.linspace(0.3, 1.0, 15)
    args = (80.0, 0.5, 1500.0, 4.0e4, 4e5, 4e5 / (325 * 9.81), 3.71, 3.39e6, 2.5)
    ref, got = predict_gate_miss(thr, *args), fast(thr, *args)
    assert ref[0] > 0 > ref[-1]
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-9)


def test_the_turns_kinematics_and_direction_equal_the_reference():
    """Random states about Mars, both signs of the cross-range and the tilt limit active
    and not: local up, relative velocity, height and the turn's direction the same as the
    plain guidance code's, and the direction a unit vector."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance, local_frame
    from gnc.guidance_kernels import kinematics, turn_direction
    from gnc.planet import PlanetModel

    planet = PlanetModel(4.2828e13, 3.3962e6, 1.96e-3, 7.088e-5, 3.3962e6 - 1200.0)
    cfg = GuidanceConfig()
    rng = np.random.default_rng(8)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    ref = Guidance(cfg, planet, normal)
    limited = 0
    for _ in range(300):
        t, a_t = rng.uniform(0.0, 60.0), rng.uniform(1.0, 20.0)
        n_t = ref.plane_normal(t)
        r = rng.normal(size=3)
        r -= n_t * float(r @ n_t)
        r *= (planet.site_radius_m + rng.uniform(0.0, 5000.0)) / np.linalg.norm(r)
        r += n_t * rng.normal(0.0, 1.0) * 10 ** rng.uniform(-1.0, 3.0)  # off the plane
        v = rng.normal(size=3) * rng.uniform(1.0, 300.0)
        v -= n_t * float(v @ n_t) * rng.uniform(0.99, 1.0)  # mostly in it
        up, v_rel, h, speed, rn = kinematics(r, v, planet.rotation_radps,
                                             planet.site_radius_m)
        assert speed == pytest.approx(np.linalg.norm(planet.relative_velocity(r, v)),
                                      rel=1e-15)
        assert rn == pytest.approx(np.linalg.norm(r), rel=1e-15)
        np.testing.assert_allclose(up, local_frame(r), rtol=0, atol=1e-15)
        np.testing.assert_allclose(v_rel, planet.relative_velocity(r, v), rtol=1e-15,
                                   atol=1e-12)
        assert h == planet.altitude(r)
        want = ref._turn_direction(r, v_rel, speed, t, a_t)
        got = turn_direction(r, v_rel, speed, ref.normal0, planet.rotation_radps * t,
                             cfg.crossrange_pos_gain, cfg.crossrange_vel_gain, a_t,
                             ref._tilt_gt)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
        assert abs(np.linalg.norm(got) - 1.0) < 1e-14
        a_lat = -(cfg.crossrange_pos_gain * float(r @ ref.plane_normal(t))
                  + cfg.crossrange_vel_gain * float(v_rel @ ref.plane_normal(t)))
        limited += abs(a_lat) > a_t * ref._tilt_gt
    assert 0 < limited < 300  # the tilt limit both active and not
