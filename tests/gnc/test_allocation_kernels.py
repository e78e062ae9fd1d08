"""The compiled allocation front end (gnc.allocation.kernels, daqp_c) against the reference."""

import numpy as np
import pytest

from gnc.allocation import (
    AllocationProblem,
    Allocator,
    daqp_c,
    kernels,
    kkt_residual,
    polish,
    scaled_rows,
)
from gnc.config import VehicleConfig
from gnc.vehicle import PlantModel, engine_geometry, reference_scales
from tests.gnc.test_allocation_reference import EPS, W, problem_set, reference

BACKENDS = ["pinv", "osqp", "daqp"]


def _pair(backend, scales, **kw):
    return [Allocator(backend=backend, scales=scales, weights=W, regularization=EPS,
                      compiled=c, **kw) for c in (False, True)]


def _same(ref, got, atol=1e-10):
    assert got.status == ref.status and got.unmet_axes == ref.unmet_axes
    assert got.locked == ref.locked and got.detail == ref.detail and got.backend == ref.backend
    np.testing.assert_allclose(got.throttle, ref.throttle, rtol=1e-12, atol=atol)
    np.testing.assert_allclose(got.achieved, ref.achieved, rtol=1e-12,
                               atol=1e-9 * np.abs(ref.achieved).max())


@pytest.mark.parametrize("backend", BACKENDS)
def test_compiled_front_end_says_what_the_reference_says(backend):
    """Both layouts, partial, stuck, zeroed and locked engines, half out of reach; with a
    rate limit, a preferred throttle and the maneuver's room on some steps."""
    pairs = {}
    for k, (q, c, lo, hi, bias, scales) in enumerate(problem_set(seed=3, count=300)):
        n = q.shape[1]
        key = (n, tuple(scales))
        if key not in pairs:
            pairs[key] = (_pair(backend, scales), _pair(backend, scales,
                                                        rate_limit_per_s=5.0))
        plain, limited = pairs[key]
        pref = np.clip(0.6 + 0.1 * np.sin(np.arange(n) + k), lo, hi) if k % 3 == 0 else None
        room = 0.05 if k % 5 == 0 else 0.0
        for ref_alloc, fast_alloc in (plain, limited):
            ref = ref_alloc.solve(q, c, lo, hi, bias=bias, preferred=pref, room=room)
            got = fast_alloc.solve(q, c, lo, hi, bias=bias, preferred=pref, room=room)
            _same(ref, got)
    assert len(pairs) == 2


@pytest.mark.parametrize("backend", ["osqp", "daqp"])
def test_bounded_answers_are_the_bvls_optimum_to_1e9(backend):
    """With the polish's well-conditioned reduced solve every bounded answer is the exact
    optimum, not only KKT-optimal to 1e-14 (which left 4e-7 in throttle along the flat
    direction that only eps curves: DAQP's own answer)."""
    for compiled in (False, True):
        allocs, worst = {}, 0.0
        for q, c, lo, hi, bias, scales in problem_set(seed=5, count=200):
            key = (q.shape[1], tuple(scales))
            if key not in allocs:
                allocs[key] = Allocator(backend=backend, scales=scales, weights=W,
                                        regularization=EPS, compiled=compiled)
            r = allocs[key].solve(q, c, lo, hi, bias=bias)
            assert r.status == "solved"
            ref = reference(q, c, lo, hi, bias, scales, 0.5 * (lo + hi))
            worst = max(worst, float(np.abs(r.throttle - ref).max()))
        assert worst < 1e-9, (compiled, worst)


def test_polish_is_an_active_set_method_from_any_start():
    """From the mid-range throttles (no solver's help) the polish reaches the optimum of
    every saturated problem. The former polish re-derived its bound set from gradient signs
    at each step and cycled: an engine just stopped at its bound was released again."""
    solved = 0
    for q, c, lo, hi, bias, scales in problem_set(seed=11, count=200):
        on = hi > 0
        prob = AllocationProblem(q[:, on], c, lo[on], hi[on], bias, W, scales, EPS,
                                 0.5 * (lo[on] + hi[on]))
        a, y = scaled_rows(prob)
        for t0 in (prob.preferred, prob.lower, prob.upper):
            t = polish(prob, t0)
            assert kkt_residual(prob, t) <= 1e-10
            got = kernels.polish(a, y, t0.astype(float), prob.lower, prob.upper,
                                 prob.preferred, EPS, -1)
            np.testing.assert_allclose(got, t, atol=1e-12)
        ref = reference(q, c, lo, hi, bias, scales, 0.5 * (lo + hi))[on]
        np.testing.assert_allclose(t, ref, atol=1e-9)
        solved += 1
    assert solved == 200


