"""Balanced thrust with a stuck engine that cannot shut (gnc.feasibility), against the
closed form of the ring layout, and the run's infeasible_reason."""

import itertools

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


def test_balanced_range_answers_a_changed_problem_afresh():
    """The LPs' answers are kept per problem: asked again, the same numbers; with one
    efficiency, one bound or the lit set changed, the answer of a fresh LP (scipy's
    linprog on the problem as posed), never the one kept for the other problem."""
    from scipy.optimize import linprog

    from gnc.feasibility import balanced_range

    geom = engine_geometry(VehicleConfig())
    q = geom.arms * geom.max_thrust_n
    lo, hi = np.array(geom.throttle_min, float), np.array(geom.throttle_max, float)

    def fresh(q, lit, lower, upper):
        out = [float(q[0, lit] @ linprog(s * q[0, lit], A_eq=q[1:, lit], b_eq=np.zeros(2),
                                         bounds=list(zip(lower[lit], upper[lit], strict=True)),
                                         method="highs").x) for s in (1.0, -1.0)]
        return tuple(out)

    lit = [1, 2, 3, 4, 5, 6, 7]
    first = balanced_range(q, lit, lo, hi)
    assert balanced_range(q, lit, lo, hi) == first == pytest.approx(fresh(q, lit, lo, hi))
    weak = q.copy()
    weak[:, 4] *= 0.6
    lo_up = lo.copy()
    lo_up[3] = 0.5
    for args in ((weak, lit, lo, hi), (q, lit, lo_up, hi), (q, lit[1:], lo, hi)):
        got = balanced_range(*args)
        assert got == pytest.approx(fresh(*args), rel=1e-9)
        assert got != pytest.approx(first, rel=1e-6)


def test_guidance_is_told_what_the_lit_engines_give_balanced(nominal_fsw):
    """Two adjacent engines locked out: the six give about 57 % of their full thrust with
    zero moment, and the gravity turn's throttle is capped there; one engine out leaves
    about 85 %, above the turn's own 0.8 cap, so single failures fly as before."""
    from gnc.feasibility import balanced_range

    fsw = nominal_fsw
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


@pytest.mark.parametrize("bias_fx", [0.12, -0.08])
def test_guidance_flies_the_models_axial_force_with_its_bias(bias_fx, nominal_fsw):
    """The model's axial force bias counts in the full thrust guidance throttles against
    and in the balanced share (the allocation takes the bias from the command): an
    estimate in noise reads the efficiencies low and the bias high, and the engines' sum
    alone left a turn at its ceiling short of thrust. The mass flow stays the engines'."""
    from gnc.feasibility import balanced_range
    from gnc.vehicle import PlantModel

    fsw = nominal_fsw
    eff = np.array([1.0, 0.0, 0.97, 1.02, 0.95, 1.0, 1.01, 0.98])
    fsw.locked_out[1] = True
    fsw.plant = PlantModel(eff, np.array([bias_fx, 0.01, -0.02]))
    fsw._q_eff = fsw.plant.effectiveness(fsw.geom)
    out = fsw.step()
    lit = np.flatnonzero(~fsw.locked_out)
    engines = float(fsw._q_eff[0, lit].sum())
    b = bias_fx * fsw.scales[0]
    # Guidance's throttle is its thrust over the full thrust it was handed.
    assert out.guidance.thrust_n / out.guidance.throttle == pytest.approx(engines + b,
                                                                          rel=1e-12)
    _, hi = balanced_range(fsw._q_eff, lit, fsw.geom.throttle_min, fsw.geom.throttle_max)
    assert fsw.guidance.balanced_share == pytest.approx((hi + b) / (engines + b), rel=1e-12)
    thrust_full, isp, flow = fsw._lit_thrust(fsw._q_eff, eff, ~fsw.locked_out)
    assert thrust_full / (isp * 1.0) == pytest.approx(float(flow[lit].sum()), rel=1e-12)


