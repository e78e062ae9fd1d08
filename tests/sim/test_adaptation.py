"""The adaptive loop on the paper's three failure cases (the CI slice of `sim compare`)."""

import numpy as np
import pandas as pd
import pytest

from sim.__main__ import main
from sim.studies.compare import PAPER_CASES, fly


@pytest.fixture(scope="module")
def flown():
    return {(e, m, meth): fly(e, m, meth) for e, m in PAPER_CASES
            for meth in ("none", "paper", "ours")}


@pytest.mark.parametrize("engine, mode", PAPER_CASES)
def test_failure_acts_on_the_failed_engine(flown, engine, mode):
    _, h = flown[(engine, mode, "none")]
    # after onset, while propellant lasts (a tumbling vehicle can burn it all)
    after = (h["time_s"] >= 20.0) & (h["mass_kg"] > 46400.0 - 9500.0 + 50.0)
    lit = h["throttle_cmd"][after, engine - 1] > 0
    flown_thr = h["throttle"][after, engine - 1][lit]
    cmd = np.clip(h["throttle_cmd"][after, engine - 1][lit], 0.2, 1.0)
    expected = {"loss": 0.0 * cmd, "stuck": np.ones_like(cmd), "partial": 0.5 * cmd}[mode]
    np.testing.assert_allclose(flown_thr, expected, atol=1e-12)


@pytest.mark.parametrize("engine, mode", PAPER_CASES)
def test_ours_lands_inside_insight_envelope_and_finds_the_engine(flown, engine, mode):
    row, _ = flown[(engine, mode, "ours")]
    assert row["landed"]
    assert 1.4 <= row["touchdown_vertical_speed_mps"] <= 3.4
    assert row["touchdown_horizontal_speed_mps"] < 1.4 and row["touchdown_pitch_deg"] < 5.0
    assert row["identified_engine"] == engine
    assert row["fit_error"] < 0.05


@pytest.mark.parametrize("engine, mode", PAPER_CASES)
def test_without_adaptation_the_vehicle_does_not_land(flown, engine, mode):
    """The paper's finding for its loss and partial cases. Engine 6 stuck is the exception
    since the attitude integral stopped winding up on saturated axes (session 5): it then
    carries the stuck engine's steady moment on the nominal model, and the vehicle lands
    without adaptation (24-case compare at lag 0: engines 6 and 7 stuck, 2 / 24)."""
    row, _ = flown[(engine, mode, "none")]
    if (engine, mode) == (6, "stuck"):
        assert row["landed"] and row["touchdown_pitch_deg"] < 1.0
    else:
        assert not row["landed"]


def test_compare_cli_writes_tables(tmp_path, capsys):
    assert main(["compare", "--failures", "paper", "--methods", "none,ours",
                 "--out", str(tmp_path)]) == 0
    df = pd.read_parquet(tmp_path / "results.parquet")
    assert len(df) == 6 and set(df.method) == {"none", "ours"}
    assert (tmp_path / "results.md").exists() and (tmp_path / "engine3_loss.png").exists()
    assert "landed 3/3" in capsys.readouterr().out


def test_known_engine_lag_in_the_regressors_restores_the_closed_loop_fit():
    from sim.config import load_scenario
    from sim.run import Simulation

    def fly(*sets):
        # The oracle, so that the window starts at the onset: this is about the regressors'
        # lag model, not about detection.
        scn = load_scenario(None, ["failure.engine=3", "allocation.backend=osqp",
                                   "detection.method=oracle", *sets])
        return Simulation(scn, history=False).run().summary

    lagged = fly("engine_dynamics.lag_s=0.03", "adaptation.engine_model_lag_s=0")
    fixed = fly("engine_dynamics.lag_s=0.03", "adaptation.engine_model_lag_s=0.03")
    assert lagged["fit_error"] > 0.2  # the paper's model (command = thrust) breaks
    assert fixed["fit_error"] < 0.06 and fixed["landed"]
    assert fixed["locked_out_engines"] == [3]


