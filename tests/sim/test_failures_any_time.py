"""Failures outside the paper's mid-gravity-turn case: in the vertical descent, just before
the gate, in the last seconds, and one after another."""

import math
from pathlib import Path

import pytest

from sim.config import load_scenario
from sim.run import Simulation

ROOT = Path(__file__).resolve().parents[2]


def fly(*sets, config=None):
    scn = load_scenario(config, ["allocation.backend=osqp", *sets])
    return Simulation(scn, history=False).run().summary


@pytest.mark.parametrize("engine,mode,t", [(1, "loss", 52.0), (5, "stuck", 53.0),
                                           (4, "loss", 54.5), (8, "partial", 55.0)])
def test_a_lit_engine_failing_in_the_vertical_descent_is_found_and_landed(engine, mode, t):
    """Before: never identified (the unlit engines' zero columns made the fit
    rank-deficient) and 0 of 6 such cases landed."""
    s = fly(f"failure.engine={engine}", f"failure.mode={mode}", f"failure.time_s={t}")
    assert s["landed"], s
    assert s["detected_engine"] == engine
    if mode != "partial":
        assert s["locked_out_engines"] == [engine]


@pytest.mark.parametrize("engine,mode", [(5, "loss"), (1, "loss"), (8, "partial")])
def test_a_failure_seconds_before_the_gate_is_flown_on_the_isolation(engine, mode):
    """1.5 s before the gate a maneuver would end where the lit set changes: the detector's
    isolation is flown at once. Before: the loss of engines 1, 4, 5, 8 at 50 s touched down
    at 3.3-3.4 m/s, 2.8-3.5 m/s horizontal and 4.4-9.2 deg (the only misses of the sweep)."""
    s = fly(f"failure.engine={engine}", f"failure.mode={mode}", "failure.time_s=50")
    assert s["landed"], s
    assert s["detected_engine"] == engine and s["maneuvers"] == 0
    assert s["touchdown_pitch_deg"] < 2.0 and s["touchdown_horizontal_speed_mps"] < 0.5


@pytest.mark.parametrize("t", [49.5, 50.1, 50.6])
def test_a_stuck_engine_just_before_the_gate_does_not_flip_the_vehicle(t):
    """Before: engine 6 stuck 1.3 s before the gate stopped the vehicle 0.4 m above the
    gate altitude; gravity-turn guidance then pointed against the reversed velocity and it
    flipped (139 deg)."""
    s = fly("failure.engine=6", "failure.mode=stuck", f"failure.time_s={t}")
    assert s["landed"], s
    assert s["touchdown_pitch_deg"] < 2.0


@pytest.mark.parametrize("engine,t", [(3, 45.0), (2, 40.0), (5, 48.5)])
def test_a_late_stuck_engine_that_shuts_lands_on_a_turn_at_its_ceiling(engine, t):
    """A stuck engine found less than 12 s before the gate is shut at once. The braking
    held to the turn's least throttle until the shut-down is seen to take is flown only
    within CONFIRM_HOLD_WITHIN_S of the gate (an engine that cannot shut needs the speed
    only there): held at every late detection, the six-engine turn, flying at its
    ceiling, could not make it back (these touched down at 6.57, 5.52 and 3.57 m/s)."""
    s = fly(f"failure.engine={engine}", "failure.mode=stuck", f"failure.time_s={t}",
            config=ROOT / "configs" / "six_engines.toml")
    assert s["landed"], s
    assert s["locked_out_engines"] == [engine] and not s["terminal_burn"]
    assert s["touchdown_vertical_speed_mps"] < 2.7


def test_the_lit_set_in_vertical_descent_keeps_data_engines_only():
    """An engine not lit over the maneuver's window keeps its model value (no data), so
    the fit is on the lit engines and biases only."""
    s = fly("failure.engine=1", "failure.mode=loss", "failure.time_s=52.0",
            "detection.method=oracle")
    assert s["landed"], s
    assert s["adaptation_status"] == "identified"
    theta = s["theta_hat"]
    for unlit in (2, 3, 6, 7):  # shut in vertical descent: fixed at their value, 1
        assert theta[unlit - 1] == 1.0


