"""The planned braking of a turn short of thrust (gnc.braking_plan), against independent
truths: its own plan integrated by an ODE solver, a second solver (CVXPY on the same
problem), and the analytic stopping distance of an upright braking."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gnc.braking_plan import (
    PLANE_MARGIN_M,
    UPRIGHT_RATE_DEG_S,
    UPRIGHT_S,
    UPRIGHT_TILT_DEG,
    _radii,
    least_share_plan,
    plan_braking,
    solve_fixed_time,
    tilt_bounds_deg,
)

G = 3.71
# Two engines lost in the turn: the state at the second loss (30 s), 433 kN balanced.
STATE = dict(height=1456.8, v_across=155.9, v_up=-118.3, gate_speed=2.5, g=G,
             accel0=433e3 / 42300.0, mdot_over_m=433e3 / (360 * 9.80665) / 42300.0)


def _fly(plan, height, v_across, v_up):
    """The plan's accelerations integrated with gravity (RK45, tight tolerances)."""
    n = len(plan.accel_mps2)
    dt = plan.t_f_s / n

    def f(t, y):
        a = plan.accel_mps2[min(int(t / dt), n - 1)]
        return [y[2], y[3], a[0], a[1] - G]

    edges = np.arange(n + 1) * dt
    y = np.array([0.0, height, v_across, v_up])
    heights = [height]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        y = solve_ivp(f, (a, b - 1e-12), y, rtol=1e-10, atol=1e-9).y[:, -1]
        heights.append(y[1])
    return y, np.array(heights)


def test_the_plan_flown_meets_the_gate_at_the_gate_velocity():
    plan = plan_braking(**STATE)
    assert plan is not None and plan.gate_error_mps < 1e-3
    y, heights = _fly(plan, STATE["height"], STATE["v_across"], STATE["v_up"])
    assert abs(y[1]) < 0.05  # at the gate plane
    assert abs(y[2]) < 0.01 and abs(y[3] + STATE["gate_speed"]) < 0.01
    assert heights.min() > -0.05  # never below it before
    # ... nor near it before a descent at the gate speed would reach it (the plan's nodes).
    t_nodes = np.arange(len(heights)) * plan.t_f_s / len(plan.accel_mps2)
    floor = np.minimum(PLANE_MARGIN_M, STATE["gate_speed"] * (plan.t_f_s - t_nodes))
    assert np.all(heights[1:-1] >= floor[1:-1] - 0.05)
    # Every interval within its disc; the last UPRIGHT_S upright.
    limit = _radii(plan.t_f_s, len(plan.accel_mps2), STATE["accel0"], STATE["mdot_over_m"])
    assert np.all(np.hypot(*plan.accel_mps2.T) <= limit * (1 + 1e-6))
    dt = plan.t_f_s / len(plan.accel_mps2)
    last = plan.accel_mps2[(np.arange(len(limit)) + 1) * dt > plan.t_f_s - UPRIGHT_S]
    tilt = np.degrees(np.arctan2(np.abs(last[:, 0]), last[:, 1]))
    assert np.all(tilt <= UPRIGHT_TILT_DEG + 1e-3)