def test_a_large_maneuver_does_not_take_attitude_authority_from_the_qp():
    """Found by the maneuver study: narrowing the QP's range by a 0.3 amplitude left the
    moments unmet after engine 3 failed, and the vehicle tumbled; the allocator now falls
    back to the full range (the engines clip the excitation) when attitude axes go unmet."""
    from sim.config import load_scenario
    from sim.run import Simulation

    scn = load_scenario(None, ["failure.engine=3", "allocation.backend=osqp",
                               "adaptation.maneuver_amp=0.3", "adaptation.maneuver_T_s=4",
                               "adaptation.starts=2"])
    s = Simulation(scn, history=False).run().summary
    assert s["landed"] and s["touchdown_pitch_deg"] < 1.0


@pytest.mark.parametrize("imu", ["perfect", "ln200"])
def test_the_papers_cases_land_with_on_board_detection(imu):
    """Ours with the residual detector (the default) on the paper's three cases: each is
    detected after its onset (no false alarm), the failed engine is named before the
    maneuver, and the vehicle lands (the CI slice of the 24-case detection comparison)."""
    for engine, mode in PAPER_CASES:
        row, _ = fly(engine, mode, "ours", (f"imu.preset={imu}",))
        assert row["landed"], (engine, mode, row)
        assert row["false_alarm"] is False
        assert 0.0 <= row["detection_delay_s"] <= 0.3, row["detection_delay_s"]
        assert row["detected_engine"] == engine
        assert row["identified_engine"] == engine


def test_an_attitude_step_is_not_a_failure():
    """A 0.2 deg pointing step makes the rate feed-forward jump the commanded moment; the
    five-point stencil spreads that jump over +-2 samples, before and after. The detector
    allows for it (with the throttles of the next two intervals) and stays quiet."""
    import math

    from sim.config import load_scenario
    from sim.run import Simulation

    step = math.radians(0.2)
    s = Simulation(load_scenario(), history=False, pointing_offset=lambda t: np.array(
        [0.0, step if t >= 30.0 else 0.0, 0.0])).run().summary
    assert s["detection_time_s"] is None and s["landed"]


@pytest.mark.parametrize("form", ["sandwich", "paper"])
def test_the_covariance_form_is_chosen_in_config_and_reported(form):
    """``adaptation.covariance`` reaches the flight's estimate (the same estimate, another
    reported spread) and the summary says which was used."""
    from sim.config import load_scenario
    from sim.run import Simulation

    sets = ["failure.engine=3", "detection.method=oracle", "sim.max_time_s=23",
            f"adaptation.covariance={form}"]
    s = Simulation(load_scenario(None, sets), history=False).run().summary
    assert s["slsfd_covariance"] == form
    other = "paper" if form == "sandwich" else "sandwich"
    t = Simulation(load_scenario(None, sets[:-1] + [f"adaptation.covariance={other}"]),
                   history=False).run().summary
    assert s["theta_hat"] == pytest.approx(t["theta_hat"], rel=1e-12)
    assert s["theta_std_err"] != pytest.approx(t["theta_std_err"], rel=1e-3)


@pytest.mark.parametrize("sets", [
    ("engine_dynamics.delay_s=0.02",),
    ("engine_dynamics.lag_s=0.05", "engine_dynamics.delay_s=0.03"),
    ("engine_dynamics.lag_s=0.05", "engine_dynamics.lag_spread=0.2", "engine_dynamics.seed=5"),
])
def test_a_dead_time_and_dispersed_lags_are_identified_and_flown(sets):
    """Engine 4 lost at 19.1 s on engines with a dead time or lags dispersed by 20 %
    (0.026-0.067 s at seed 5). A lag alone read the 20 ms dead time as 0.024 s with every
    efficiency 17-45 % high (fit error 0.56) and one common lag the dispersed engines'
    efficiencies 0.79-1.15: neither landed. Identified, they land."""
    from sim.config import load_scenario
    from sim.run import Simulation, engine_lags

    scn = load_scenario(None, ["failure.engine=4", "failure.time_s=19.1", *sets])
    s = Simulation(scn, history=False).run().summary
    assert s["landed"] and s["locked_out_engines"] == [4]
    assert s["fit_error"] < 0.05
    ed = scn.engine_dynamics
    assert abs(s["engine_delay_estimate_s"] - ed.delay_s) < 0.1 * ed.delay_s + 1e-3
    if ed.lag_spread:
        truth = engine_lags(ed, 8)
        lit = np.arange(8) != 3
        np.testing.assert_allclose(np.array(s["engine_lags_estimate_s"])[lit], truth[lit],
                                   rtol=0.1)


