"""Balanced thrust with a stuck engine that cannot shut (gnc.feasibility), against the
closed form of the ring layout, and the run's infeasible_reason."""

import numpy as np
import pytest

from gnc.config import VehicleConfig
from gnc.feasibility import balanced_thrust
from gnc.vehicle import engine_geometry


@pytest.mark.parametrize("stuck", range(1, 9))
def test_ring_needs_the_opposite_engine_at_full_thrust(stuck):
    # On a ring, only the diametrically opposite engine cancels the stuck one's moment at
    # the least thrust, and with the same arm it must match it: 2 x 100 kN.
    b = balanced_thrust(engine_geometry(VehicleConfig()), stuck)
    assert b.min_thrust_n == pytest.approx(200e3, rel=1e-9)
    assert b.min_lit == ((stuck + 3) % 8 + 1,)
    assert b.max_thrust_n == pytest.approx(800e3, rel=1e-9)
    # Heavier than 53.8 t it could hover on Mars; the 46.4 t lander cannot.
    assert b.hover_mass_limit_kg(3.7183) == pytest.approx(200e3 / 3.7183)


@pytest.mark.parametrize("stuck", range(1, 9))
def test_the_descent_set_is_the_cross_around_the_opposite_engine(stuck):
    """Flying (not just balancing) needs both axes and room above the minimum: the
    opposite engine and the two at 90 deg from it, 240-400 kN on the ring (the opposite
    engine alone, 200 kN, cannot steer; the opposite and its neighbours, 212-233 kN, cannot
    rise 1.5x)."""
    from gnc.feasibility import subset_thrust_range

    geom = engine_geometry(VehicleConfig())
    b = balanced_thrust(geom, stuck, controllable=True, min_range_ratio=1.5)
    opp = (stuck + 3) % 8 + 1
    # Ties: the cross (opposite and +-90 deg) and two other three-engine sets give 240 kN.
    assert opp in b.min_lit and len(b.min_lit) == 3
    assert b.min_thrust_n == pytest.approx(240e3, rel=1e-6)
    lo, hi = subset_thrust_range(geom, stuck, [k - 1 for k in b.min_lit])
    assert hi >= 1.5 * lo
    cross = [opp - 1, (opp + 1) % 8, (opp - 3) % 8]
    assert subset_thrust_range(geom, stuck, cross) == pytest.approx((240e3, 400e3), rel=1e-6)
    # Without the room: the opposite engine and its two neighbours at 45 deg, at the floor
    # (0.2) for the neighbours: 100 (2 + 0.2 (2 - sqrt 2)) kN.
    loose = balanced_thrust(geom, stuck, controllable=True)
    assert loose.min_thrust_n == pytest.approx(1e5 * (2 + 0.2 * (2 - 2 ** 0.5)), rel=1e-6)


def test_stuck_and_cannot_shut_lands_by_terminal_burn_or_says_why_not():
    """In the gravity turn a landing exists and is flown (the terminal burn); in the
    vertical descent the least balanced thrust stops the vehicle above the ground, and the
    run says so."""
    from sim.config import load_scenario
    from sim.run import Simulation

    ours = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp"]
    for engine in (2, 7):
        s = Simulation(load_scenario(None, ours + [f"failure.engine={engine}"]),
                       history=False).run().summary
        assert s["landed"], (engine, s)
        assert s["infeasible_reason"] is None
        assert s["touchdown_pitch_deg"] < 5.0
    late = Simulation(load_scenario(None, ours + ["failure.engine=2", "failure.time_s=53",
                                                  "sim.max_time_s=56"]),
                      history=False).run().summary
    assert not late["landed"]
    assert "no landing exists" in late["infeasible_reason"], late["infeasible_reason"]
    shut = Simulation(load_scenario(None, ["failure.engine=2", "failure.mode=stuck",
                                           "sim.max_time_s=20.5"]),
                      history=False).run().summary
    assert shut["infeasible_reason"] is None


@pytest.mark.parametrize("engine,time_s", [(3, 45.0), (6, 45.0), (7, 50.0)])
def test_a_late_stuck_engine_is_shut_at_once_to_learn_whether_it_can_be(engine, time_s):
    """5.5 s (or 1.5 s) before the gate there is no time for the maneuver first: the engine
    is shut on the detector's word, the re-armed detector finds it still pushing within a
    few tenths of a second, and the terminal burn lands (before this, the maneuver came
    first: 3 of 8 engines at 45 s touched down tilted 5-8 deg, and at 50 s every one turned
    over)."""
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp",
            f"failure.engine={engine}", f"failure.time_s={time_s}"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    first, second = s["detection_times_s"][:2]
    assert second - first < 0.4, s["detection_times_s"]
    assert s["unshuttable_engines"] == [engine] and s["terminal_burn"]
    assert s["landed"], s
    assert s["touchdown_pitch_deg"] < 5.0


