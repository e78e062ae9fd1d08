"""Six engines lagging apart, failures late in the turn (the lagging six-engine sweep's
misses): the engine lag identified from the closed loop's own data in the vertical descent
(``adaptation.closed_loop_lag``) and the four-engine descent it lands (engine 5 stuck late,
shut on the detector's isolation without a maneuver, the lag never identified: on four
engines near their floor the descent limit-cycled); the rate feed-forward smoothed
before the lead; an implausible estimate with no time to fly again solved on its bounds;
on slower engines (0.11 s +- 20 %) the descent's floor that keeps moment to steer with
(``guidance.vd_floor_ratio``) and an engine named wrong lit again; on the slowest engines
a descent loss named with the lag fitted beside it (or, named wrong, put right by the
estimate); on widely dispersed engines each engine's lag found by a coarse search."""

from pathlib import Path

import numpy as np
import pytest

from sim.config import load_scenario
from sim.run import Simulation
from sim.studies.compare import _method_overrides
from tests.sim.test_failures_any_time import SESSION_26_BRAKING, session_28_turn

SIX = Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml"
# Engines lagging apart behind a dead time (the lagging six-engine sweep's).
LAGGING = ("engine_dynamics.lag_s=0.08", "engine_dynamics.lag_spread=0.2",
           "engine_dynamics.delay_s=0.02", "engine_dynamics.seed=5")
# The same on slower engines (0.11 s +- 20 %, another seed).
SLOWER = ("engine_dynamics.lag_s=0.11", "engine_dynamics.seed=3")


def _late_stuck(time_s: float, *sets) -> dict:
    scn = load_scenario(SIX, [*_method_overrides(5, "stuck", "ours"),
                              f"failure.time_s={time_s}", *sets])
    return Simulation(scn, history=False).run().summary


@pytest.mark.parametrize("time_s", [33.8, 42.9])
def test_a_late_stuck_engine_lands_on_the_lag_its_descent_tells(time_s):
    on = _late_stuck(time_s, *LAGGING)
    assert on["maneuvers"] == 0 and on["adopted_from_isolation"] >= 1  # no maneuver flown
    assert on["landed"], on["touchdown_vertical_speed_mps"]
    assert on["closed_loop_lag_windows"] >= 1
    # The engines' own lags are 0.08 s +- 20 % behind a 0.02 s dead time: a common lag
    # that stands for both lies between the fastest engine's and the slowest's plus it.
    assert 0.064 <= on["control_compensated_lag_s"] <= 0.116
    # The lag alone lands it (the descent's floor switched off, as in session 17) ...
    lag_only = _late_stuck(time_s, *LAGGING, "guidance.vd_floor_ratio=0")
    assert lag_only["closed_loop_lag_windows"] >= 1 and lag_only["landed"]
    # ... and so does the floor alone (session 18); without both it misses.
    floor_only = _late_stuck(time_s, *LAGGING, "adaptation.closed_loop_lag=false")
    assert floor_only["control_compensated_lag_s"] == 0.0 and floor_only["landed"]
    off = _late_stuck(time_s, *LAGGING, "adaptation.closed_loop_lag=false",
                      "guidance.vd_floor_ratio=0")
    assert off["closed_loop_lag_windows"] == 0 and off["control_compensated_lag_s"] == 0.0
    assert not off["landed"]


@pytest.mark.parametrize("lag_s", [0.05, 0.12])
def test_the_closed_loop_reads_a_known_common_lag(lag_s):
    """Noise-free IMU, every engine the same first-order lag, no dead time: the window of
    the loop's own throttles and IMU data gives the lag to a part in a thousand."""
    s = _late_stuck(42.9, f"engine_dynamics.lag_s={lag_s}")
    assert s["closed_loop_lag_windows"] >= 1
    assert s["control_compensated_lag_s"] == pytest.approx(lag_s, rel=1e-3)
    assert s["landed"]


def test_with_an_ln200_the_compensated_descent_does_not_climb():
    """The same late stuck engine with an LN-200 and radar-aided navigation, the lag told:
    with the rate feed-forward through the lead unsmoothed the descent's moment command
    flipped sign each step, the floor turned it into thrust and the vehicle climbed until
    its propellant ran out (13.3 m/s at touchdown)."""
    s = _late_stuck(42.9, *LAGGING, "imu.preset=ln200", "navigation.filter=eskf",
                    "adaptation.engine_model_lag_s=0.09")
    assert s["landed"] and not s["propellant_exhausted"]
    assert s["flight_time_s"] < 65.0