def test_an_implausible_estimate_is_flown_again():
    """Engine 6 lost at 6 s with an LN-200, the ESKF and lagging engines (0.06 s, 10 %
    spread, 10 ms dead time): the first window reads engine 6 at -0.35 and engine 5 at
    1.25, four standard errors outside [0, 1], and flown on that model the vehicle
    crashed at 24 m/s. The maneuver is flown again and the vehicle lands on the second
    estimate."""
    from sim.config import load_scenario
    from sim.run import Simulation

    scn = load_scenario(None, [
        "failure.engine=6", "failure.time_s=6", "allocation.backend=osqp",
        "imu.preset=ln200", "navigation.filter=eskf", "engine_dynamics.lag_s=0.06",
        "engine_dynamics.delay_s=0.01", "engine_dynamics.lag_spread=0.1"])
    s = Simulation(scn, history=False).run().summary
    assert s["repeated_maneuvers"] == 1 and s["maneuvers"] == 2
    assert s["landed"] and s["locked_out_engines"] == [6]


LN200_ESKF = ("imu.preset=ln200", "navigation.filter=eskf")


def _six_engines(engine: int, time_s: float, *sets, mode: str = "loss"):
    from pathlib import Path

    from sim.config import load_scenario
    from sim.run import Simulation
    from sim.studies.compare import _method_overrides

    cfg = Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml"
    scn = load_scenario(cfg, [*_method_overrides(engine, mode, "ours"),
                              f"failure.time_s={time_s}", *LN200_ESKF, *sets])
    return Simulation(scn, history=False).run().summary


def test_a_turn_at_its_ceiling_flies_the_estimated_bias_as_thrust():
    """Six engines, engine 3 lost at 10 s, an LN-200 and the ESKF, one maneuver (the
    repeat off): the fit reads the five efficiencies' sum 0.11 low and the axial bias
    0.11 high (together right at the maneuver's throttles). The turn needs all but 1.3 %
    of the five's balanced thrust (a ceiling of 0.74 crashes it noise-free at 23 m/s);
    guidance throttling against the engines' sum alone gave 9 kN less and a 45 m/s
    touchdown."""
    s = _six_engines(3, 10.0, "adaptation.repeat_std_err=0")
    assert s["repeated_maneuvers"] == 0 and s["locked_out_engines"] == [3]
    theta = np.array(s["theta_hat"])
    assert theta[[0, 1, 3, 4, 5]].sum() < 4.95 and theta[6] > 0.05  # the case it is
    assert s["landed"] and s["touchdown_speed_mps"] < 3.0


