import math

import numpy as np
import pytest

from gnc.guidance import predict_gate_miss, solve_throttle


def test_predictor_matches_vertical_constant_thrust_analytic():
    # Vertical fall (fpa 90 deg), constant mass: v^2 = v0^2 - 2 (a - g) dh at the gate.
    v0, dh, g, m, thrust = 60.0, 500.0, 3.71, 1e4, 1e5
    thr = np.array([0.5, 0.6])
    miss = predict_gate_miss(thr, v0, math.pi / 2, dh, m, thrust, 0.0, g, 1e12, 2.5)
    a = thr * thrust / m
    v_gate = np.sqrt(np.maximum(v0**2 - 2 * (a - g) * dh, 0))
    reach = v_gate > 2.5
    np.testing.assert_allclose(miss[reach], v_gate[reach] ** 2 - 2.5**2, rtol=1e-3)


def test_solved_throttle_zeroes_the_miss():
    args = (300.0, math.radians(30), 4000.0, 40000.0, 8e5, 8e5 / (360 * 9.80665), 3.71,
            3.39e6, 2.5)
    thr = solve_throttle(lambda t: predict_gate_miss(t, *args), 0.2, 0.8, None)
    assert 0.2 < thr < 0.8
    below, above = predict_gate_miss(np.array([thr - 0.002, thr + 0.002]), *args)
    assert below > 0.0 > above  # the root is within 0.2 % throttle


def test_the_descent_levels_out_over_its_last_metres():
    """The tilt the vertical descent may ask for: vd_tilt_max_deg down to 5 m, shrinking
    linearly to 1 deg on the ground (a vehicle still tilted to null a little horizontal
    speed at touchdown is outside the envelope; the speed is not)."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance
    from gnc.planet import PlanetModel

    mars = PlanetModel(4.28e13, 3.39e6, 0.0, 7e-5, 3.39e6)
    g = Guidance(GuidanceConfig(vd_tilt_max_deg=4.0), mars, np.array([0, 0, 1.0]))
    for h, deg in ((100.0, 4.0), (5.0, 4.0), (2.5, 2.5), (0.0, 1.0), (-1.0, 1.0)):
        assert math.degrees(math.atan(g._tan_tilt_max(h))) == pytest.approx(deg, abs=1e-12)
    # A terminal burn's leg may tilt more (up to 20 deg at three gate heights, linearly back
    # to the descent's 4 deg at 5 m, where the levelling begins) and levels out to 3 deg.
    for h, deg in ((100.0, 20.0), (37.5, 20.0), (21.25, 12.0), (12.5, 4.0 + 16.0 * 7.5 / 32.5),
                   (5.0, 4.0), (2.5, 3.5), (0.0, 3.0)):
        assert math.degrees(math.atan(g._tan_tilt_max(h, leg=True))) == pytest.approx(
            deg, abs=1e-12)
    flat = Guidance(GuidanceConfig(vd_tilt_max_deg=0.5), mars, np.array([0, 0, 1.0]))
    assert math.degrees(math.atan(flat._tan_tilt_max(0.0))) == pytest.approx(0.5)
