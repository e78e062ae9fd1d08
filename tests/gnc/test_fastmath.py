import numpy as np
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
