"""The compiled twins (sim.compiled) against the plain reference code."""

import numpy as np
import pytest

from sim.compiled import pack_params, rk4_step
from sim.config import load_scenario
from sim.dynamics import BodyParams
from sim.dynamics import rk4_step as rk4_reference
from sim.run import Simulation

PARAMS = BodyParams(4.2828e13, 3.3962e6, 1.96045e-3, (1.2e-2, 3.1, 3.1), (0.4, 0.1, -0.2),
                    1.0)


def test_one_step_equals_the_reference_on_random_states():
    rng = np.random.default_rng(7)
    packed = pack_params(PARAMS)
    for _ in range(200):
        s = np.zeros(20)
        s[0:3] = rng.normal(0, 1, 3) * 3.4e6
        s[3:6] = rng.normal(0, 300, 3)
        q = rng.normal(0, 1, 4)
        s[6:10] = q / np.linalg.norm(q)
        s[10:13] = rng.normal(0, 0.3, 3)
        s[13] = rng.uniform(3e4, 5e4)
        s[14:] = rng.normal(0, 1, 6)  # the accumulators restart: must be ignored
        f, m = rng.normal(0, 1e5, 3), rng.normal(0, 1e5, 3)
        ref = rk4_reference(s, 0.01, f, m, 30.0, PARAMS)
        got = rk4_step(s, 0.01, f, m, 30.0, packed)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("backend", ["pinv", "daqp"])
def test_a_whole_flight_equals_the_reference_to_1e9(backend):
    """Same trajectory to 1e-9 relative over a full closed-loop flight with a failure,
    engine lag and an IMU with errors (the loop feeds any difference back); with the
    paper's allocation and with a bounded QP, whose vertical descent flies new weights
    (a compiled front end that kept the old ones flew 0.02 off in throttle there)."""
    sets = ["failure.engine=3", "failure.mode=loss", "engine_dynamics.lag_s=0.05",
            "imu.preset=ln200", f"allocation.backend={backend}"]
    runs = [Simulation(load_scenario(None, sets + [f"sim.compiled={c}"]), history=True).run()
            for c in ("true", "false")]
    a, b = (r.history for r in runs)
    assert len(a["time_s"]) == len(b["time_s"])
    for key in ("altitude_m", "speed_mps", "tilt_deg", "mass_kg", "thrust_n"):
        x, y = np.asarray(a[key]), np.asarray(b[key])
        scale = np.abs(y).max()
        assert np.abs(x - y).max() <= 1e-9 * scale, key
    assert runs[0].summary["landed"] == runs[1].summary["landed"]