def _bvls_miss(geom, stuck, lit, thrust_n, moment_nm):
    """Smallest residual [N, N m, relative to 100 kN] of thrust and moment the engines
    ``lit`` (0-based) can give with ``stuck`` at full: scipy's bounded least squares."""
    from scipy.optimize import lsq_linear

    q = geom.arms * geom.max_thrust_n
    i = stuck - 1
    target = np.array([thrust_n, *moment_nm]) - q[:, i] * geom.throttle_max[i]
    res = lsq_linear(q[:, lit], target, bounds=(np.asarray(geom.throttle_min)[lit],
                                                np.asarray(geom.throttle_max)[lit]),
                     method="bvls", tol=1e-14)
    return float(np.linalg.norm(res.fun)) / 1e5


@pytest.mark.parametrize("stuck", [1, 6])
def test_steering_range_against_bounded_least_squares(stuck):
    """Inside a set's steering range every corner moment (the margin either way about
    pitch and about yaw) is met exactly at that thrust by throttles in their bounds (BVLS,
    an independent solver); just outside it one corner is not."""
    from gnc.feasibility import steering_margin_nm, steering_sets

    geom = engine_geometry(VehicleConfig())
    dm = steering_margin_nm(geom)
    corners = [(dm, 0.0), (-dm, 0.0), (0.0, dm), (0.0, -dm)]
    front = steering_sets(geom, stuck)
    assert len(front) >= 4
    for lit, lo, hi in front[:4]:
        idx = [k - 1 for k in lit]
        for thrust in (lo * (1 + 1e-6), 0.5 * (lo + hi), hi * (1 - 1e-6)):
            assert max(_bvls_miss(geom, stuck, idx, thrust, m) for m in corners) < 1e-6
        for thrust in (lo * (1 - 2e-3), hi * (1 + 2e-3)):
            assert max(_bvls_miss(geom, stuck, idx, thrust, m) for m in corners) > 1e-4


@pytest.mark.parametrize("stuck", range(1, 9))
def test_the_least_set_that_steers_both_ways(stuck):
    """The opposite engine and its two neighbours balance the stuck one at 211.7 kN and
    steer both ways a little above it (the margin costs 5 kN); the cross (opposite and
    +-90 deg) never does, whatever the thrust: its opposite engine is held at full. The
    leg picks, for the thrust it needs, the set whose range holds it best."""
    from gnc.feasibility import leg_set_for, steering_margin_nm, steering_range, steering_sets

    geom = engine_geometry(VehicleConfig())
    i = stuck - 1
    front = steering_sets(geom, stuck)
    lit, lo, hi = front[0]
    assert set(lit) == {(i + 4) % 8 + 1, (i + 3) % 8 + 1, (i + 5) % 8 + 1}
    floor = 1e5 * (2 + 0.2 * (2 - 2 ** 0.5))
    assert floor < lo < floor + 6e3 and hi < 240e3
    assert [r[1] for r in front] == sorted(r[1] for r in front)
    assert all(a[2] < b[2] for a, b in zip(front[:-1], front[1:], strict=True))
    cross = [(i + 4) % 8, (i + 2) % 8, (i - 2) % 8]
    assert np.isnan(steering_range(geom, stuck, cross, steering_margin_nm(geom))[0])
    for need in (200e3, 240e3, 300e3, 450e3):
        best = leg_set_for(front, need)
        score = min(need / best[1], best[2] / need)
        assert all(min(need / r[1], r[2] / need) <= score for r in front)
    assert leg_set_for(front, 200e3) == front[0]  # below every range: the floor's set


@pytest.mark.parametrize("engine,time_s", [(2, 49.5), (5, 49.3), (1, 50.2), (4, 50.4)])
def test_stuck_1_to_2_s_before_the_gate_lands(engine, time_s):
    """Found 1-2 s before the gate, the stuck engine leaves seconds, not a descent: the
    leg's set is chosen for the thrust the state needs (the one planned stopped the
    vehicle above the ground at 50.5 s), and the leg tilts by time to go, not height (a
    schedule in height took the tilt away while the ground was still seconds off: these
    touched down at 1.8-2.6 m/s across). Until the shut-down is seen to take, the gravity
    turn brakes no harder than its least throttle: at 50.4 s, 0.2 s of its braking was the
    landing."""
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp",
            f"failure.engine={engine}", f"failure.time_s={time_s}"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["terminal_burn"] and s["infeasible_when_known_reason"] is None
    assert s["landed"], s