def test_new_weights_on_the_allocator_are_flown():
    """The flight software assigns the vertical descent's weights to its allocator; the
    compiled front end's constants must follow (they were built from the old ones)."""
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    c = np.array([7.0e5, 3.0e5, -2.0e5])  # out of reach: the weights decide the answer
    ref, fast = _pair("daqp", scales)
    before = fast.solve(q, c, lo, hi)
    ref.weights = fast.weights = np.array([1.0, 1.0, 30.0])
    _same(ref.solve(q, c, lo, hi), fast.solve(q, c, lo, hi))
    assert np.abs(fast.solve(q, c, lo, hi).throttle - before.throttle).max() > 1e-2
    with pytest.raises(ValueError, match="read-only"):
        fast.weights[0] = 2.0  # in place would go unseen: refused


def test_bad_input_is_answered_as_the_reference_answers_it():
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    c = np.array([4.0e5, 0.0, 0.0])
    ref, fast = _pair("daqp", scales)
    _same(ref.solve(q, c, lo, hi), fast.solve(q, c, lo, hi))
    for cmd, lower in ((np.array([np.nan, 0, 0]), lo), (c, np.r_[lo[:7], 1.5])):
        a, b = ref.solve(q, cmd, lower, hi), fast.solve(q, cmd, lower, hi)
        assert a.status == b.status == "invalid_input"
        np.testing.assert_allclose(a.throttle, b.throttle, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="lower has shape"):
        fast.solve(q, c, lo[:7], hi)


def test_a_solver_without_an_answer_is_a_fallback_not_solved(monkeypatch):
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    fast = Allocator(backend="daqp", scales=scales, weights=W, compiled=True)
    good = fast.solve(q, np.array([4.0e5, 0.0, 0.0]), lo, hi)
    assert good.status == "solved"

    def refuses(q, c, lower, upper, bias, preferred, previous, work, throttle, achieved):
        work[9] = -3.0  # DAQP's exit flag
        return kernels.pack(kernels.BACKEND, 8, kernels.NO_ANSWER, 0, 0)

    monkeypatch.setattr(fast, "_whole", refuses)
    res = fast.solve(q, np.array([9.0e5, 4e5, 0.0]), lo, hi)
    assert res.status == "fallback_previous" and res.detail == "daqp exitflag -3"
    np.testing.assert_array_equal(res.throttle, good.throttle)


def test_more_engines_than_the_answer_word_holds_take_the_two_call_path():
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    lo[2] = hi[2] = 0.0
    c = np.array([6.5e5, 2.5e5, -1e5])
    whole = Allocator(backend="daqp", scales=scales, weights=W, compiled=True)
    split = Allocator(backend="daqp", scales=scales, weights=W, compiled=True)
    split._whole_max_n = 7  # as if the vehicle had more engines than MAX_ENGINES
    _same(whole.solve(q, c, lo, hi), split.solve(q, c, lo, hi), atol=1e-12)


def test_daqp_binding_solves_as_the_python_interface():
    """The C call through the hand-written struct layout (daqp 0.11), on random box QPs
    with bounds active, cold and warm started."""
    import daqp

    assert daqp_c.AVAILABLE, "the pinned daqp release should take the compiled path"
    rng = np.random.default_rng(2)
    sense = np.zeros(9, np.int32)
    prob_words = np.zeros(daqp_c.PROBLEM_WORDS, np.int64)
    res_words = np.zeros(daqp_c.RESULT_WORDS, np.int64)
    active = 0
    for k in range(200):
        n = int(rng.integers(2, 10))
        a = rng.normal(size=(3, n))
        h = 2.0 * (a.T @ a + 10.0 ** rng.uniform(-6, -2) * np.eye(n))
        f = -2.0 * (a.T @ (rng.normal(size=3) * 3.0))
        lo, hi = np.full(n, 0.2), np.ones(n)
        x, lam = np.zeros(n), np.zeros(n)
        if k % 2 == 0:
            sense[:] = 0  # cold; odd k start from the last working set (of another QP)
        flag = daqp_c.solve_box_qp(h, f, lo, hi, x, lam, sense[:n], prob_words, res_words)
        ref, _, ref_flag, _ = daqp.solve(h, f, np.zeros((0, n)), hi, lo,
                                         np.zeros(n, np.int32))
        assert flag == ref_flag == 1
        np.testing.assert_allclose(x, ref, atol=1e-7)
        active += int(((np.abs(ref - lo) < 1e-9) | (np.abs(ref - hi) < 1e-9)).any())
    assert active > 100