def test_a_calm_healthy_descent_fits_no_lag_window():
    """Engines that do not lag: the gate's transient moves the throttles by a few hundredths
    (standard deviation), below what a window is fitted at, and the flight is the one it
    was; engines that lag 0.08 s apart: the healthy four-engine descent of six swings them
    by 0.16 and a window reads the lag."""
    calm = Simulation(load_scenario(SIX, []), history=False).run().summary
    assert calm["closed_loop_lag_windows"] == 0 and calm["control_compensated_lag_s"] == 0.0
    lagging = Simulation(load_scenario(SIX, list(LAGGING)), history=False).run().summary
    assert lagging["closed_loop_lag_windows"] == 1 and lagging["landed"]
    assert 0.064 <= lagging["control_compensated_lag_s"] <= 0.116


def test_a_failure_in_a_lagging_healthy_descent_is_named_right(monkeypatch):
    """Engine 6 stuck 3 s into the descent: on the uncompensated lag, in the limit-cycling
    descent, the detector named engine 1 (locked out with it, a 165 deg tumble); with the
    lag read from the descent's first window, or with the descent's floor (no cycle),
    engine 6, and the vehicle lands. With neither, the isolation that fits the engines'
    common lag beside the failure (session 19) names engine 6; on the model's lag alone
    engine 1 named first is lit again when engine 6 is named (the relight), and with that
    taken away too it tumbles."""
    for sets in ((), ("adaptation.closed_loop_lag=false",), ("guidance.vd_floor_ratio=0",)):
        s = _six(6, "stuck", 54.6, *sets)
        assert s["detected_engine"] == 6 and s["locked_out_engines"] == [6], sets
        assert s["landed"], sets
    neither = ("adaptation.closed_loop_lag=false", "guidance.vd_floor_ratio=0")
    s = _six(6, "stuck", 54.6, *neither)
    assert s["detected_engine"] == 6 and s["relit_engines"] == 0 and s["landed"]
    import gnc.detection as detection
    import gnc.flight_software as fsw_module

    monkeypatch.setattr(detection, "ISOLATION_LAGS", (0.0,))
    s = _six(6, "stuck", 54.6, *neither)
    assert s["detected_engine"] == 1 and s["relit_engines"] == 1 and s["landed"]

    monkeypatch.setattr(fsw_module, "MISNAMED_WITHIN_S", -1.0)
    off = _six(6, "stuck", 54.6, *neither)
    assert off["detected_engine"] == 1 and off["locked_out_engines"] == [1, 6]
    assert not off["landed"]


def _six(engine: int, mode: str, time_s: float, *sets) -> dict:
    scn = load_scenario(SIX, [*_method_overrides(engine, mode, "ours"),
                              f"failure.time_s={time_s}", *LAGGING, *sets])
    return Simulation(scn, history=False).run().summary


def test_an_implausible_estimate_with_no_time_to_fly_again_is_solved_on_its_bounds(
        monkeypatch):
    """Engine 2 of six lost at 42.9 s, lagging engines: the one maneuver before the gate
    reads engine 5 at 1.83 (standard error 0.24), too late to fly it again. Solved again
    with engine 5 held at 1 the vehicle lands; flown as read it misses (the gate at
    11.8 m/s, 4.2 m/s at touchdown). Since session 19 the per-engine lags solved again from
    a coarse search read it in bounds and nothing is held; the refit is shown on the lags
    from the common one alone (``sysid.lag.COARSE_LAGS`` 0)."""
    now = _six(2, "loss", 42.9)
    assert now["bounded_refits"] == 0 and now["landed"]
    import sysid.lag as lag_module

    monkeypatch.setattr(lag_module, "COARSE_LAGS", 0)
    s = _six(2, "loss", 42.9)
    assert s["bounded_refits"] == 1 and s["repeated_maneuvers"] == 0
    theta, se = np.array(s["theta_hat"][:6]), np.array(s["theta_std_err"][:6])
    held = se == 0.0
    assert held[4] and theta[4] == 1.0  # engine 5, at the end of [0, 1] it was beyond
    assert (theta[~held] > -0.3).all() and (theta[~held] < 1.3).all()
    assert s["landed"], s["touchdown_vertical_speed_mps"]

    from gnc.adaptation import Adaptation

    monkeypatch.setattr(Adaptation, "refit", lambda self, held: None)
    # Flown as read, the gate at 11.8 m/s: since session 20 the descent brakes to the
    # ground from so fast a gate (``gnc.guidance.VD_OVERSPEED_MPS``); without it, it misses.
    flown = _six(2, "loss", 42.9)
    assert flown["vd_start_speed_mps"] > 10.0 and flown["vd_overspeed_braking"]
    import gnc.guidance as guidance_module

    monkeypatch.setattr(guidance_module, "VD_OVERSPEED_MPS", np.inf)
    assert not _six(2, "loss", 42.9)["landed"]