@pytest.mark.parametrize("engine, time_s", [(5, 25.0), (1, 20.0)])
def test_a_turn_at_its_ceiling_balances_to_the_moment_the_loop_holds(engine, time_s):
    """Six engines, an LN-200 and the ESKF, one of the five left read a per cent or two
    low: the model's balanced thrust (zero moment) is 0.74 of full where the engines give
    about 0.75, and the turn at that ceiling passed the gate at 19-23 m/s and met the
    ground at 12-17 m/s. Balanced instead to the moment the attitude loop holds against
    the model's error (``guidance.gt_ceiling_trim_time_s``), the same estimate reaches the
    gate at its speed and lands; with the trim off it misses as before. (Both without the
    planned braking of a turn short of thrust, ``guidance.gt_short_plan``, which since
    session 23 takes such a turn before the trim is needed: by default it lands too.)"""
    plain = "guidance.gt_short_plan=false"
    s = _six_engines(engine, time_s, plain)
    assert s["ceiling_trims"] > 0
    assert s["landed"] and s["vd_start_speed_mps"] < 4.0 and s["touchdown_speed_mps"] < 3.0
    off = _six_engines(engine, time_s, "guidance.gt_ceiling_trim_time_s=0", plain)
    # Much the same estimate (the trims move the turn a little before the window).
    assert off["ceiling_trims"] == 0
    assert off["fit_error"] == pytest.approx(s["fit_error"], rel=0.05)
    assert not off["landed"] and off["vd_start_speed_mps"] > 15.0
    planned = _six_engines(engine, time_s)
    assert planned["landed"] and planned["braking_plans"] > 0


def test_a_turn_on_a_model_short_of_thrust_flies_what_the_accelerometer_reads(monkeypatch):
    """Six engines, engine 2 stuck at 11.3 s, an LN-200 (seed 7), engines lagging 0.05 s
    behind a 0.01 s dead time: from 14 s to the gate the engines give 0.98 of the model's
    axial force. Re-planning on the model alone found that out as the speed fell behind
    (the gate at 12 m/s, the ground at 4.0 m/s); the thrust trim
    (``guidance.gt_thrust_trim_time_s``) scales the predictor's thrust to what the
    accelerometer reads and the turn reaches the gate at its speed. Since session 20 a
    descent met that fast brakes to the ground (``gnc.guidance.VD_OVERSPEED_MPS``), which
    lands the flight without the trim too; without both it misses."""
    sets = ("imu.seed=7", "engine_dynamics.lag_s=0.05", "engine_dynamics.delay_s=0.01")
    s = _six_engines(2, 11.3, *sets, mode="stuck")
    assert s["landed"] and s["vd_start_speed_mps"] < 4.0
    off = _six_engines(2, 11.3, *sets, "guidance.gt_thrust_trim_time_s=0", mode="stuck")
    # Much the same estimate, flown without the trim.
    assert off["fit_error"] == pytest.approx(s["fit_error"], rel=0.05)
    assert off["vd_start_speed_mps"] > 10.0 and off["vd_overspeed_braking"]
    import gnc.guidance as guidance_module

    monkeypatch.setattr(guidance_module, "VD_OVERSPEED_MPS", float("inf"))
    neither = _six_engines(2, 11.3, *sets, "guidance.gt_thrust_trim_time_s=0", mode="stuck")
    assert not neither["landed"] and neither["vd_start_speed_mps"] > 10.0


def test_an_imprecise_estimate_is_flown_again_over_more_periods():
    """Six engines, engine 4 lost at 31 s, an LN-200 (IMU seed 1): the first window's
    standard errors reach 0.05-0.09, above ``adaptation.repeat_std_err``; the maneuver is
    flown again over three periods, whose estimate (error 0.02) the vehicle lands on (on
    the first one's alone, 0.076, it met the ground at 6.9 m/s)."""
    s = _six_engines(4, 31.0, "imu.seed=1")
    assert s["repeated_maneuvers"] == 1 and s["maneuvers"] == 2
    assert s["landed"] and s["fit_error"] < 0.03
    off = _six_engines(4, 31.0, "imu.seed=1", "adaptation.repeat_std_err=0")
    assert off["repeated_maneuvers"] == 0 and off["fit_error"] > 2 * s["fit_error"]