def test_workspace_layout_is_one_definition():
    for n in (1, 6, 8, 12):
        lay = kernels.layout(n)
        assert lay["size"] == 10 * n + 3 + n * n
        starts = [v for k, v in lay.items() if k != "size"]
        assert starts == sorted(starts) and len(set(starts)) == len(starts)
    word = kernels.pack(2, 7, 3, 5, 0b101)
    assert (word & 3, word >> 2 & 7, word >> 5 & 7, word >> 8 & 255, word >> 16) == \
        (2, 5, 3, 7, 0b101)
    assert kernels.unpack(word) == (2, 7, 3, 5, 0b101)


def test_pinv_kernel_guard_is_the_reference_guard():
    from gnc.allocation import PINV_MIN_SINGULAR

    assert kernels.PINV_MIN_SINGULAR == PINV_MIN_SINGULAR


def test_compiled_pinv_keeps_its_guard_and_refuses_overflow():
    """An engine at efficiency 1e-5 with three lit (the guard's case), then a command
    whose throttles overflow: as the reference says."""
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    eff = np.ones(8)
    eff[0] = 1e-5
    q = PlantModel(eff).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    lo[[1, 2, 4, 5, 6]] = hi[[1, 2, 4, 5, 6]] = 0.0
    ref, fast = _pair("pinv", scales)
    for c in (np.array([2.0e5, 5e4, -3e4]), np.array([1.7e308, -1.7e308, 1.7e308])):
        _same(ref.solve(q, c, lo, hi), fast.solve(q, c, lo, hi))
    res = fast.solve(q, np.array([1.7e308, -1.7e308, 1.7e308]), lo, hi)
    assert res.detail == "overflow" and res.status == "fallback_previous"


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_arrays_passed_again_answer_as_new_arrays_do(backend):
    """A flight passes its model's and lit set's arrays step after step, and the front end
    skips their shape checks the second time (``Allocator._checked``). Fed the same array
    objects, their values changed in place between calls (bounds, bias, the model), it
    answers as an allocator fed fresh copies each call, to the bit, through interior and
    bound-active steps, a lockout and new weights."""
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    rng = np.random.default_rng(21)
    kept, fresh = (Allocator(backend=backend, scales=scales, weights=W, regularization=EPS,
                             compiled=True, rate_limit_per_s=3.0, dt_s=0.02)
                   for _ in range(2))
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi, bias = np.full(8, 0.2), np.ones(8), np.zeros(3)
    hits = 0
    for k in range(400):
        if k % 50 == 10:  # the values change in place: an engine locked, a bias, a model
            i = rng.integers(8)
            lo[i] = hi[i] = 0.0
            bias[:] = rng.normal(0.0, 2e4, 3)
            q[:] = PlantModel(rng.uniform(0.5, 1.0, 8)).effectiveness(geom)
        if k == 200:
            kept.weights = fresh.weights = np.array([1.0, 3.0, 3.0])
        c = q @ rng.uniform(lo, hi) + bias
        if k % 3 == 0:
            c = c * rng.uniform(1.2, 2.0, 3)  # out of reach: bounds active
        hits += kept._checked is not None and kept._checked[0] is q
        a = kept.solve(q, c, lo, hi, bias=bias)
        b = fresh.solve(q.copy(), c.copy(), lo.copy(), hi.copy(), bias=bias.copy())
        assert fresh._checked is not None  # fresh objects: checked, never matched again
        assert a.throttle.tobytes() == b.throttle.tobytes(), k
        assert (a.status, a.unmet_axes, a.locked, a.detail) == \
            (b.status, b.unmet_axes, b.locked, b.detail), k
    assert hits > 350  # the skipped checks were exercised


def test_a_wrong_shape_after_arrays_passed_the_checks_is_still_refused():
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    fast = Allocator(backend="daqp", scales=scales, weights=W, regularization=EPS,
                     compiled=True)
    c = np.array([4.0e5, 0.0, 0.0])
    fast.solve(q, c, lo, hi)
    fast.solve(q, c, lo, hi)
    with pytest.raises(ValueError, match="lower has shape"):
        fast.solve(q, c, lo[:7], hi)
    with pytest.raises(ValueError, match="command"):
        fast.solve(q, c[:2], lo, hi)
    assert fast.solve(q, c, lo, hi).status == "solved"