def test_a_refit_needs_a_completed_window(nominal_fsw):
    with pytest.raises(RuntimeError, match="completed maneuver"):
        nominal_fsw.adaptation.refit({0: 1.0})


def test_on_slower_engines_the_feed_forward_keeps_the_leads_phase():
    """Engines lagging 0.11 s +- 20 % behind 0.02 s (another seed), engine 6 lost at 19.1 s,
    the lag identified by the maneuver and compensated: with the feed-forward added after
    the lead instead of smoothed before it, the gate's turn lagged and the four-engine
    descent sank at 1.24 m/s, under the envelope."""
    s = _six(6, "loss", 19.1, *SLOWER)
    assert s["control_compensated_lag_s"] > 0.09
    assert s["landed"] and s["touchdown_vertical_speed_mps"] > 2.0


def test_a_failure_closes_the_window_it_falls_in():
    """Engine 1 of eight stuck at 52.5 s, inside the healthy descent's first window (opened
    at 51.4 s; engines that do not lag, the gate's transient): the detection closes it
    unfitted. Fitted across the failure, the window read 0.24 s (standard error 0.04) on
    engines with no lag, and, the engine unable to shut, that lag was compensated."""
    import gnc.adaptation as adaptation_module

    opened = []
    listen = adaptation_module.Adaptation.listen_for_lag

    def spy(self, *args):
        listen(self, *args)
        opened.append(self.listening)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(adaptation_module.Adaptation, "listen_for_lag", spy)
        s = Simulation(load_scenario(None, [*_method_overrides(1, "stuck", "ours"),
                                            "failure.time_s=52.5"]), history=False).run()
    assert any(opened) and s.summary["detection_times_s"][0] < 52.9
    assert s.summary["closed_loop_lag_windows"] == 0
    assert s.summary["control_compensated_lag_s"] == 0.0 and s.summary["landed"]


@pytest.mark.parametrize("engine, time_s", [(6, 38.2), (4, 52.3)])
def test_on_slower_engines_the_four_engine_descent_keeps_moment_to_steer_with(engine, time_s):
    """Engines lagging 0.11 s +- 20 % (seed 3), a stuck engine shut late: the four-engine
    descent of six, slower than its speed after the gate, asked for less than its floor,
    every engine sat at it with no moment left, and the attitude limit-cycled +-4 deg in
    bursts of thrust that stopped the descent (engine 6 at 38.2 s: 1.13 m/s at touchdown,
    under the envelope's 1.4; engine 4 at 52.3 s: 13.3 m/s). Asked for no less than 1.1x
    the floor (``guidance.vd_floor_ratio``) both land upright at the descent speed."""
    on = _six(engine, "stuck", time_s, *SLOWER)
    assert on["landed"] and on["touchdown_vertical_speed_mps"] > 2.0
    assert on["touchdown_pitch_deg"] < 1.0
    off = _six(engine, "stuck", time_s, *SLOWER, "guidance.vd_floor_ratio=0")
    assert not off["landed"]


def test_on_slower_engines_a_stuck_engine_named_as_its_neighbour_is_put_right(monkeypatch):
    """Engine 3 stuck 1 s into the four-engine descent on 0.11-0.13 s lags: the detector
    names engine 4 first and engine 3 0.56 s later. Both shut, the four engines left cannot
    balance (a 110 deg tumble); with engine 4 lit again the vehicle lands upright. (Since
    session 19 the isolation fits the engines' common lag and names engine 3 at once; the
    relight is shown on the model's lag alone.)"""
    now = _six(3, "stuck", 52.3, *SLOWER)
    assert now["detected_engine"] == 3 and now["detections"] == 1 and now["landed"]
    import gnc.detection as detection

    monkeypatch.setattr(detection, "ISOLATION_LAGS", (0.0,))
    s = _six(3, "stuck", 52.3, *SLOWER)
    assert s["detected_engine"] == 4 and s["detections"] == 2  # the misnaming
    assert s["relit_engines"] == 1 and s["locked_out_engines"] == [3]
    assert s["landed"] and s["touchdown_pitch_deg"] < 1.0

    import gnc.flight_software as fsw_module

    monkeypatch.setattr(fsw_module, "MISNAMED_WITHIN_S", -1.0)
    off = _six(3, "stuck", 52.3, *SLOWER)
    assert off["relit_engines"] == 0 and off["locked_out_engines"] == [3, 4]
    assert not off["landed"]