def test_two_failures_in_sequence_each_detected_and_reidentified():
    s = fly(config=ROOT / "configs" / "sequential.toml")
    assert s["landed"], s
    assert s["maneuvers"] == 2 and len(s["detection_times_s"]) == 2
    assert s["locked_out_engines"] == [3]
    assert abs(s["theta_hat"][5] - 0.5) < 0.05  # engine 6 at half thrust, found
    assert s["false_alarm"] is False


def test_a_failure_twice_on_one_engine_is_refused():
    from gnc.config import ConfigError
    from sim.config import scenario_from_dict

    with pytest.raises(ConfigError, match="fails twice"):
        scenario_from_dict({"failure": {"engine": 3},
                            "failures": [{"engine": 3, "mode": "stuck", "time_s": 30.0}]})


# Session 26's braking of a turn short of thrust, for ablations of what came before it:
# short ceiling 0.95, the turn's allocation weights while a plan flies, the descent at
# 2.5 m/s from any height.
SESSION_26_BRAKING = ("guidance.gt_throttle_short_max=0.95",
                      "allocation.braking_weights=[1.0,10.0,10.0]",
                      "guidance.vd_high_decel_mps2=0")


def session_28_turn(monkeypatch) -> None:
    """Fly the planned braking's turn and the descent met from it as before session 29: the
    slew's 30 deg/s to the last degree (no stop on the set's moment,
    ``gnc.guidance.BRAKING_STOP_SHARE``) and the descent's full gain across
    (``BRAKED_VD_ACROSS_SHARE`` 1). The flights that show what an earlier change did were
    chosen on that code; since session 29 some of them land without it too."""
    import gnc.guidance

    monkeypatch.setattr(gnc.guidance, "BRAKING_STOP_SHARE", 1e9)
    monkeypatch.setattr(gnc.guidance, "BRAKED_VD_ACROSS_SHARE", 1.0)


def _two_losses_in_the_turn(first, second, *sets, times=(15.0, 30.0)):
    """``first`` lost at ``times[0]`` and ``second`` at ``times[1]`` (15 and 30 s), flown
    with our method."""
    from dataclasses import replace

    from gnc.config import FailureConfig
    from sim.studies.compare import _method_overrides

    scn = load_scenario(None, [*_method_overrides(first, "loss", "ours"),
                               f"failure.time_s={times[0]}", *sets])
    scn = replace(scn, failures=(FailureConfig(engine=second, mode="loss",
                                               time_s=times[1]),))
    return Simulation(scn, history=False).run().summary


@pytest.mark.parametrize("first,second,times", [(1, 3, (15.0, 30.0)), (6, 8, (15.0, 30.0)),
                                                (2, 4, (10.0, 25.0))])
def test_two_engines_lost_in_the_turn_short_of_thrust_fly_a_planned_braking(first, second,
                                                                           times):
    """Six engines balancing 433 kN from the second loss: at its short ceiling the turn
    still meets the gate at 60 m/s (thrust against the velocity spends as much on the
    horizontal speed as on the vertical). The braking planned as an SOCP to the gate
    velocity (gnc.braking_plan, ``gt_short_plan``) lands them; with it off they crash."""
    s = _two_losses_in_the_turn(first, second, times=times)
    assert s["landed"], s
    assert s["braking_plans"] > 0 and sorted(s["locked_out_engines"]) == [first, second]
    assert s["touchdown_horizontal_speed_mps"] < 0.5 and s["touchdown_pitch_deg"] < 2.0
    off = _two_losses_in_the_turn(first, second, "guidance.gt_short_plan=false", times=times)
    assert not off["landed"] and off["touchdown_vertical_speed_mps"] > 15.0
    assert off["braking_plans"] == 0