@pytest.mark.parametrize("engine,time_s", [(1, 50.6), (4, 50.45), (8, 50.5), (6, 50.65)])
def test_the_last_leg_flies_thrust_first(engine, time_s, monkeypatch):
    """A second before the gate the leg's engines steer at their thrust floor: righting the
    turn's 16 deg tilt attitude-first took 250-280 kN where the leg asked 235, the vehicle
    fell below the floor-thrust braking curve and stopped above the ground (engine 1 at
    50.5 s climbed away) or touched at 0.6-1.3 m/s, under the envelope. Thrust first in the
    leg (``allocation.leg_weights``) lands these; with the vertical descent's weights they
    do not (checked here), and no flight without a leg sees the leg's weights."""
    import gnc.flight_software as fsw_module
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp",
            f"failure.engine={engine}", f"failure.time_s={time_s}"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["terminal_burn"] and s["landed"], s
    # On the set chosen at the leg's start (a set that reaches lower, taken later, lands
    # some of these whatever the weights).
    monkeypatch.setattr(fsw_module, "LEG_RESET_MIN_S", float("inf"))
    old = Simulation(load_scenario(None, sets + ["allocation.leg_weights=[10, 10, 10]"]),
                     history=False).run().summary
    assert not old["landed"]


@pytest.mark.parametrize("engine,time_s", [(2, 50.5), (1, 50.5), (4, 50.5)])
def test_the_last_leg_changes_to_a_set_that_reaches_lower(engine, time_s, monkeypatch):
    """Found half a second before the gate, the leg's set is chosen for the braking the
    state needs then; a second later the leg needs less than that set's least balanced
    thrust (some 200 kN against a 146 kN weight): on it the vehicle braked to 1.0 m/s at
    the ground and tilted 7.7 deg, the moment it could not balance at the floor. A set
    that reaches lower, taken while there is a second to settle, lands; kept, it does not
    (on the leg's tilt of session 16, 20 deg: at 30 engines 1 and 4 land on the set they
    began with, engine 2 still does not)."""
    import gnc.flight_software as fsw_module
    import gnc.guidance as guidance_module
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp",
            f"failure.engine={engine}", f"failure.time_s={time_s}"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["terminal_burn"] and s["leg_set_changes"] >= 1
    assert s["landed"], s
    monkeypatch.setattr(fsw_module, "LEG_RESET_MIN_S", float("inf"))  # never change
    monkeypatch.setattr(guidance_module, "LEG_TILT_DEG", 20.0)
    kept = Simulation(load_scenario(None, sets), history=False).run().summary
    assert kept["leg_set_changes"] == 0 and not kept["landed"]


def test_leg_weights_touch_only_a_terminal_leg():
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.engine=6", "allocation.backend=osqp"]
    a, b = (Simulation(load_scenario(None, sets + extra), history=False).run().summary
            for extra in ([], ["allocation.leg_weights=[1, 5, 5]"]))
    assert not a["terminal_burn"]
    assert a["touchdown_speed_mps"] == b["touchdown_speed_mps"]
    assert a["touchdown_pitch_deg"] == b["touchdown_pitch_deg"]


def test_no_landing_once_known_is_said():
    """Stuck at 50.8 s, found unshuttable 0.30 s later (0.28 s before the detector's lag
    allowance covered each engine's own lag: an engine just shut may still push through
    its lag, so the one that does not stop is seen a flight-software step later): the
    gravity turn brakes hard by then and the least steering thrust stops the vehicle above
    the ground. A landing existed at the failure (infeasible_reason is None); the run says
    there was none left when it was known."""
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp",
            "failure.engine=3", "failure.time_s=50.8", "sim.max_time_s=60"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["infeasible_reason"] is None
    assert "no landing exists" in s["infeasible_when_known_reason"]
    assert "found unshuttable at 51.10 s" in s["infeasible_when_known_reason"]