def test_a_stuck_engine_read_again_after_its_shut_down_is_scored_on_the_shut_plant():
    """Eight engines, engine 1 stuck at 2.5 s, an LN-200: the first estimate locks it out
    and a healthy engine's standard error (0.04) flies the maneuver again, on the plant
    with engine 1 shut. That estimate is scored against the shut plant (no stuck thrust in
    the biases): against the stuck one it read a fit error of 0.80."""
    from sim.config import load_scenario
    from sim.run import Simulation
    from sim.studies.compare import _method_overrides

    scn = load_scenario(None, [*_method_overrides(1, "stuck", "ours"), "failure.time_s=2.5",
                               *LN200_ESKF])
    s = Simulation(scn, history=False).run().summary
    assert s["repeated_maneuvers"] == 1 and s["locked_out_engines"] == [1] and s["landed"]
    assert s["theta_true"] == [0.0] + [1.0] * 7 + [0.0, 0.0, 0.0]
    assert s["fit_error"] < 0.05


def test_a_good_fit_a_little_over_one_is_not_flown_again():
    """Engine 6 stuck on engines with a 0.1 s lag spread 15 % and a 30 ms dead time: the
    fit reads healthy engine 8 at 1.016 with a standard error of 0.004 (model-form error,
    4 standard errors over 1). That is no reason to fly the maneuver again (the 0.1
    margin); with a second window, flown on the changed plant, it touched down at 4.6 m/s."""
    from sim.config import load_scenario
    from sim.run import Simulation

    scn = load_scenario(None, [
        "failure.engine=6", "failure.mode=stuck", "allocation.backend=osqp",
        "engine_dynamics.lag_s=0.1", "engine_dynamics.delay_s=0.03",
        "engine_dynamics.lag_spread=0.15", "engine_dynamics.seed=2"])
    s = Simulation(scn, history=False).run().summary
    assert s["repeated_maneuvers"] == 0 and s["landed"] and s["fit_error"] < 0.05


@pytest.mark.parametrize("engine, time_s", [(2, 20.0), (5, 26.3), (4, 20.0)])
def test_the_maneuver_after_a_loss_flies_on_the_isolation(engine, time_s):
    """The six-engine example loses an engine in the gravity turn. Its turn flies 484 kN
    and the five left give 494 kN balanced, so the turn cannot afford the maneuver flown
    on the model from before the failure (the named engine's share of the thrust missing
    for 1.7 s, about 5 m/s): every loss reached the gate at 35-40 m/s. Allocated on the
    detector's isolation, the maneuver keeps the commanded thrust and the vehicle lands,
    the estimate still covering the named engine (it stays lit and excited). Engine 4's
    loss flies its turn at the ceiling: on the regressors the paper writes (healthy
    engines read 1-3 % low, the balanced ceiling a few kN lower) it touched down at
    6.2 m/s."""
    from pathlib import Path

    from sim.config import load_scenario
    from sim.outputs import history_frame
    from sim.run import Simulation

    cfg = Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml"
    scn = load_scenario(cfg, [f"failure.engine={engine}", f"failure.time_s={time_s}",
                              "allocation.backend=osqp", "adaptation.method=casadi",
                              "detection.method=residual",
                              'adaptation.engine_model_lag_s="estimate"'])
    run = Simulation(scn).run()
    s = run.summary
    assert s["detected_engine"] == engine and s["detected_mode"] == "loss"
    assert s["landed"] and s["locked_out_engines"] == [engine]
    assert s["fit_error"] < 0.05
    h = history_frame(run.history)
    t0 = s["detection_time_s"]
    window = h[(h.time_s > t0 + 0.1) & (h.time_s < t0 + 1.5)]
    assert window[f"throttle_cmd_{engine}"].std() > 0.01  # excited: in the estimate
    # the thrust flown during the maneuver is what guidance asked of the five engines
    asked = window.guidance_throttle * 5 * 130e3
    assert np.median(np.abs(window.thrust_n / asked - 1.0)) < 0.05