@pytest.mark.parametrize("first,second", [(1, 3), (3, 5)])
def test_a_late_second_loss_brakes_off_the_gate_plane_with_thrust_in_hand(first, second,
                                                                          monkeypatch):
    """The second engine lost at 37 s, 18 s before the gate: only the whole 433 kN meets
    the gate velocity from there. The plan on the least share that meets it
    (``least_share_plan``), kept 10 m above the gate plane until its last seconds
    (``PLANE_MARGIN_M``), lands them; with neither (flown on all the thrust, free to touch
    the plane, as session 23's plan was) they meet the ground more than 3 m/s across."""
    import gnc.braking_plan
    import gnc.guidance

    s = _two_losses_in_the_turn(first, second, times=(15.0, 37.0))
    assert s["landed"], s
    assert s["braking_plans"] > 0 and s["touchdown_horizontal_speed_mps"] < 0.5
    monkeypatch.setattr(gnc.braking_plan, "PLANE_MARGIN_M", 0.0)
    monkeypatch.setattr(gnc.guidance, "BRAKING_PLAN_SHARE_STEPS", 0)
    # Session 23's plan had neither, nor session 25's hover below the gate (with no
    # margin the plan's own plane is the gate's: the bare plan's lower plane and the gate
    # altitude's wait for it would stand in for the margin).
    monkeypatch.setattr(gnc.guidance, "BARE_BELOW_M", 0.0)
    monkeypatch.setattr(gnc.guidance, "STALL_ACROSS_MPS", math.inf)
    session_28_turn(monkeypatch)  # (with session 29's turn 3 / 5 meets it at 2.8 m/s)
    # ... and flew on the turn's attitude-first weights (session 27's braking weights take
    # 3 / 5's miss from 4.8 m/s across to 2.2: still no landing).
    before = _two_losses_in_the_turn(first, second,
                                     "allocation.braking_weights=[1.0,10.0,10.0]",
                                     times=(15.0, 37.0))
    assert not before["landed"] and before["touchdown_horizontal_speed_mps"] > 3.0


@pytest.mark.parametrize("first,second", [(1, 3), (6, 8)])
def test_a_late_second_loss_hovers_to_brake_across_before_the_descent(first, second,
                                                                       monkeypatch):
    """The second engine lost at 38 s, 17 s before the gate: the plan must stop the fall
    first, then brake 60 m/s across 10 m above the gate plane at 70 deg of tilt. The stall
    rule waits for the speed across to be taken out (``STALL_ACROSS_MPS``), the plan
    comes upright in time (``UPRIGHT_RATE_DEG_S``) and its direction turns no faster than
    the six left by 6 and 8 can follow (``BRAKING_SLEW_DEG_S``; tests/gnc hold each).
    With the stall rule as before, the descent begins at the stop and meets the ground
    at 40-70 m/s across."""
    import gnc.guidance

    s = _two_losses_in_the_turn(first, second, times=(15.0, 38.0))
    assert s["landed"], s
    assert s["braking_plans"] > 0 and s["touchdown_horizontal_speed_mps"] < 0.5
    monkeypatch.setattr(gnc.guidance, "STALL_ACROSS_MPS", math.inf)
    before = _two_losses_in_the_turn(first, second, times=(15.0, 38.0))
    assert not before["landed"] and before["touchdown_horizontal_speed_mps"] > 10.0


@pytest.mark.parametrize("first,second", [(6, 5)])
def test_two_engines_lost_side_by_side_fly_the_turn_on_four(first, second):
    """Two engines lost side by side at 10 and 25 s (one pair here; the study's eight in
    docs/studies/session26): the six left steer 335 kN, the four opposite in pairs 391 kN
    (``guidance.gt_turn_set``); the turn and its planned braking fly the four and land.
    On all six they meet the ground at 75-90 m/s down (session 25's tables)."""
    s = _two_losses_in_the_turn(first, second, times=(10.0, 25.0))
    assert s["landed"], s
    assert sorted(s["locked_out_engines"]) == sorted([first, second])
    # The two across from the gap, shut for thrust (1 / 2 lost: 5, 6; 5 / 6 lost: 1, 2).
    assert s["turn_engines_off"] == sorted((k - 1 + 4) % 8 + 1 for k in (first, second))
    before = _two_losses_in_the_turn(first, second, "guidance.gt_turn_set=false",
                                     times=(10.0, 25.0))
    assert before["turn_engines_off"] == []
    assert not before["landed"] and before["touchdown_vertical_speed_mps"] > 20.0


