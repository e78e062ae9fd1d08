"""Allocation backends against each other, the bounds and the paper's pseudo-inverse."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gnc.allocation import (
    Allocator,
    UnknownBackendError,
    allocate,
    available_backends,
    pinv_solution,
)
from gnc.config import VehicleConfig
from gnc.vehicle import PlantModel, engine_geometry, reference_scales

GEOM = engine_geometry(VehicleConfig())
SCALES = reference_scales(VehicleConfig())
BOUNDED = ["osqp", "daqp", "cvxpy"]
W = np.array([1.0, 10.0, 10.0])


def random_problems(count, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(count):
        eff = rng.uniform(0.5, 1.0, 8)
        q = PlantModel(eff).effectiveness(GEOM)
        lo, hi = np.full(8, 0.2), np.ones(8)
        locked = rng.integers(8)
        lo[locked] = hi[locked] = 0.0
        bias = rng.normal(0, 0.02, 3) * SCALES
        t = rng.uniform(lo, hi)
        c = q @ t + bias
        feasible = k % 2 == 0
        if not feasible:
            c = c * rng.uniform(1.5, 3.0, 3) * rng.choice([-1, 1], 3)
        yield q, c, lo, hi, bias, feasible


def test_registry_lists_backends_and_refuses_unknown_names():
    assert set(available_backends()) == {"pinv", "osqp", "daqp", "cvxpy"}
    with pytest.raises(UnknownBackendError, match="registered: cvxpy, daqp, osqp, pinv"):
        Allocator(backend="simplex")


def test_backends_agree_hold_bounds_and_beat_clipped_pinv():
    allocs = {b: Allocator(backend=b, scales=SCALES, weights=W) for b in BOUNDED}
    worst = worst_cvxpy = 0.0
    flagged = 0
    for q, c, lo, hi, bias, feasible in random_problems(1000):
        res = {b: a.solve(q, c, lo, hi, bias=bias) for b, a in allocs.items()}
        for r in res.values():
            assert r.status == "solved"
            assert np.all(r.throttle >= lo - 1e-9) and np.all(r.throttle <= hi + 1e-9)
        ref = res["daqp"].throttle  # exact active-set solver as the reference
        worst = max(worst, float(np.abs(res["osqp"].throttle - ref).max()))
        gap = float(np.abs(res["cvxpy"].throttle - ref).max())
        if res["cvxpy"].detail in ("optimal", "interior"):
            worst_cvxpy = max(worst_cvxpy, gap)
        else:  # Clarabel said so itself: counted, and still close
            flagged += 1
            assert gap < 1e-4, (res["cvxpy"].detail, gap)
        r = res["daqp"]
        if feasible:
            np.testing.assert_allclose(r.achieved / SCALES, c / SCALES, atol=1e-6)
        else:
            pinv = Allocator(backend="pinv", scales=SCALES, weights=W).solve(q, c, lo, hi,
                                                                              bias=bias)
            clipped = np.clip(pinv.throttle, lo, hi)
            def moment_err(t, q=q, bias=bias, c=c):
                return np.linalg.norm(((q @ t + bias - c) / SCALES)[1:])
            assert moment_err(r.throttle) <= moment_err(clipped) + 1e-9
    assert worst < 1e-6, worst
    assert worst_cvxpy < 1e-5, worst_cvxpy
    assert flagged <= 10, flagged


def test_locked_engines_are_zero_and_reported():
    q = PlantModel.nominal(8).effectiveness(GEOM)
    lo, hi = np.full(8, 0.2), np.ones(8)
    lo[[1, 2, 5, 6]] = hi[[1, 2, 5, 6]] = 0.0
    for b in BOUNDED + ["pinv"]:
        r = allocate(q, [1.5e5, 0, 0], lo, hi, backend=b, scales=SCALES)
        assert r.locked == (1, 2, 5, 6) and np.all(r.throttle[[1, 2, 5, 6]] == 0.0)


def test_too_few_engines_report_unmet_axes_without_runaway():
    # Two engines left: three axes cannot all be met; pinv must not blow up.
    q = PlantModel.nominal(8).effectiveness(GEOM)
    lo, hi = np.zeros(8), np.zeros(8)
    lo[[0, 4]], hi[[0, 4]] = 0.2, 1.0
    for b in BOUNDED + ["pinv"]:
        r = allocate(q, [1.0e5, 3e4, 0.0], lo, hi, backend=b, scales=SCALES)
        assert np.all(np.isfinite(r.throttle)) and np.abs(r.throttle).max() < 10
        assert r.unmet_axes


def test_pinv_is_the_papers_eq_11():
    q = PlantModel(np.linspace(0.6, 1.0, 8)).effectiveness(GEOM)
    c, b = np.array([5e5, 2e4, -1e4]), np.array([1e3, 5e2, -3e2])
    r = allocate(q, c, np.zeros(8), np.ones(8), bias=b, backend="pinv")
    eq11 = (c - b) @ np.linalg.inv(q @ q.T) @ q  # T = (F_c - B) Q^T (Q Q^T)^-1, row form
    np.testing.assert_allclose(r.throttle, eq11, rtol=1e-9)


class _Broken:
    bounded = True

    def solve(self, problem):
        raise RuntimeError("solver died")


def test_failed_solve_falls_back_and_counts():
    q = PlantModel.nominal(8).effectiveness(GEOM)
    a = Allocator(backend="osqp", scales=SCALES, weights=W)
    good = a.solve(q, [5e5, 0, 0], np.full(8, 0.2), np.ones(8))
    a._solver = _Broken()
    # A command that saturates engines, so that the backend (not the interior shortcut)
    # must answer.
    saturating = [7.9e5, 2e5, 0]
    r = a.solve(q, saturating, np.full(8, 0.2), np.ones(8))
    assert r.status == "fallback_previous" and "solver died" in r.detail
    np.testing.assert_allclose(r.throttle, good.throttle)
    b = Allocator(backend="osqp", scales=SCALES, weights=W)
    b._solver = _Broken()
    r = b.solve(q, saturating, np.full(8, 0.2), np.ones(8))
    assert r.status == "fallback_pinv" and np.all((r.throttle >= 0.2) & (r.throttle <= 1))
    assert a.fallbacks == 1 and b.fallbacks == 1


def test_rate_limit_bounds_the_step():
    q = PlantModel.nominal(8).effectiveness(GEOM)
    a = Allocator(backend="daqp", scales=SCALES, weights=W, rate_limit_per_s=1.0, dt_s=0.02)
    r0 = a.solve(q, [3e5, 0, 0], np.full(8, 0.2), np.ones(8))
    r1 = a.solve(q, [7e5, 1e5, 0], np.full(8, 0.2), np.ones(8))
    assert np.abs(r1.throttle - r0.throttle).max() <= 0.02 + 1e-9


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=150, deadline=None)
@given(st.lists(finite_or_not, min_size=3, max_size=3), st.sampled_from(BOUNDED + ["pinv"]),
       st.integers(0, 7))
def test_no_input_gives_nan_or_out_of_bounds(command, backend, locked):
    q = PlantModel.nominal(8).effectiveness(GEOM)
    lo, hi = np.full(8, 0.2), np.ones(8)
    lo[locked] = hi[locked] = 0.0
    r = allocate(q, command, lo, hi, backend=backend, scales=SCALES)
    assert np.all(np.isfinite(r.throttle)) and np.all(np.isfinite(r.achieved))
    if backend != "pinv":
        assert np.all(r.throttle >= lo - 1e-9) and np.all(r.throttle <= hi + 1e-9)


def test_pinv_solution_helper_handles_singular_q():
    from gnc.allocation import AllocationProblem

    q = np.zeros((3, 4))
    q[0] = 1.0
    prob = AllocationProblem(q, np.array([2.0, 1.0, 1.0]), np.zeros(4), np.ones(4),
                             np.zeros(3), np.ones(3), np.ones(3), 0.0, np.zeros(4))
    np.testing.assert_allclose(pinv_solution(prob), 0.5)


def test_interior_shortcut_is_the_backends_own_solution():
    """Most flight steps touch no bound; there the front end answers in closed form. It
    must be what the QP solver itself returns (checked on the raw exact backends, and on
    OSQP's answer as the front end takes it: a 1e-6 start for the exact polish)."""
    from gnc.allocation import AllocationProblem, _backend_class, polish

    backends = {b: _backend_class(b)() for b in BOUNDED}
    alloc = Allocator(backend="osqp", scales=SCALES, weights=W)
    checked = 0
    for q, c, lo, hi, bias, _ in random_problems(300):
        on = hi > 0  # the front end drops locked engines before it builds the problem
        prob = AllocationProblem(q[:, on], np.asarray(c, float), lo[on], hi[on], bias, W,
                                 SCALES, 1e-6, 0.5 * (lo[on] + hi[on]))
        t = alloc._interior(prob)
        if t is None:
            continue
        checked += 1
        for b, be in backends.items():
            tb = be.solve(prob).x
            if b == "osqp":
                tb = polish(prob, tb)
            np.testing.assert_allclose(t, tb, atol=1e-6 if b != "cvxpy" else 1e-5)
    assert checked > 50
