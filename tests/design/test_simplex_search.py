"""The simplex search against GNU Octave's fminsearch (Octave 7.3.0, default options).

The reference values were printed by Octave itself, e.g.
``octave --eval '[x,fv,ef,out] = fminsearch(@(x) 100*(x(2)-x(1)^2)^2+(1-x(1))^2, [-1.2; 1])'``
(x, fval, out.iterations, out.funcCount); the same arithmetic must give the same path.
"""

import numpy as np
import pytest

from design.simplex_search import simplex_search


def test_rosenbrock_takes_octaves_path():
    r = simplex_search(lambda x: 100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2, [-1.2, 1.0])
    np.testing.assert_allclose(r.x, [1.0000047470077515, 1.0000062307339841], rtol=1e-13)
    assert r.fun == pytest.approx(1.0874494168132167e-09, rel=1e-9)
    assert (r.status, r.nit, r.nfev) == ("converged", 74, 143)


def test_three_dimensional_kinked_cost_takes_octaves_path():
    target = np.array([1.0, 2.0, 3.0])
    r = simplex_search(lambda x: np.sum((x - target) ** 2) + 0.1 * np.sum(np.abs(x)),
                       np.zeros(3))
    np.testing.assert_allclose(r.x, [0.9498993311592302, 1.950065027221852,
                                     2.9499456665096613], rtol=1e-13)
    assert (r.status, r.nit, r.nfev) == ("converged", 54, 106)


def test_limits_stop_the_search():
    r = simplex_search(lambda x: float(np.sin(x[0])), [3.0], max_iter=30)
    assert r.x[0] == pytest.approx(4.71240234375, abs=1e-15)  # Octave: 14 iterations, 35 f
    assert (r.nit, r.nfev) == (14, 35)
    r = simplex_search(lambda x: 100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2,
                       [-1.2, 1.0], max_fev=40)
    assert r.status == "max_fev" and 40 <= r.nfev <= 42
    r = simplex_search(lambda x: 100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2,
                       [-1.2, 1.0], max_iter=10)
    assert r.status == "max_iter" and r.nit == 10


def test_empty_start_is_refused():
    with pytest.raises(ValueError, match="x0"):
        simplex_search(lambda x: 0.0, [])