@pytest.mark.parametrize("first,second", [(3, 4)])
def test_neighbours_lost_at_30_s_brake_on_all_the_thrust_it_plans_on(first, second,
                                                                    monkeypatch):
    """The second of two neighbours lost at 30 s (1.5 km up, 118 m/s down, 155 across):
    the four left steer 391 kN and the stop upright needs 351. The turn short of thrust
    may spend all of the set's balanced thrust (``guidance.gt_throttle_short_max`` 1.0;
    at 0.95 it meets the ground at 64 m/s down and 104 across), and while the planned
    braking flies the allocation weighs thrust as the moments
    (``allocation.braking_weights``; with the turn's attitude-first weights the turn
    upright at the end of the hover that brakes across comes with thrust nobody asked for,
    the vehicle climbs into its descent and runs out of propellant above the ground)."""
    s = _two_losses_in_the_turn(first, second)
    assert s["landed"], s
    assert s["braking_plans"] > 0 and not s["propellant_exhausted"]
    # The turn these were shown on (session 27; with session 29's, the turn's weights
    # crash it at 137 m/s across before its propellant is out).
    session_28_turn(monkeypatch)
    short = _two_losses_in_the_turn(first, second, "guidance.gt_throttle_short_max=0.95")
    assert not short["landed"] and short["touchdown_horizontal_speed_mps"] > 50.0
    turn_weights = _two_losses_in_the_turn(first, second,
                                           "allocation.braking_weights=[1.0,10.0,10.0]")
    assert not turn_weights["landed"] and turn_weights["propellant_exhausted"]


@pytest.mark.parametrize("first,second", [(2, 3)])
def test_a_descent_begun_high_after_a_hover_that_braked_across_sinks_fast_enough(
        first, second, monkeypatch):
    """Neighbours lost at 9 and 24 s on an LN-200 with the ESKF: the four left stop the
    fall some 20 m up with 100 m/s across, hover to brake it, swing past upright at the
    end and climb into the vertical descent. At the descent speed of 2.5 m/s all the way
    down the propellant ran out above the ground; sinking on the schedule from above the
    gate (``guidance.vd_high_decel_mps2``, at most 10 m/s) it lands with some 400 kg left."""
    sets = ("imu.preset=ln200", "navigation.filter=eskf", "imu.seed=3")
    s = _two_losses_in_the_turn(first, second, *sets, times=(9.0, 24.0))
    assert s["landed"], s
    assert s["vd_start_altitude_m"] > 1.5 * 12.5 and not s["propellant_exhausted"]
    session_28_turn(monkeypatch)  # (with session 29's turn it lands at 2.5 m/s all the way)
    before = _two_losses_in_the_turn(first, second, *sets, "guidance.vd_high_decel_mps2=0",
                                     times=(9.0, 24.0))
    assert not before["landed"] and before["propellant_exhausted"]
    assert before["touchdown_vertical_speed_mps"] > 5.0


@pytest.mark.parametrize("first,second", [(2, 3)])
def test_the_turn_upright_at_a_hovers_end_stops_in_time_and_the_descent_steers_gently(
        first, second, monkeypatch):
    """Neighbours lost at 14 and 27 s on engines lagging 0.06 s (+-20 %): the four left
    (1, 4, 5, 8) hover to brake 180 m/s across and turn upright some 23 m up, and they
    make 153 kN m across (0.5 rad/s^2). Turned at the braking's 30 deg/s to the last, the
    vehicle swung 49 deg past upright; turned no faster than it can stop
    (``gnc.guidance.BRAKING_STOP_SHARE``) it comes upright, and the descent met from the
    braking steers across at half its gain (``BRAKED_VD_ACROSS_SHARE``): at the full gain
    the tilt cycled between its 10 deg limits, each moment came with thrust on engines at
    their floor, and the vehicle climbed to 157 m and ran out of propellant. Each alone
    leaves it short of propellant; both land it."""
    import gnc.guidance as guidance

    sets = ("engine_dynamics.lag_s=0.06", "engine_dynamics.lag_spread=0.2",
            "engine_dynamics.seed=5")
    s = _two_losses_in_the_turn(first, second, *sets, times=(14.0, 27.0))
    assert s["landed"], s
    assert s["braking_plans"] > 0 and not s["propellant_exhausted"]
    with monkeypatch.context() as m:
        m.setattr(guidance, "BRAKING_STOP_SHARE", 1e9)  # the slew's 30 deg/s to the end
        fast = _two_losses_in_the_turn(first, second, *sets, times=(14.0, 27.0))
    assert not fast["landed"] and fast["propellant_exhausted"]
    with monkeypatch.context() as m:
        m.setattr(guidance, "BRAKED_VD_ACROSS_SHARE", 1.0)
        full = _two_losses_in_the_turn(first, second, *sets, times=(14.0, 27.0))
    assert not full["landed"] and full["propellant_exhausted"]