@pytest.mark.parametrize("t_f", [24.0, 30.0, 12.0])
def test_a_second_solver_finds_the_same_optimum(t_f):
    """CVXPY (its own conic form, Clarabel or ECOS underneath) on the problem as the
    docstring states it: the same cost, or the same verdict of no plan."""
    import cvxpy as cp

    s = STATE
    n = 20
    dt = t_f / n
    r = _radii(t_f, n, s["accel0"], s["mdot_over_m"])
    a = cp.Variable((n, 2))
    k = np.arange(n)
    v_end = np.array([s["v_across"], s["v_up"] - G * t_f]) + dt * cp.sum(a, axis=0)
    z = [s["height"] + s["v_up"] * m * dt - 0.5 * G * (m * dt) ** 2
         + cp.sum(cp.multiply(dt * dt * (m - k[:m] - 0.5), a[:m, 1])) for m in range(1, n + 1)]
    floor = [min(PLANE_MARGIN_M, s["gate_speed"] * (t_f - m * dt), s["height"])
             for m in range(1, n)]
    cons = [cp.norm(a, 2, axis=1) <= r, z[-1] == 0] + \
        [zz >= f for zz, f in zip(z[:-1], floor, strict=True)]
    for j in k:  # upright in the last UPRIGHT_S, coming upright at UPRIGHT_RATE_DEG_S
        to_go = t_f - (j + 1) * dt
        deg = UPRIGHT_TILT_DEG + (0.0 if to_go < UPRIGHT_S else
                                  UPRIGHT_RATE_DEG_S * (to_go - UPRIGHT_S))
        if deg < 85.0:
            cons.append(cp.abs(a[j, 0]) <= math.tan(math.radians(deg)) * a[j, 1])
    from gnc.braking_plan import FUEL_WEIGHT
    cost = cp.norm(v_end - np.array([0.0, -s["gate_speed"]])) + \
        FUEL_WEIGHT * dt * cp.sum(cp.norm(a, 2, axis=1))
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve()
    ours = solve_fixed_time(t_f, **STATE)
    if prob.status == "infeasible":
        assert ours is None
    else:
        assert ours is not None
        assert ours[0] == pytest.approx(prob.value, abs=1e-4, rel=1e-5)


@pytest.mark.parametrize("share,lands", [(1.04, True), (0.96, False)])
def test_upright_braking_meets_the_analytic_stopping_distance(share, lands):
    """Straight down, no flow: a constant deceleration a - g from v0 reaches the gate
    speed in (v0^2 - v_g^2) / (2 (a - g)). A little more thrust than that needs: met; a
    little less: not, and the error is near the analytic speed left at the plane."""
    h, v0, vg = 400.0, 60.0, 2.5
    need = G + (v0 * v0 - vg * vg) / (2 * h)
    plan = plan_braking(h, 0.0, -v0, vg, G, share * need, 0.0)
    assert plan is not None
    if lands:
        assert plan.gate_error_mps < 1e-3
    else:
        left = math.sqrt(v0 * v0 - 2 * (share * need - G) * h)
        assert plan.gate_error_mps == pytest.approx(left - vg, rel=0.05)


def test_less_thrust_never_meets_the_gate_better():
    errors = [plan_braking(**{**STATE, "accel0": STATE["accel0"] * f}).gate_error_mps
              for f in (0.7, 0.8, 0.9, 1.0)]
    assert errors[0] > errors[1] > errors[2] >= errors[3] - 1e-6 and errors[0] > 10.0


def test_the_plan_is_held_per_interval():
    plan = plan_braking(**STATE)
    n = len(plan.accel_mps2)
    dt = plan.t_f_s / n
    assert np.array_equal(plan.accel_at(0.0), plan.accel_mps2[0])
    assert np.array_equal(plan.accel_at(2.5 * dt), plan.accel_mps2[2])
    assert np.array_equal(plan.accel_at(10 * plan.t_f_s), plan.accel_mps2[-1])


def test_the_plan_keeps_off_the_gate_plane_until_its_last_seconds():
    """Pair 1 / 3 lost at 37 s, the state 9 s into its braking: the least-propellant plan
    free to touch the gate plane flies across it at 0 m (the vehicle, a little below the
    plan, met the gate altitude there at 25 m/s across); kept PLANE_MARGIN_M above it, the
    flown plan stays there until a descent at the gate speed would reach the plane."""
    state = dict(height=81.0, v_across=76.4, v_up=-26.57, gate_speed=2.5, g=G, accel0=10.6,
                 mdot_over_m=0.003)

    def lowest_early(plan):
        _, heights = _fly(plan, state["height"], state["v_across"], state["v_up"])
        t = np.arange(len(heights)) * plan.t_f_s / len(plan.accel_mps2)
        early = (t > 0.0) & (t < plan.t_f_s - PLANE_MARGIN_M / state["gate_speed"])
        return heights[early].min()

    plan = plan_braking(**state)
    assert plan is not None and plan.gate_error_mps < 1e-3
    assert lowest_early(plan) >= PLANE_MARGIN_M - 0.05
    hugging = plan_braking(**state, margin_m=0.0)
    assert hugging is not None and lowest_early(hugging) < 0.5