def test_the_wait_for_the_shut_down_is_kept_within_a_second_of_the_gate(monkeypatch):
    """Engine 6 stuck at 50.5 s and cannot shut, found 0.52 s before the gate: braking
    hard while the flight software learns that the engine does not stop takes the speed
    the terminal burn needs (without the wait the vehicle stopped above the ground, climbed
    and fell at 113 m/s). ``CONFIRM_HOLD_WITHIN_S`` keeps the wait there."""
    import gnc.flight_software as fsw
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp",
            "failure.engine=6", "failure.time_s=50.5"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["terminal_burn"] and s["landed"], s
    monkeypatch.setattr(fsw, "CONFIRM_HOLD_WITHIN_S", 0.0)
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert not s["landed"]


def test_a_late_stuck_engine_that_shuts_still_lands_after_the_held_braking():
    """The held braking costs a stuck engine that does shut 0.35 s of the turn's braking
    1 s before the gate; the turn makes it up on the other seven."""
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "allocation.backend=osqp", "failure.engine=1",
            "failure.time_s=50.4"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert not s["terminal_burn"] and s["unshuttable_engines"] == []
    assert s["landed"], s


@pytest.mark.parametrize("pitch_nm, yaw_nm", [(0.3, 0.0), (-0.25, 0.4), (0.0, 0.0)])
def test_balanced_range_to_a_given_moment_on_a_cross(pitch_nm, yaw_nm):
    """Four unit engines on a cross (arm 1 m): balanced to pitch m_p and yaw m_y, each pair
    gives its moment by the difference of its throttles, so the most is 4 - |m_p| - |m_y|
    (the far engine of each pair at full) and the least 4 x 0.2 + |m_p| + |m_y|."""
    from gnc.feasibility import balanced_range

    q = np.array([[1.0, 1.0, 1.0, 1.0],
                  [1.0, -1.0, 0.0, 0.0],
                  [0.0, 0.0, 1.0, -1.0]])
    m = abs(pitch_nm) + abs(yaw_nm)
    lo, hi = balanced_range(q, range(4), np.full(4, 0.2), np.ones(4), (pitch_nm, yaw_nm))
    assert hi == pytest.approx(4.0 - m, abs=1e-9)
    assert lo == pytest.approx(0.8 + m, abs=1e-9)
    # The largest alone is the same LP's answer, and says it did not solve for the least.
    lo1, hi1 = balanced_range(q, range(4), np.full(4, 0.2), np.ones(4), (pitch_nm, yaw_nm),
                              lowest=False)
    assert np.isnan(lo1) and hi1 == hi
    # Zero given is the zero-moment answer.
    if m == 0.0:
        assert (lo, hi) == balanced_range(q, range(4), np.full(4, 0.2), np.ones(4))


def test_balanced_range_to_a_given_moment_beats_no_random_balanced_throttles():
    """One engine of the ring lost, balanced to a moment of 20 kN m in pitch: no throttles
    among 20 000 random ones balanced to it (two engines solved for the moment) give more
    thrust than the LP's maximum, and the best come within 20 % of it."""
    from gnc.feasibility import balanced_range

    geom = engine_geometry(VehicleConfig())
    q = geom.arms * geom.max_thrust_n
    lit = list(range(1, 8))
    target = np.array([2e4, 0.0])
    _, hi = balanced_range(q, lit, geom.throttle_min, geom.throttle_max, target)
    _, hi0 = balanced_range(q, lit, geom.throttle_min, geom.throttle_max)
    assert hi != pytest.approx(hi0, rel=1e-4)
    rng = np.random.default_rng(11)
    m = q[1:, lit]
    best = 0.0
    for _ in range(20000):
        t = rng.uniform(0.2, 1.0, 7)
        a, b = rng.choice(7, 2, replace=False)
        rest = [k for k in range(7) if k not in (a, b)]
        try:
            x = np.linalg.solve(m[:, [a, b]], target - m[:, rest] @ t[rest])
        except np.linalg.LinAlgError:
            continue
        if (x >= 0.2).all() and (x <= 1.0).all():
            t[[a, b]] = x
            assert np.allclose(m @ t, target, atol=1e-6)
            best = max(best, float(q[0, lit] @ t))
    assert 0.8 * hi < best <= hi * (1 + 1e-9)