# Slower still, and another seed (0.13 s +- 25 % behind 0.03 s).
SLOWEST = ("engine_dynamics.lag_s=0.13", "engine_dynamics.lag_spread=0.25",
           "engine_dynamics.delay_s=0.03", "engine_dynamics.seed=11")


def test_a_weak_engine_near_the_lockout_line_is_judged_as_shut(monkeypatch):
    """Engine 1 of six at 30 % at 35.5 s, the turn near its ceiling: the maneuver's choice
    of model judged the turn's spare throttle with the engine lit at its isolated 30 %, so
    the maneuver flew on the model before the failure; the estimate (0.299) then shut it,
    and on the five left the turn reached the gate at 21 m/s. Judged with it shut too
    (``LOCKOUT_DOUBT``), the maneuver flies on the isolation and the vehicle lands."""
    on = _six(1, "partial", 35.5, "failure.efficiency=0.3", *SLOWEST)
    assert on["locked_out_engines"] == [1] and on["landed"]
    assert on["vd_start_speed_mps"] < 3.0

    import gnc.flight_software as fsw_module

    monkeypatch.setattr(fsw_module, "LOCKOUT_DOUBT", -1.0)
    # Without the planned braking of a turn short of thrust (session 23), which takes
    # over a gate met at 21 m/s and misses here by 2 m/s across instead.
    off = _six(1, "partial", 35.5, "failure.efficiency=0.3", *SLOWEST,
               "guidance.gt_short_plan=false")
    assert off["locked_out_engines"] == [1] and not off["landed"]
    assert off["vd_start_speed_mps"] > 10.0


def _eight(engine: int, mode: str, time_s: float, *sets) -> dict:
    scn = load_scenario(None, [*_method_overrides(engine, mode, "ours"),
                               f"failure.time_s={time_s}", *sets])
    return Simulation(scn, history=False).run().summary


@pytest.mark.parametrize("engine", [1, 4])
def test_on_the_slowest_engines_a_descent_loss_is_named_with_the_lag_fitted_beside_it(
        engine, monkeypatch):
    """Engines 1 and 4 of eight lost 0.3 s into the descent, no lag identified yet: their
    neighbours 8 and 5, stepping up from 0.3 to 0.7 and lagging 0.13-0.16 s, gave less than
    their command, as a partial loss would, and the isolation named them at half thrust
    (6.7 deg at touchdown). With the engines' common lag fitted beside the failure
    (``gnc.detection.ISOLATION_LAGS``) the lost engine is named and the vehicle lands."""
    on = _eight(engine, "loss", 51.7, *SLOWEST)
    assert on["detected_engine"] == engine and on["detected_mode"] == "loss"
    assert on["landed"] and on["touchdown_pitch_deg"] < 2.0

    import gnc.detection as detection

    monkeypatch.setattr(detection, "ISOLATION_LAGS", (0.0,))  # the model's lag alone
    off = _eight(engine, "loss", 51.7, *SLOWEST)
    assert off["detected_engine"] == {1: 8, 4: 5}[engine] and off["detected_mode"] == "partial"


def test_on_the_slowest_engines_a_descent_loss_named_on_a_neighbour_is_put_right(monkeypatch):
    """The isolation as it was before the lag was fitted beside it (the model's lag alone):
    engine 4 of eight lost 0.3 s into the descent named engine 5 at about half thrust. The
    estimate found engine 4 at 0, but engine 5, not lit over the window, kept the
    isolation's half: flown on, the descent touched down at 6.7 deg. Given its thrust back
    (the window found the loss elsewhere), it lands."""
    import gnc.detection as detection
    import gnc.flight_software as fsw_module

    monkeypatch.setattr(detection, "ISOLATION_LAGS", (0.0,))
    on = _eight(4, "loss", 51.7, *SLOWEST)
    assert on["detected_engine"] == 5 and on["detected_mode"] == "partial"
    assert on["restored_engines"] == 1 and on["landed"]
    theta = np.asarray(on["theta_hat"])  # the estimate, engine 5 carried (not lit)
    assert theta[3] < 0.1 and on["theta_std_err"][4] == 0.0

    monkeypatch.setattr(fsw_module, "MISNAMED_SHARE", np.inf)  # never restored
    off = _eight(4, "loss", 51.7, *SLOWEST)
    assert off["restored_engines"] == 0
    assert not off["landed"] and off["touchdown_pitch_deg"] > 5.0