def _moment_margin(geom, stuck, lit, direction, thrust_cap_n):
    """Largest moment [N m] along ``direction`` (pitch, yaw) the engines ``lit`` (0-based)
    give with ``stuck`` at full and the total thrust at most ``thrust_cap_n`` (an LP)."""
    from scipy.optimize import linprog

    q = geom.arms * geom.max_thrust_n
    i = stuck - 1
    idx = list(lit)
    d = np.asarray(direction, float)
    res = linprog(-(d @ q[1:, idx]), A_ub=q[0:1, idx],
                  b_ub=[thrust_cap_n - q[0, i] * geom.throttle_max[i]],
                  bounds=[(geom.throttle_min[k], geom.throttle_max[k]) for k in idx],
                  method="highs")
    assert res.status == 0
    return float(d @ (q[1:, idx] @ res.x + q[1:, i] * geom.throttle_max[i]))


@pytest.mark.parametrize("stuck", range(1, 9))
def test_the_terminal_leg_can_turn_the_vehicle_both_ways(stuck):
    """The leg's set turns the vehicle both ways about both axes at 1.2 x its least thrust
    (an LP per direction); the cross (the opposite engine and the two at 90 deg, as small
    a set, 240 kN) cannot turn it one way along the stuck engine's axis: its opposite
    engine is already at full."""
    from gnc.feasibility import subset_thrust_range, terminal_leg_set

    geom = engine_geometry(VehicleConfig())
    lit, lo = terminal_leg_set(geom, stuck)
    i = stuck - 1
    assert set(lit) == {k + 1 for k in range(8)} - {stuck, (i + 1) % 8 + 1, (i - 1) % 8 + 1}
    assert lo <= 1.1 * 240e3
    arm = (geom.arms * geom.max_thrust_n)[1:, i]
    axis = arm / np.linalg.norm(arm)
    perp = np.array([-axis[1], axis[0]])
    for d in (axis, -axis, perp, -perp):
        assert _moment_margin(geom, stuck, [k - 1 for k in lit], d, 1.2 * lo) > 5e3, d
    cross = [(i + 4) % 8, (i + 2) % 8, (i - 2) % 8]
    c_lo, _ = subset_thrust_range(geom, stuck, cross)
    assert c_lo == pytest.approx(240e3, rel=1e-6)
    worst = min(_moment_margin(geom, stuck, cross, d, 1.2 * c_lo) for d in (axis, -axis))
    assert worst < 1.0


def test_balanced_range_of_the_ring():
    """All eight lit: 160-800 kN (every engine at its floor / at full, moments cancel by
    symmetry). One lost: no balanced throttles above the LP's maximum among 20 000 random
    balanced ones (each found by moving two engines to cancel the moment), and the LP's
    answer itself balances."""
    from gnc.feasibility import balanced_range

    geom = engine_geometry(VehicleConfig())
    q = geom.arms * geom.max_thrust_n
    lo, hi = balanced_range(q, range(8), geom.throttle_min, geom.throttle_max)
    assert (lo, hi) == pytest.approx((160e3, 800e3), rel=1e-9)
    lit = list(range(1, 8))
    lo7, hi7 = balanced_range(q, lit, geom.throttle_min, geom.throttle_max)
    assert 160e3 < lo7 < hi7 < 700e3
    rng = np.random.default_rng(5)
    best = 0.0
    for _ in range(20000):
        t = rng.uniform(0.2, 1.0, 7)
        a, b = rng.choice(7, 2, replace=False)
        # solve the two chosen throttles so that the pitch and yaw moments vanish
        m = q[1:, lit]
        rest = [k for k in range(7) if k not in (a, b)]
        try:
            x = np.linalg.solve(m[:, [a, b]], -m[:, rest] @ t[rest])
        except np.linalg.LinAlgError:
            continue
        if (x >= 0.2).all() and (x <= 1.0).all():
            t[[a, b]] = x
            best = max(best, float(q[0, lit] @ t))
    assert 0.8 * hi7 < best <= hi7 * (1 + 1e-9)


def test_guidance_is_told_what_the_lit_engines_give_balanced():
    """Two adjacent engines locked out: the six give about 57 % of their full thrust with
    zero moment, and the gravity turn's throttle is capped there; one engine out leaves
    about 85 %, above the turn's own 0.8 cap, so single failures fly as before."""
    from gnc.feasibility import balanced_range
    from gnc.flight_software import build_flight_software
    from sim.config import load_scenario
    from sim.maneuvers import maneuver_for
    from sim.run import initial_state, planet_model

    scn = load_scenario()
    init = initial_state(scn)
    fsw = build_flight_software(scn.vehicle, scn.guidance, scn.control, scn.allocation,
                                scn.adaptation, planet_model(scn), init.r_m, init.v_mps,
                                init.q, init.omega_radps, init.plane_normal,
                                maneuver=maneuver_for(scn))
    fsw.step()
    assert fsw.guidance.balanced_share == pytest.approx(1.0)
    q = fsw._q_eff
    for out, share in (([0, 1], 0.572), ([0], 0.845)):
        fsw.locked_out[:] = False
        fsw.locked_out[out] = True
        fsw.step()
        lit = [k for k in range(8) if k not in out]
        _, hi = balanced_range(q, lit, fsw.geom.throttle_min, fsw.geom.throttle_max)
        assert fsw.guidance.balanced_share == pytest.approx(hi / q[0, lit].sum(), rel=1e-9)
        assert fsw.guidance.balanced_share == pytest.approx(share, abs=1e-3)
