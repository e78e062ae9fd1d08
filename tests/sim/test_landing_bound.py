"""The point-mass landing bound (sim.landing_bound) against a closed form, a second
formulation on a second solver, an integration of its own answer, and flown pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.landing_bound import intervals, least_share, share_at

G = 3.711
ENVELOPE = (1.4, 3.4, 1.4)  # down min, down max, across max [m/s]


@pytest.mark.parametrize("h, v0, a0", [(500.0, 60.0, 10.0), (120.0, 30.0, 9.0),
                                       (900.0, 95.0, 11.5)])
def test_an_upright_braking_needs_the_closed_forms_share(h, v0, a0):
    """Constant mass, nothing across: the least peak thrust that stops the fall lands at
    the envelope's fastest speed on a constant deceleration, ``((v0^2 - v^2) / 2h + g) /
    a0``; the held intervals can only ask a little more."""
    v_land = ENVELOPE[1]
    exact = ((v0 * v0 - v_land * v_land) / (2.0 * h) + G) / a0
    got = least_share(h, 0.0, v0, a0, 0.0, G, *ENVELOPE)
    assert exact - 1e-6 <= got.share <= exact * 1.005


def _integrate(bound, h, v_across, v_down, g):
    """The point mass flown on the bound's held accelerations (scipy's RK45, tight):
    heights at the interval ends and the final state."""
    n = len(bound.accel_mps2)
    dt = bound.t_f_s / n

    def f(t, y):
        k = min(int(t / dt), n - 1)
        ax, ay = bound.accel_mps2[k]
        return [y[2], y[3], ax, ay - g]

    y = np.array([0.0, h, v_across, -v_down])
    heights = []
    for k in range(n):
        sol = solve_ivp(f, (k * dt, (k + 1) * dt), y, rtol=1e-10, atol=1e-9,
                        first_step=dt / 4)
        y = sol.y[:, -1]
        heights.append(y[1])
    return np.array(heights), y


@pytest.mark.parametrize("h, va, vd, a0, mdm", [(923.0, 110.9, 99.6, 9.61, 0.0027),
                                                (300.0, 46.8, 61.1, 10.2, 0.003),
                                                (1469.0, 155.9, 118.3, 9.5, 0.0026)])
def test_the_bounds_own_history_lands_a_point_mass_inside_its_share(h, va, vd, a0, mdm):
    """Flown by an integrator, the history the bound answers with stays above the ground
    at every interval's end, meets it inside the envelope, and never asks more than the
    share of the thrust over the least mass each interval can end at."""
    b = least_share(h, va, vd, a0, mdm, G, *ENVELOPE)
    assert 0.5 < b.share < 1.0
    heights, y = _integrate(b, h, va, vd, G)
    assert heights[:-1].min() > -1e-3 and abs(heights[-1]) < 1e-3
    assert ENVELOPE[0] - 1e-3 <= -y[3] <= ENVELOPE[1] + 1e-3
    assert abs(y[2]) <= ENVELOPE[2] + 1e-3
    n = len(b.accel_mps2)
    t_end = (np.arange(n) + 1) * b.t_f_s / n
    r = a0 / (1.0 - mdm * t_end)
    assert np.all(np.linalg.norm(b.accel_mps2, axis=1) <= b.share * r * (1 + 1e-6) + 1e-6)


def test_a_second_formulation_on_a_second_solver_gives_the_same_share():
    """The fixed-time program written again in cvxpy, heights as sums of the
    accelerations (no state variables), and solved by SCS: the same least share."""
    cp = pytest.importorskip("cvxpy")
    rng = np.random.default_rng(7)
    for _ in range(4):
        h = rng.uniform(150.0, 1200.0)
        va, vd = rng.uniform(10.0, 150.0), rng.uniform(30.0, 110.0)
        a0, mdm = rng.uniform(8.5, 12.0), rng.uniform(0.0, 0.004)
        t_f = rng.uniform(1.2, 2.5) * 2.0 * h / vd
        ours = share_at(t_f, h, va, vd, a0, mdm, G, *ENVELOPE, dv_budget_mps=900.0,
                        dry_fraction=0.6)
        n = intervals(t_f)
        dt = t_f / n
        a, s = cp.Variable((n, 2)), cp.Variable()
        r = a0 / np.maximum(1.0 - mdm * (np.arange(n) + 1) * dt, 0.6)
        # The height at the end of interval m: h - vd t - g t^2 / 2 + sum over j <= m of
        # a_j dt^2 (m - j + 1/2).
        w = np.array([[(m - j + 0.5) * dt * dt if j <= m else 0.0 for j in range(n)]
                      for m in range(n)])
        t = (np.arange(n) + 1) * dt
        height = h - vd * t - 0.5 * G * t * t + w @ a[:, 1]
        v_up = -vd - G * t_f + dt * cp.sum(a[:, 1])
        v_x = va + dt * cp.sum(a[:, 0])
        cons = [height[:-1] >= 0, height[-1] == 0, cp.abs(v_x) <= ENVELOPE[2],
                v_up <= -ENVELOPE[0], v_up >= -ENVELOPE[1],
                cp.norm(a, axis=1) <= s * r, dt * cp.sum(cp.norm(a, axis=1)) <= 900.0]
        prob = cp.Problem(cp.Minimize(s), cons)
        prob.solve(solver=cp.SCS, eps=1e-9, max_iters=200000)
        assert ours is not None  # every draw lands at some share
        assert prob.status in ("optimal", "optimal_inaccurate")
        assert ours[0] == pytest.approx(float(s.value), rel=2e-3)


def test_too_little_propellant_leaves_no_share_that_lands():
    """A velocity budget below what the braking needs: no share lands (infinite); with
    enough of it, the share of the braking."""
    enough = least_share(500.0, 0.0, 60.0, 10.0, 0.0, G, *ENVELOPE, dv_budget_mps=2000.0)
    short = least_share(500.0, 0.0, 60.0, 10.0, 0.0, G, *ENVELOPE, dv_budget_mps=40.0)
    assert math.isfinite(enough.share) and enough.share < 0.8
    assert math.isinf(short.share) and short.accel_mps2 is None


def test_bad_states_are_refused_by_name():
    with pytest.raises(ValueError, match="height_m"):
        least_share(0.0, 0.0, 10.0, 10.0, 0.0, G, *ENVELOPE)


def _pair(first: int, second: int, first_s: float, second_s: float):
    from dataclasses import replace

    from gnc.config import FailureConfig
    from sim.config import load_scenario
    from sim.run import Simulation
    from sim.studies.compare import _method_overrides

    scn = load_scenario(None, [*_method_overrides(first, "loss", "ours"),
                               f"failure.time_s={first_s!r}"])
    scn = replace(scn, failures=(FailureConfig(engine=second, mode="loss",
                                               time_s=second_s),))
    return scn, Simulation(scn, history=False).run().summary


def test_flown_pairs_sit_on_their_side_of_the_bound():
    """Engines 1 and 2 lost at 15 and 35 s crash with a landing in reach of a point mass
    (93 % of the 400 kN the six give balanced: no infeasible_reason, the summary says how
    near); 1 and 5 land, on less than that. A landing is a point-mass landing too: its
    share is below one."""
    from sim.run import point_mass_share_of

    scn, missed = _pair(1, 2, 15.0, 35.0)
    assert not missed["landed"] and missed["infeasible_reason"] is None
    assert 0.9 < missed["point_mass_thrust_share"] < 1.0
    assert point_mass_share_of(scn, missed) == pytest.approx(
        missed["point_mass_thrust_share"], rel=1e-9)
    assert [st["time_s"] for st in missed["failure_states"]] == [15.0, 35.0]
    scn, landed = _pair(1, 5, 15.0, 35.0)
    assert landed["landed"] and math.isnan(landed["point_mass_thrust_share"])
    share = point_mass_share_of(scn, landed)
    assert share < missed["point_mass_thrust_share"] and share < 1.0


def test_a_share_above_one_by_the_margin_says_no_landing_exists():
    """Above ``1 + NO_LANDING_MARGIN`` the reason names the state, the thrust and the
    share; inside the margin (the intervals' restriction, a moment's excess) it says
    nothing; with no share at all, the propellant."""
    from sim.run import NO_LANDING_MARGIN, _no_point_mass_landing

    st = dict(altitude_m=300.0, vertical_speed_mps=61.1, horizontal_speed_mps=46.8)
    why = _no_point_mass_landing((1.1, 441e3, 43.0, st))
    assert "110 %" in why and "441 kN" in why and "43 s" in why and \
        why.endswith("no landing exists")
    assert _no_point_mass_landing((1.0 + 0.5 * NO_LANDING_MARGIN, 441e3, 43.0, st)) is None
    assert _no_point_mass_landing((0.93, 441e3, 43.0, st)) is None
    assert "propellant" in _no_point_mass_landing((math.inf, 441e3, 43.0, st))
    assert _no_point_mass_landing(None) is None


def test_the_point_mass_bound_agrees_with_the_upright_bound_where_no_landing_exists():
    """Engines 1 and 2 lost at 25 and 45 s: the upright bound (sim.run._no_stop) says no
    landing exists; the point mass, free to tilt, needs more than all the thrust too (two
    bounds worked out apart, on the same side of one)."""
    _, s = _pair(1, 2, 25.0, 45.0)
    assert not s["landed"] and "braking upright" in (s["infeasible_reason"] or "")
    assert 1.0 < s["point_mass_thrust_share"] < 1.1