def test_an_unreachable_moment_has_no_balanced_range():
    from gnc.feasibility import balanced_range

    q = np.array([[1.0, 1.0], [1.0, -1.0], [0.0, 0.0]])
    lo, hi = balanced_range(q, range(2), np.full(2, 0.2), np.ones(2), (0.9, 0.0))
    assert np.isnan(lo) and np.isnan(hi)


@pytest.mark.parametrize("engine", [6, 8])
def test_no_leg_set_change_close_to_the_ground_on_lagging_engines(engine):
    """Engines lagging 0.08 s apart behind a 0.02 s dead time, an engine that cannot shut
    at 50.3 s: a set that reaches lower is wanted 1.5-2 s from the ground, where the newly
    lit engines did not settle before touchdown (5.1 and 6.0 deg); kept, the set lands."""
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.mode=stuck", "failure.can_shut_down=false", "allocation.backend=osqp",
            f"failure.engine={engine}", "failure.time_s=50.3", "engine_dynamics.lag_s=0.08",
            "engine_dynamics.lag_spread=0.2", "engine_dynamics.delay_s=0.02",
            "engine_dynamics.seed=5"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["terminal_burn"] and s["leg_set_changes"] == 0
    assert s["landed"], s


def test_a_steerable_set_is_left_unless_only_a_line_balances():
    """Against an independent reading: on the six-engine layout two adjacent engines lost
    leave four on one side, and every set of them that balances at all (an LP with zero
    moment) has moment columns of rank 1 (a line through the centre); one engine lost, or
    two opposite, leaves a set that steers. The eight-engine layout keeps one after any
    pair."""
    import itertools
    from pathlib import Path

    from gnc.feasibility import balanced_range, steerable_set
    from gnc.vehicle import engine_geometry
    from sim.config import load_scenario

    six = engine_geometry(load_scenario(
        Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml").vehicle)
    q = six.arms * six.max_thrust_n
    assert steerable_set(six, [0, 1]) is None and steerable_set(six, [2, 3]) is None
    rest = [2, 3, 4, 5]
    for r in range(2, 5):
        for sub in itertools.combinations(rest, r):
            lo, _ = balanced_range(q, sub, six.throttle_min, six.throttle_max)
            if np.isfinite(lo):
                assert np.linalg.matrix_rank(q[1:, list(sub)], tol=1e-6 * abs(q).max()) < 2
    for out in ([2], [0, 3], [1, 4]):
        lit = steerable_set(six, out)
        assert lit is not None and not set(lit) & set(out)
        assert np.linalg.matrix_rank(q[1:, list(lit)]) == 2
    eight = engine_geometry(load_scenario(None).vehicle)
    assert all(steerable_set(eight, list(p)) is not None
               for p in itertools.combinations(range(8), 2))


def test_steering_sets_and_the_leg_leave_out_the_engines_already_lost():
    from gnc.feasibility import steering_sets, terminal_leg_set

    geom = engine_geometry(VehicleConfig())
    every = steering_sets(geom, 2)
    assert any(5 in lit for lit, _, _ in every)  # engine 5 (1-based) serves when it can
    front = steering_sets(geom, 2, out=(4,))
    assert front and all(5 not in lit and 2 not in lit for lit, _, _ in front)
    leg, least = terminal_leg_set(geom, 2, out=(4,))
    assert leg and 5 not in leg and np.isfinite(least)
    assert steering_sets(geom, 2) == every  # the cache keeps the two apart


@pytest.mark.parametrize("out", [(0, 1), (3, 4), (7, 0)])
def test_the_turn_flies_four_of_six_when_two_side_by_side_are_lost(out):
    """Two engines lost side by side: the six left steer at most 331-335 kN (the two
    across from the gap, at their least throttle, must be balanced by throttling the
    others down). The set chosen is the four opposite in pairs, whose moments cancel at
    full throttle (400 kN; their steering thrust 388-391 kN), and no set less up to two
    engines steers more. One engine lost, or two apart, gains under 10 %: every engine stays lit."""
    from gnc.feasibility import most_thrust_set, steering_margin_nm, steering_thrust_range

    geom = engine_geometry(VehicleConfig())
    lo, hi = geom.throttle_min, geom.throttle_max
    margin = steering_margin_nm(geom)

    def steer_hi(q, idx):
        return steering_thrust_range(q, list(idx), lo, hi, margin)[1]

    eff = np.ones(8)
    eff[list(out)] = 0.0
    q = geom.arms * geom.max_thrust_n * eff
    healthy = [k for k in range(8) if k not in out]
    chosen = most_thrust_set(q, healthy, lo, hi, margin, 0.10)
    assert len(chosen) == 4
    # The four balance at full throttle: zero pitch and yaw moment, 400 kN along +x.
    assert np.abs(q[1:, list(chosen)].sum(axis=1)).max() < 1e-6 * np.abs(q[1:]).max()
    assert q[0, list(chosen)].sum() == pytest.approx(400e3)
    assert steer_hi(q, chosen) == pytest.approx(390e3, rel=0.01)
    assert steer_hi(q, healthy) == pytest.approx(333e3, rel=0.01)
    for r in (1, 2):
        for off in itertools.combinations(healthy, r):
            sub = [k for k in healthy if k not in off]
            other = steer_hi(q, sub)
            assert not other > steer_hi(q, chosen) * (1 + 1e-9)
    for gone in ((0,), (0, 2), (0, 3), (0, 4)):
        eff = np.ones(8)
        eff[list(gone)] = 0.0
        rest = [k for k in range(8) if k not in gone]
        assert most_thrust_set(geom.arms * geom.max_thrust_n * eff, rest, lo, hi, margin,
                               0.10) == tuple(rest)
    # A gain asked for beyond the set's keeps them all.
    assert most_thrust_set(q, healthy, lo, hi, margin, 0.2) == tuple(healthy)


def test_the_gravity_turn_lights_the_turn_set_and_the_descent_its_own(nominal_fsw):
    """The flight software chooses the turn's engines from the model: with engines 1 and
    2 out, 3, 4, 7, 8 in the turn (guidance told they give all their thrust balanced, not
    the six's 57 %); the vertical descent keeps its own set; an engine that cannot shut
    lights every engine again (the terminal burn's sets take over); with
    ``guidance.gt_turn_set`` off (the paper's method) every healthy engine is lit."""
    from dataclasses import replace

    from gnc.guidance import Phase
    from gnc.vehicle import PlantModel

    fsw = nominal_fsw
    fsw.step()
    fsw.locked_out[[0, 1]] = True
    fsw.plant = PlantModel(np.where(fsw.locked_out, 0.0, 1.0), np.zeros(3))
    fsw._q_eff = fsw.plant.effectiveness(fsw.geom)
    fsw._choose_sets()
    assert np.flatnonzero(fsw.lit_engines()).tolist() == [2, 3, 6, 7]
    fsw.step()
    assert fsw.guidance.balanced_share == pytest.approx(1.0, abs=1e-6)
    fsw._phase = Phase.VERTICAL_DESCENT
    assert fsw.lit_engines().tolist() == (~fsw.locked_out & ~fsw.vd_off).tolist()
    fsw._phase = Phase.GRAVITY_TURN
    cfg = fsw.guidance.cfg
    fsw.guidance.cfg = replace(cfg, gt_turn_set=False)  # the paper's method: all lit
    fsw._choose_turn_set()
    assert not fsw.turn_off.any()
    fsw.guidance.cfg = cfg
    fsw._choose_turn_set()
    assert fsw.turn_off.any()
    fsw._adopt_unshuttable(4)
    assert not fsw.turn_off.any()
