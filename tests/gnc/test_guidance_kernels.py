"""The compiled gravity-turn predictor against its numpy reference (gnc.guidance)."""

import numpy as np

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
