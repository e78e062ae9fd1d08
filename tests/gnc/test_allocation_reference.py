"""Every allocation backend against an independent reference: scipy's bvls.

The bounded QP ``min ||A t - y||^2 + eps ||t - t_pref||^2, lo <= t <= hi`` is the bounded
least-squares problem ``[A; sqrt(eps) I] t ~ [y; sqrt(eps) t_pref]``, which
``scipy.optimize.lsq_linear(method="bvls")`` solves by an exact active-set method. The set
is built to catch what the hardening review found: exact zeros in Q (engines on z = 0),
zeroed columns, partial and stuck engines, out-of-reach commands, the six-engine layout.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from gnc.allocation import PINV_MIN_SINGULAR, Allocator, allocate
from gnc.config import VehicleConfig, build, read_toml
from gnc.vehicle import PlantModel, engine_geometry, reference_scales

ROOT = Path(__file__).resolve().parents[2]
W = np.array([1.0, 10.0, 10.0])
EPS = 1e-6
BOUNDED = ["osqp", "daqp", "cvxpy"]


def _vehicle(name):
    if name == "eight":
        return VehicleConfig()
    return build(VehicleConfig, read_toml(ROOT / "configs" / "six_engines.toml")["vehicle"],
                 "vehicle")


def reference(q, c, lo, hi, bias, scales, pref):
    """The bvls answer over the engines with ``hi > 0`` (the others are held at 0)."""
    on = hi > 0
    w = W / scales
    a = q[:, on] * w[:, None]
    y = (c - bias) * w
    m = on.sum()
    big = np.vstack([a, np.sqrt(EPS) * np.eye(m)])
    rhs = np.concatenate([y, np.sqrt(EPS) * pref[on]])
    sol = lsq_linear(big, rhs, bounds=(lo[on], hi[on]), method="bvls", tol=1e-15,
                     lsmr_tol=None, max_iter=1000)
    t = np.zeros(q.shape[1])
    t[on] = sol.x
    return t


def problem_set(seed=0, count=400):
    """Seeded problems on both layouts, each kind a quarter of them or more."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        veh = _vehicle("six" if k % 3 == 0 else "eight")
        geom = engine_geometry(veh)
        scales = reference_scales(veh)
        n = geom.n
        kind = k % 4
        eff = np.ones(n)
        bias = np.zeros(3)
        lo, hi = np.full(n, 0.2), np.ones(n)
        if kind == 0:  # partial engines
            eff = rng.uniform(0.3, 1.0, n)
        elif kind == 1:  # an engine stuck: no response, its thrust in the bias
            i = rng.integers(n)
            eff[i] = 0.0
            bias = geom.arms[:, i] * geom.max_thrust_n[i]
        elif kind == 2:  # a zeroed column of a lit engine (efficiency 0, still in the set)
            eff[rng.integers(n)] = 0.0
        else:  # a locked engine
            i = rng.integers(n)
            lo[i] = hi[i] = 0.0
        q = PlantModel(eff).effectiveness(geom)
        t = rng.uniform(lo, hi)
        c = q @ t + bias
        if k % 2:  # out of reach
            c = c * rng.uniform(1.5, 3.0, 3) * rng.choice([-1, 1], 3)
        yield q, c, lo, hi, bias, scales


def test_problem_set_has_exact_zeros_in_q():
    zeros = sum(int((q == 0).sum()) for q, *_ in problem_set(count=40))
    assert zeros > 40


@pytest.mark.parametrize("backend", BOUNDED)
def test_backend_matches_bvls_reference(backend):
    allocs = {}
    worst = 0.0
    flagged = 0
    for q, c, lo, hi, bias, scales in problem_set():
        n = q.shape[1]
        key = (n, tuple(scales))
        if key not in allocs:
            allocs[key] = Allocator(backend=backend, scales=scales, weights=W,
                                    regularization=EPS)
        r = allocs[key].solve(q, c, lo, hi, bias=bias)
        ref = reference(q, c, lo, hi, bias, scales, 0.5 * (lo + hi))
        gap = float(np.abs(r.throttle - ref).max())
        if r.status != "solved":
            flagged += 1
            continue
        worst = max(worst, gap)
    assert worst < 1e-6, worst
    # A backend may say it could not solve (and then falls back); it may not be wrong.
    assert flagged <= 4, flagged


def test_osqp_with_an_exact_zero_at_setup_keeps_mz_soft():
    """The regression of the hardening issue: six engines, two on z = 0."""
    veh = _vehicle("six")
    geom = engine_geometry(veh)
    scales = reference_scales(veh)
    q = PlantModel.nominal(geom.n).effectiveness(geom)
    assert (q == 0).any()
    lo, hi = np.full(6, 0.2), np.ones(6)
    a = Allocator(backend="osqp", scales=scales, weights=W, regularization=EPS)
    rng = np.random.default_rng(3)
    for _ in range(50):
        c = q @ rng.uniform(0.2, 1.0, 6) * rng.uniform(0.5, 2.5, 3)
        r = a.solve(q, c, lo, hi)
        ref = reference(q, c, lo, hi, np.zeros(3), scales, 0.5 * (lo + hi))
        assert r.status == "solved"
        np.testing.assert_allclose(r.throttle, ref, atol=1e-6)


def test_osqp_refused_update_is_not_solved():
    from gnc.allocation import AllocationProblem
    from gnc.allocation.qp_osqp import OsqpBackend

    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    be = OsqpBackend()
    good = AllocationProblem(q, np.array([7.9e5, 2e5, 0]), np.full(8, 0.2), np.ones(8),
                             np.zeros(3), W, scales, EPS, np.full(8, 0.6))
    x = be.solve(good).x
    assert x is not None
    # lower > upper: OSQP refuses the data update; the previous answer must not come back.
    bad = AllocationProblem(q, good.command, np.full(8, 0.9), np.full(8, 0.3), np.zeros(3),
                            W, scales, EPS, np.full(8, 0.6))
    sol = be.solve(bad)
    assert sol.x is None and sol.status == "refused" and "refused" in sol.detail