@pytest.mark.parametrize("engine, mode, time_s", [(4, "partial", 19.1), (2, "loss", 29.3)])
def test_the_isolation_is_settled_before_the_window(engine, mode, time_s, monkeypatch):
    """Allocated on the isolation, every command steps at the detection; through engines
    that lag apart (0.08 s, 20 % spread, 20 ms dead time) a step at the window's start was
    read into the efficiencies (engine 4 at 40 % read at 5 %, fit error 0.18; engine 2's
    loss at 29.3 s landed at 3.6 m/s). The window now starts once the engines have
    settled on the new commands. (These eight-engine turns have thrust to spare and would
    fly the maneuver on the former model: the isolation is forced here.)"""
    from gnc.flight_software import FlightSoftware
    from sim.config import load_scenario
    from sim.run import Simulation

    monkeypatch.setattr(FlightSoftware, "_turn_short_for_maneuver", lambda self, det: True)
    scn = load_scenario(None, [
        f"failure.engine={engine}", f"failure.mode={mode}", "failure.efficiency=0.4",
        f"failure.time_s={time_s}", "engine_dynamics.lag_s=0.08",
        "engine_dynamics.lag_spread=0.2", "engine_dynamics.delay_s=0.02",
        "engine_dynamics.seed=5", "allocation.backend=osqp", "adaptation.method=casadi",
        "detection.method=residual", 'adaptation.engine_model_lag_s="estimate"'])
    s = Simulation(scn, history=False).run().summary
    assert s["landed"] and s["detected_engine"] == engine
    assert s["fit_error"] < 0.02


@pytest.mark.parametrize("six, expected", [(True, True), (False, False)])
def test_only_a_turn_short_of_thrust_flies_the_maneuver_on_the_isolation(six, expected,
                                                                         monkeypatch):
    """Engine 3 lost at 20 s. The eight-engine turn has 0.11 of its throttle to spare on
    the seven left and flies the maneuver on the model it had (the failure's transient
    excites the identification beyond the multisine); the six-engine turn has 0.015,
    less than twice what making up the maneuver's lost thrust takes, and flies it on
    the isolation."""
    from pathlib import Path

    from gnc.flight_software import FlightSoftware
    from sim.config import load_scenario
    from sim.run import Simulation

    said = []
    decide = FlightSoftware._turn_short_for_maneuver
    monkeypatch.setattr(FlightSoftware, "_turn_short_for_maneuver",
                        lambda self, det: said.append(decide(self, det)) or said[-1])
    cfg = Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml" if six else None
    scn = load_scenario(cfg, ["failure.engine=3", "failure.time_s=20", "allocation.backend=osqp",
                              "detection.method=residual"])
    s = Simulation(scn, history=False).run().summary
    assert said == [expected] and s["landed"]


@pytest.mark.parametrize("sets", [
    (),
    ("engine_dynamics.lag_s=0.08", "engine_dynamics.lag_spread=0.2",
     "engine_dynamics.delay_s=0.02", "engine_dynamics.seed=5"),
])
def test_a_noise_free_check_out_reads_the_healthy_engines_at_one(sets):
    """A check-out maneuver at 20 s on a healthy vehicle and a perfect IMU: the eight
    efficiencies are 1 and the biases 0. The regressors as the paper writes them read the
    engines 0.975-0.991 and the force bias 0.076 (and with lagging engines 0.997-1.033):
    the stencil the angular acceleration is measured with sees held thrust through
    STENCIL_ON_HELD, and the moment rows' regressors now pass through it too."""
    from sim.config import load_scenario
    from sim.run import Simulation, engine_lags

    scn = load_scenario(None, ["adaptation.checkout_at_s=20", *sets])
    s = Simulation(scn, history=False).run().summary
    theta = np.array(s["theta_hat"])
    np.testing.assert_allclose(theta[:8], 1.0, atol=2e-3)
    np.testing.assert_allclose(theta[8:], 0.0, atol=3e-3)
    if scn.engine_dynamics.lag_spread:
        np.testing.assert_allclose(s["engine_lags_estimate_s"],
                                   engine_lags(scn.engine_dynamics, 8), rtol=0.02)