# Engines dispersed by 30 % (0.017-0.099 s on six) behind a 10 ms dead time, another seed.
DISPERSED = ("engine_dynamics.lag_s=0.06", "engine_dynamics.lag_spread=0.3",
             "engine_dynamics.delay_s=0.01", "engine_dynamics.seed=23")


def test_on_widely_dispersed_engines_each_engines_lag_is_found_and_the_turn_lands(
        monkeypatch):
    """Engine 6 of six lost at 19.9 s: engine 5, the fastest (0.017 s against a common
    0.075 s), goes to its ceiling and flies the maneuver clipped there. Gauss-Newton from
    the common lag left it there, read it at 2.2 +- 0.4, and two repeats and a refit on the
    bounds later the turn reached the gate at 26 m/s. Started from the coarse search of
    each engine's lag (``sysid.lag.COARSE_LAGS``), one maneuver reads every efficiency and
    the vehicle lands."""
    on = _six(6, "loss", 19.9, *DISPERSED)
    assert on["landed"] and on["maneuvers"] == 1 and on["fit_error"] < 0.01
    lags = np.asarray(on["engine_lags_estimate_s"])
    assert abs(lags[4] - 0.0173) < 0.002  # engine 5's own lag (the truth's, 0.0173 s)

    import sysid.lag as lag_module

    monkeypatch.setattr(lag_module, "COARSE_LAGS", 0)
    # Without the planned braking (session 23), which lands this flight on the poor
    # estimate too.
    off = _six(6, "loss", 19.9, *DISPERSED, "guidance.gt_short_plan=false")
    assert not off["landed"] and off["vd_start_speed_mps"] > 10.0


@pytest.mark.parametrize("engine", [2, 5])
def test_on_dispersed_engines_a_terminal_leg_takes_out_the_speed_across(engine,
                                                                        monkeypatch):
    """A stuck engine of six that cannot shut, 4 s before the gate (81 m, 17 m/s across):
    the terminal burn's last leg, tilting at most 20 deg until 2.5 s before touchdown,
    reached the ground at 1.7-2.7 m/s across (the envelope: 1.4); up to 30 deg
    (``gnc.guidance.LEG_TILT_DEG``) it lands, upright."""
    on = _six(engine, "stuck", 47.4, "failure.can_shut_down=false", *DISPERSED)
    assert on["terminal_burn"] and on["infeasible_reason"] is None
    assert on["landed"] and on["touchdown_horizontal_speed_mps"] < 1.0
    assert on["touchdown_pitch_deg"] < 3.0

    import gnc.guidance as guidance_module

    monkeypatch.setattr(guidance_module, "LEG_TILT_DEG", 20.0)
    off = _six(engine, "stuck", 47.4, "failure.can_shut_down=false", *DISPERSED)
    assert not off["landed"] and off["touchdown_horizontal_speed_mps"] > 1.4


@pytest.mark.parametrize("time_s", [14.7, 25.2])
def test_on_dispersed_engines_a_stuck_engine_that_cannot_shut_is_seen_before_a_repeat(
        time_s, monkeypatch):
    """Engine 6 of six stuck, unable to shut, at 14.7 or 25.2 s on dispersed lags: the first
    estimate shuts it and reads two engines at 1.24-1.26 (a repeat is due). Flown at once,
    the repeat suspended the detector on a model with engine 6 shut; a second repeat and a
    refit later the shut-down was seen not to take 10 s on, too late for the terminal burn
    (none landed). The repeat now waits for the re-armed detector
    (``gnc.flight_software.CONFIRM_SHUT_S``): the engine is found still pushing 0.56 s after
    the estimate, and the repeat is flown on the model that has it lit at full."""
    args = (6, "stuck", time_s, "failure.can_shut_down=false", *DISPERSED)
    on = _six(*args)
    assert on["unshuttable_engines"] == [6] and on["terminal_burn"]
    first, second = on["detection_times_s"][:2]
    assert second - first < 3.0  # the estimate's 1.5 s maneuver, the hold-off, the test
    assert on["maneuvers"] >= 2 and on["adaptation_status"] == "identified"
    assert on["landed"] and on["touchdown_horizontal_speed_mps"] < 1.4

    import gnc.flight_software as fsw_module

    monkeypatch.setattr(fsw_module, "CONFIRM_SHUT_S", -np.inf)  # the repeat at once
    off = _six(*args)
    assert off["detection_times_s"][1] - off["detection_times_s"][0] > 5.0
    assert not off["landed"]