@pytest.mark.parametrize("first,second", [(4, 5)])
def test_a_side_by_side_loss_at_30_s_flies_its_maneuver_on_four(first, second, monkeypatch):
    """The second of two neighbours lost at 30 s, 1.5 km up at 118 m/s down and 155 m/s
    across: the identification maneuver flies on the detector's isolation for 2 s, and on
    the six that was 343 kN (the plan on it met the ground at 55-70 m/s). On the
    isolation's turn set (the four, the named engine pinned) it lands; with the set
    chosen only once the estimate is in, on session 26's braking, it does not."""
    from gnc.flight_software import FlightSoftware

    s = _two_losses_in_the_turn(first, second)
    assert s["landed"], s
    fly = FlightSoftware._fly_maneuver_on_isolation

    def on_all(self, det):
        fly(self, det)
        self.turn_off[:] = False

    monkeypatch.setattr(FlightSoftware, "_fly_maneuver_on_isolation", on_all)
    # (with session 27's braking on all the thrust with thrust weighted it lands even so)
    before = _two_losses_in_the_turn(first, second, *SESSION_26_BRAKING)
    assert not before["landed"] and before["touchdown_vertical_speed_mps"] > 20.0


def test_upright_braking_ground_speed_is_the_rocket_equations():
    """Against closed forms: with no flow, v_ground^2 = v0^2 - 2 (a - g) h; with flow, the
    height where the rocket equation's speed (integrated by scipy's quad) is spent."""
    from scipy.integrate import quad
    from scipy.optimize import brentq

    from sim.run import _upright_braking_ground_speed

    h, v0, m, thrust, g = 900.0, 110.0, 42000.0, 343e3, 3.71
    a = thrust / m
    v = _upright_braking_ground_speed(h, v0, m, thrust, 1e12, g, 3.4)
    assert v == pytest.approx(math.sqrt(v0 * v0 - 2 * (a - g) * h), rel=1e-4)
    assert _upright_braking_ground_speed(2000.0, v0, m, thrust, 1e12, g, 3.4) is None
    c = 360 * 9.80665
    mdot = thrust / c

    def speed(t):
        return v0 + g * t + c * math.log(1 - mdot * t / m)

    t_ground = brentq(lambda t: quad(speed, 0, t)[0] - h, 0.0, 30.0)
    v = _upright_braking_ground_speed(h, v0, m, thrust, c, g, 3.4)
    assert v == pytest.approx(speed(t_ground), abs=0.02)


def test_a_loss_that_leaves_too_little_thrust_to_stop_says_so():
    """Engines 1 and 2 lost (the four left give 400 kN balanced): at 400 m and 110 m/s
    down no braking stops the fall (130 m of it left: the ground at 75 m/s); at 3 km the
    bound has nothing to say. Engines that cannot shut keep their own bound."""
    from sim.run import engine_geometry, infeasible_reason

    def reason(h, v, *extra):
        scn = load_scenario(None, ["failure.engine=1", "failure.mode=loss",
                                   "failure.time_s=15", *extra])
        from dataclasses import replace

        from gnc.config import FailureConfig
        scn = replace(scn, failures=(FailureConfig(engine=2, mode="loss", time_s=30.0),))
        states = {15.0: dict(altitude_m=3500.0, vertical_speed_mps=150.0, mass_kg=44300.0),
                  30.0: dict(altitude_m=h, vertical_speed_mps=v, mass_kg=42300.0)}
        return infeasible_reason(scn, engine_geometry(scn.vehicle), states, 3.71)

    text = reason(400.0, 110.0)
    assert text is not None and "engine 2 at 30 s leaves 400 kN balanced" in text
    assert "no landing exists" in text
    assert reason(3000.0, 110.0) is None