def test_daqp_failed_setup_is_not_cached():
    from gnc.allocation import AllocationProblem
    from gnc.allocation.qp_daqp import DaqpBackend

    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    be = DaqpBackend()
    bad = AllocationProblem(q, np.array([7.9e5, 2e5, 0]), np.full(8, 0.2), np.ones(8),
                            np.zeros(3), W, scales, -1.0, np.full(8, 0.6))
    # eps = -1 makes H indefinite: setup fails and must not poison the next solve.
    be.solve(bad)
    good = AllocationProblem(q, bad.command, bad.lower, bad.upper, np.zeros(3), W, scales,
                             EPS, bad.preferred)
    sol = be.solve(good)
    x = sol.x
    assert sol.found, sol.detail
    ref = reference(q, good.command, good.lower, good.upper, np.zeros(3), scales,
                    good.preferred)
    np.testing.assert_allclose(x, ref, atol=1e-6)


def test_pinv_gain_is_guarded_absolutely():
    """An engine at efficiency 1e-5 with three lit: no runaway gain."""
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    eff = np.ones(8)
    eff[4] = 1e-5
    q = PlantModel(eff).effectiveness(geom)
    lo, hi = np.zeros(8), np.zeros(8)
    lo[[0, 3, 4]], hi[[0, 3, 4]] = 0.2, 1.0
    a = Allocator(backend="pinv", scales=scales, weights=W)
    a.solve(q, [2e5, 0, 0], lo, hi)
    gain = np.abs(a._solver._pinv).max()
    assert gain <= 1.0 / PINV_MIN_SINGULAR + 1e-9
    # The unguarded relative cutoff of numpy's pinv gives thousands.
    qs = q[:, [0, 3, 4]] / scales[:, None]
    assert np.abs(np.linalg.pinv(qs, rcond=1e-6)).max() > 1000


def test_pinv_reports_what_the_clipped_throttles_achieve():
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    # 1.5x the full thrust of all engines: pinv's answer leaves the range.
    r = allocate(q, [1.2e6, 0, 0], lo, hi, backend="pinv", scales=scales)
    assert r.throttle.max() > 1.0  # the paper's command itself is not clipped
    np.testing.assert_allclose(r.achieved, q @ np.clip(r.throttle, lo, hi))
    assert "Fx" in r.unmet_axes


@pytest.mark.parametrize("bad", [
    dict(lower=np.full(7, 0.2)),
    dict(upper=np.ones(9)),
    dict(command=[1.0, 2.0]),
    dict(bias=np.zeros(4)),
])
def test_wrong_shapes_name_the_argument(bad):
    geom = engine_geometry(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    kw = dict(command=[3e5, 0, 0], lower=np.full(8, 0.2), upper=np.ones(8), bias=None)
    kw.update(bad)
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        allocate(q, kw["command"], kw["lower"], kw["upper"], bias=kw["bias"], backend="daqp")


@pytest.mark.parametrize("scales", [[0.0, 1.0, 1.0], [1.0, np.nan, 1.0], [1.0, 1.0]])
def test_bad_scales_are_refused(scales):
    with pytest.raises(ValueError, match="scales"):
        Allocator(backend="daqp", scales=np.asarray(scales))


def test_lower_above_upper_is_invalid_input():
    geom = engine_geometry(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    lo[2] = 0.9
    hi[2] = 0.5
    for b in BOUNDED + ["pinv"]:
        r = allocate(q, [3e5, 0, 0], lo, hi, backend=b)
        assert r.status == "invalid_input" and np.isfinite(r.throttle).all()


def test_nan_command_one_shot_is_flagged_and_mid_range():
    geom = engine_geometry(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    r = allocate(q, [np.nan, 0, 0], np.full(8, 0.2), np.ones(8), backend="osqp")
    assert r.status == "invalid_input" and r.fallback
    np.testing.assert_allclose(r.throttle, 0.6)


def test_nan_command_in_the_loop_holds_the_previous_solution():
    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    a = Allocator(backend="osqp", scales=scales, weights=W)
    good = a.solve(q, [3e5, 1e4, 0], np.full(8, 0.2), np.ones(8))
    r = a.solve(q, [np.nan, 0, 0], np.full(8, 0.2), np.ones(8))
    assert r.status == "invalid_input"
    np.testing.assert_array_equal(r.throttle, good.throttle)


def test_polish_repairs_an_inexact_answer():
    """The front end's KKT check and polish turn a 1e-3-off answer into the exact one."""
    from gnc.allocation import AllocationProblem, kkt_residual, polish

    geom = engine_geometry(VehicleConfig())
    scales = reference_scales(VehicleConfig())
    q = PlantModel.nominal(8).effectiveness(geom)
    prob = AllocationProblem(q, np.array([7.9e5, 2e5, -1e5]), np.full(8, 0.2), np.ones(8),
                             np.zeros(3), W, scales, EPS, np.full(8, 0.6))
    ref = reference(q, prob.command, prob.lower, prob.upper, np.zeros(3), scales,
                    prob.preferred)
    off = np.clip(ref + 1e-3 * np.random.default_rng(0).normal(size=8), 0.2, 1.0)
    assert kkt_residual(prob, off) > 1e-6
    fixed = polish(prob, off)
    assert kkt_residual(prob, fixed) < 1e-9
    np.testing.assert_allclose(fixed, ref, atol=1e-8)
