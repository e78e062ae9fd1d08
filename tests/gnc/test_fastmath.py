import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gnc import fastmath as fm

vec = st.lists(st.floats(-3, 3), min_size=3, max_size=3)


@given(vec, vec)
def test_dcm_multiply_rotvec_match_scipy(a, b):
    qa, qb = fm.from_rotvec(a), fm.from_rotvec(b)
    ra, rb = Rotation.from_rotvec(a), Rotation.from_rotvec(b)
    np.testing.assert_allclose(fm.dcm(qa), ra.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(fm.dcm(fm.multiply(qa, qb)), (ra * rb).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(fm.cross(a, b), np.cross(a, b), atol=1e-12)


def test_rate_is_the_kinematic_equation():
    q = fm.from_rotvec((0.3, -0.2, 0.5))
    w = (0.1, 0.4, -0.2)
    dt = 1e-6
    q_next = fm.multiply(q, fm.from_rotvec(tuple(dt * x for x in w)))
    numeric = (np.array(q_next) - np.array(q)) / dt
    np.testing.assert_allclose(fm.rate(q, w), numeric, atol=1e-6)


def test_float_gravity_and_norm_match_the_array_versions():
    from gnc.fastmath import norm
    from gnc.planet import PlanetModel

    p = PlanetModel(4.282837e13, 3396190.0, 1.96045e-3, 7.088218e-5, 3393849.0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        r = rng.normal(size=3) * 3.4e6
        np.testing.assert_allclose(p.gravity_xyz(*r), p.gravity(r), rtol=1e-14)
        assert norm(r) == pytest.approx(np.linalg.norm(r), rel=1e-15)


def test_norm_and_dot_sum_in_index_order_on_every_machine():
    """The compiled kernels sum squares and products in index order, without fused
    multiply-adds; norm and dot do the same, so the plain code they mirror rounds the
    same on every CPU (BLAS's dot rounds like them on some CPUs and not on others: an
    AVX-512 machine's OpenBLAS fused them and missed the last bit on a fifth of these)."""
    import math

    rng = np.random.default_rng(12)
    for _ in range(5000):
        a, b = rng.normal(size=3) * 3.4e6, rng.normal(size=3)
        x, y, z = a.tolist()
        assert fm.norm(a) == math.sqrt(x * x + y * y + z * z)
        assert fm.dot(a, b) == x * b[0] + y * b[1] + z * b[2]
    assert fm.norm([3.0, 4.0]) == 5.0 and fm.dot((1.0, 2.0), np.array([3.0, 4.0])) == 11.0
    with pytest.raises(ValueError):
        fm.dot([1.0, 2.0], [1.0])