@pytest.mark.parametrize("first,second", [(2, 6), (1, 4), (8, 5)])
def test_two_engines_lost_in_the_turn_brake_with_the_control_room(first, second):
    """Six engines from 30 s: at the turn's 0.8 ceiling they give 480 kN where the turn
    brakes with about 490 kN; the pairs whose six balance 517-600 kN met the gate at
    27 m/s and crashed at 24 m/s (every pair crashed: 0 / 28). A turn short of thrust now
    spends control room up to ``gt_throttle_short_max``; with it off (and the planned
    braking, which lands these too) the same flight still crashes."""
    s = _two_losses_in_the_turn(first, second)
    assert s["landed"], s
    assert len(s["detection_times_s"]) == 2 and s["vd_start_speed_mps"] < 5.0
    assert sorted(s["locked_out_engines"]) == sorted([first, second])
    off = _two_losses_in_the_turn(first, second, "guidance.gt_throttle_short_max=0",
                                  "guidance.gt_short_plan=false")
    assert not off["landed"] and off["vd_start_speed_mps"] > 15.0


def test_a_short_ceiling_below_the_ordinary_one_is_refused():
    from gnc.config import ConfigError

    with pytest.raises(ConfigError, match=r"gt_throttle_short_max = 0.7 is below "
                                          r"gt_throttle_max = 0.8: must be 0 \(off\) or in "
                                          r"\[0.8, 1\]"):
        load_scenario(None, ["guidance.gt_throttle_short_max=0.7"])


def test_a_pair_that_leaves_no_set_to_steer_with_says_so():
    """Six engines, 1 and 2 lost: no set of the four left balances and steers, and the
    flight tumbles; the summary says there is no landing (``infeasible_reason``). Two
    opposite engines lost leave one, and the summary says nothing."""
    from dataclasses import replace

    from gnc.config import FailureConfig

    def two(first, second):
        scn = load_scenario(ROOT / "configs" / "six_engines.toml",
                            ["allocation.backend=osqp", f"failure.engine={first}",
                             "failure.mode=loss", "failure.time_s=15.0"])
        scn = replace(scn, failures=(FailureConfig(engine=second, mode="loss",
                                                   time_s=53.0),))
        return Simulation(scn, history=False).run().summary

    adjacent = two(1, 2)
    assert not adjacent["landed"]
    assert "engines [1, 2] out: no set of the engines left balances" in \
        adjacent["infeasible_reason"]
    opposite = two(1, 4)
    assert opposite["landed"] and opposite["infeasible_reason"] is None


def test_a_stuck_engine_after_a_loss_flies_its_leg_without_the_lost_one():
    """Engine 5 lost at 12 s, then engine 2 stuck at 40 s and unable to shut: the terminal
    leg's set and its steering front were drawn from every engine but the stuck one, and
    the leg flew with engine 5 in it (27 deg at touchdown). They are drawn from the engines
    left now; the flight lands."""
    from dataclasses import replace

    from gnc.config import FailureConfig
    from sim.studies.compare import _method_overrides

    scn = load_scenario(None, [*_method_overrides(5, "loss", "ours"), "failure.time_s=12"])
    scn = replace(scn, failures=(FailureConfig(engine=2, mode="stuck", time_s=40.0,
                                               can_shut_down=False),))
    s = Simulation(scn, history=False).run().summary
    assert s["landed"], s
    assert s["infeasible_reason"] is None and s["touchdown_pitch_deg"] < 2.0