def test_a_repeat_after_a_stuck_engine_that_cannot_shut_holds_it_known(monkeypatch):
    """The repeat flown once engine 6 is known to push at full whatever the command: its
    constant throttle is the bias's own column, and estimated with the others the
    regressors were singular (condition number 1e16, no estimate); held at its known
    efficiency (``Adaptation.known``) the window gives every other engine's efficiency
    and lag."""
    args = (6, "stuck", 19.9, "failure.can_shut_down=false", *DISPERSED)
    on = _six(*args)
    assert on["adaptation_status"] == "identified" and on["maneuvers"] >= 2
    # (fit_error is against the truth's form, the stuck engine's wrench in the bias.)
    assert np.abs(np.asarray(on["theta_hat"][:5]) - 1.0).max() < 0.02 and on["landed"]

    from gnc.adaptation import Adaptation

    fixed = Adaptation._fixed

    def unknown(self):
        out = fixed(self)
        for i in self.known:
            if i in out and self._lit_seen[i]:
                del out[i]
        return out

    monkeypatch.setattr(Adaptation, "_fixed", unknown)
    off = _six(*args)
    assert "ill-conditioned" in off["adaptation_status"]


def test_on_the_slowest_engines_a_descent_met_too_fast_brakes_to_the_ground(monkeypatch):
    """Engine 2 of six lost at 44.1 s on the slowest engines: named at once, flown on the
    isolation, the turn at its ceiling meets the gate at 11.4 m/s. The descent's velocity
    loop alone met the ground at 3.51 m/s (the envelope: 3.4); braking at least at the
    constant deceleration that ends at the descent speed (``VD_OVERSPEED_MPS``) it lands."""
    on = _six(2, "loss", 44.1, *SLOWEST)
    assert on["vd_start_speed_mps"] > 10.0 and on["vd_overspeed_braking"]
    assert on["landed"] and on["touchdown_vertical_speed_mps"] < 3.0

    import gnc.guidance as guidance_module

    monkeypatch.setattr(guidance_module, "VD_OVERSPEED_MPS", np.inf)
    off = _six(2, "loss", 44.1, *SLOWEST)
    assert not off["vd_overspeed_braking"]
    assert not off["landed"] and off["touchdown_vertical_speed_mps"] > 3.4


def test_on_dispersed_engines_a_repeat_does_not_shut_a_healthy_neighbour_alone(monkeypatch):
    """Eight engines, engine 7 stuck at 8.8 s on the dispersed lags: the first estimate
    shuts it and reads four engines at 1.17-1.30 (a repeat is due). The repeat read engine
    8, beside it and lit at 0.87 (1.17 +- 0.13 before), at 0.07 +- 0.10, its lag at 0,
    and shut it: two adjacent engines out, the turn crashed at 129 m/s. With no alarm for
    engine 8 (the detector is suspended over a repeat) and the estimate before reading it
    healthy, the window is solved again with it held there (``unconfirmed_lockouts``):
    every engine at 0.99-1.02, and the vehicle lands upright. (Since session 26 a turn
    with two neighbours out flies the four of the six that steer the most,
    ``guidance.gt_turn_set``, and the flight with engine 8 wrongly shut lands too; without
    that set, without session 27's braking on all the thrust with thrust weighted and
    without session 29's turn that stops in time, it crashes as before; with them even
    the six land.)"""
    args = (7, "stuck", 8.8, *DISPERSED)
    on = _eight(*args)
    assert on["unconfirmed_lockouts"] == 1 and on["locked_out_engines"] == [7]
    assert on["landed"] and on["touchdown_pitch_deg"] < 1.0

    from gnc.flight_software import FlightSoftware

    monkeypatch.setattr(FlightSoftware, "_unconfirmed", lambda self, repeated, new: {})
    with monkeypatch.context() as m:
        session_28_turn(m)  # (session 29's turn lands even this one)
        off = _eight(*args, "guidance.gt_turn_set=false", *SESSION_26_BRAKING)
    assert off["locked_out_engines"] == [7, 8] and not off["landed"]
    on_four = _eight(*args)
    assert on_four["locked_out_engines"] == [7, 8] and on_four["landed"]