def test_the_least_share_that_meets_is_found_to_its_resolution():
    """Pair 1 / 3 at its second loss at 40 s: 90 % of the thrust misses the gate
    velocity by 50 m/s, all of it meets it. The bisection's share meets; one resolution
    step less misses; the plan it returns is the plan on that share."""
    args = (463.1, 68.31, -75.92, 2.5, 3.717)
    full_accel, mdot = 10.59, 0.003
    assert plan_braking(*args, 0.9 * full_accel, mdot).gate_error_mps > 10.0
    full = plan_braking(*args, full_accel, mdot)
    assert full.gate_error_mps < 0.5
    plan, share = least_share_plan(full, *args, full_accel, mdot, 0.9, 5, 0.5)
    step = 0.1 / 2 ** 5
    assert 0.9 < share < 1.0 - step  # less than all of it: a margin kept
    assert plan.gate_error_mps <= 0.5
    again = plan_braking(*args, share * full_accel, mdot)
    assert again.t_f_s == pytest.approx(plan.t_f_s) and again.gate_error_mps <= 0.5
    assert plan_braking(*args, (share - step) * full_accel, mdot).gate_error_mps > 0.5


# A 433 kN pair lost at 38 s, its fall stopped first: 10.3 m above the gate plane, 60.8 m/s
# across, sinking at 1 m/s, on all of the thrust (10.96 m/s^2).
HOVERING = dict(height=10.3, v_across=60.84, v_up=-0.99, gate_speed=2.5, g=G,
                accel0=10.96, mdot_over_m=0.0033)


def test_the_plan_comes_upright_no_faster_than_its_rate(monkeypatch):
    """Braking 60 m/s across from a hover takes 70 deg of tilt. The plan comes upright
    within ``tilt_bounds_deg`` (5 deg in its last 3 s, 15 deg more per second before);
    free of the rate, it went from 63 deg to upright in one interval (135 deg/s), which
    the vehicle then spent seconds turning through, braking all the while."""
    import gnc.braking_plan as bp

    bounds = tilt_bounds_deg(12.0, 20)
    to_go = 12.0 - (np.arange(20) + 1) * 0.6
    want = np.where(to_go < UPRIGHT_S, UPRIGHT_TILT_DEG,
                    np.minimum(UPRIGHT_TILT_DEG + UPRIGHT_RATE_DEG_S * (to_go - UPRIGHT_S),
                               85.0))
    np.testing.assert_allclose(bounds, want, atol=1e-9)
    plan = plan_braking(**HOVERING)
    assert plan is not None and plan.gate_error_mps < 1e-3
    tilt = np.degrees(np.arctan2(np.abs(plan.accel_mps2[:, 0]), plan.accel_mps2[:, 1]))
    assert tilt.max() > 65.0  # it does brake tilted
    assert np.all(tilt <= tilt_bounds_deg(plan.t_f_s) + 1e-3)
    y, heights = _fly(plan, HOVERING["height"], HOVERING["v_across"], HOVERING["v_up"])
    assert abs(y[1]) < 0.05 and abs(y[2]) < 0.01 and abs(y[3] + 2.5) < 0.01
    monkeypatch.setattr(bp, "UPRIGHT_RATE_DEG_S", 1e6)
    free = plan_braking(**HOVERING)
    free_tilt = np.degrees(np.arctan2(np.abs(free.accel_mps2[:, 0]), free.accel_mps2[:, 1]))
    dt = free.t_f_s / len(free_tilt)
    assert np.abs(np.diff(free_tilt)).max() / dt > 5 * UPRIGHT_RATE_DEG_S
