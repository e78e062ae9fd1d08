"""Linear analysis: textbook margins, the flying controller, and agreement with the sim."""

import json
import math
from pathlib import Path

import control
import numpy as np
import pytest

from gnc.config import ConfigError, FailureConfig
from gnc.control import Gains
from gnc.guidance import Phase
from gnc.linear_analysis import (
    LoopSpec,
    allocation_gain,
    analyse,
    bandwidth,
    load_setup,
    main,
    margins,
    meets_requirement,
    operating_points,
    unit_loop,
)

LOSS3 = FailureConfig(engine=3, mode="loss")
LOSS4 = FailureConfig(engine=4, mode="loss")


def test_margins_of_textbook_loops_match_their_analytic_values():
    # K / (s (s+1) (s+2)): phase crossover at sqrt(2) rad/s, gain margin 6 / K.
    k = 2.0
    m = margins(control.tf([k], [1, 3, 2, 0]))
    # The state-space route (frequency response + bisection) must give the same numbers.
    m_ss = margins(control.ss(control.tf([k], [1, 3, 2, 0])))
    for key in ("gain_margin_db", "phase_margin_deg", "gain_crossover_radps",
                "phase_crossover_radps"):
        assert m_ss[key] == pytest.approx(m[key], rel=1e-6)
    assert m["phase_crossover_radps"] == pytest.approx(math.sqrt(2), rel=1e-6)
    assert m["gain_margin_db"] == pytest.approx(20 * math.log10(6 / k), rel=1e-6)
    # Gain crossover: w^2 (w^2 + 1)(w^2 + 4) = K^2, a cubic in w^2.
    r = np.roots([1, 5, 4, -k * k])
    wc = math.sqrt(float(r[np.isreal(r) & (r.real > 0)].real[0]))
    assert m["gain_crossover_radps"] == pytest.approx(wc, rel=1e-6)
    pm = 180 - 90 - math.degrees(math.atan(wc) + math.atan(wc / 2))
    assert m["phase_margin_deg"] == pytest.approx(pm, rel=1e-6)
    assert m["delay_margin_s"] == pytest.approx(math.radians(pm) / wc, rel=1e-6)
    assert m["stable"]
    # Integrator k/s: 90 deg at w = k, no phase crossover; delay margin pi / (2 k).
    m = margins(control.tf([3.0], [1, 0]))
    assert m["phase_margin_deg"] == pytest.approx(90.0, rel=1e-9)
    assert m["delay_margin_s"] == pytest.approx(math.pi / 6, rel=1e-9)
    assert math.isinf(m["gain_margin_db"])
    # First-order closed loop a / (s + a): bandwidth a.
    assert bandwidth(control.ss(control.tf([2.5], [1, 2.5]))) == pytest.approx(2.5, rel=1e-3)


def test_conditionally_stable_pid_loop_has_both_gain_margins():
    setup = load_setup(None)
    spec = LoopSpec.from_setup(setup, engine_lag_s=0.0)
    loop = unit_loop(spec)
    m = margins(loop)
    # Raise or cut the gain by the reported margins and the loop sits on the edge.
    for factor in (10 ** (m["gain_margin_db"] / 20), 10 ** (-m["gain_reduction_margin_db"] / 20)):
        poles = control.poles(control.feedback(loop * (factor * 1.001 if factor > 1
                                                       else factor * 0.999), 1))
        assert np.max(poles.real) > -1e-6


def test_the_analysed_controller_is_the_flying_one():
    setup = load_setup(None)
    spec = LoopSpec.from_setup(setup)
    assert spec.gains == Gains.from_config(setup.control)
    assert spec.delay_s == pytest.approx(0.5 / 50 + 0.5 / 100)
    assert spec.engine_lag_s == 0.0  # the scenario's engines: the paper's, no lag


def test_the_loop_takes_lag_and_dead_time_from_the_scenario(tmp_path):
    cfg = tmp_path / "lagged.toml"
    cfg.write_text("[engine_dynamics]\nlag_s = 0.1\ndelay_s = 0.02\n")
    setup = load_setup(cfg)
    spec = LoopSpec.from_setup(setup)
    assert spec.engine_lag_s == 0.1
    assert spec.delay_s == pytest.approx(0.5 / 50 + 0.5 / 100 + 0.02)
    # Lag and dead time cost phase at crossover: the margin must fall.
    pm_lagged = margins(unit_loop(spec))["phase_margin_deg"]
    pm_paper = margins(unit_loop(LoopSpec.from_setup(load_setup(None))))["phase_margin_deg"]
    assert pm_lagged < pm_paper - 5.0
    with pytest.raises(ConfigError, match="engine_dynamics.delay_s"):
        bad = tmp_path / "bad.toml"
        bad.write_text("[engine_dynamics]\ndelay_s = -1\n")
        load_setup(bad)


def test_allocation_gain_sees_a_failed_engine_and_the_true_model_removes_it():
    setup = load_setup(None)
    op = operating_points(setup, [30.0])[0]
    e_nom, trimmed, _ = allocation_gain(setup, op, FailureConfig(), "nominal")
    assert trimmed and np.allclose(e_nom, np.eye(2), atol=1e-6)
    e_fail, trimmed, lit = allocation_gain(setup, op, LOSS3, "nominal")
    assert trimmed and lit.all()
    assert e_fail[0, 0] < 0.9 and abs(e_fail[0, 1]) > 0.01  # gain loss and coupling
    e_true, trimmed, lit = allocation_gain(setup, op, LOSS3, "true")
    assert trimmed and not lit[2] and np.allclose(e_true, np.eye(2), atol=1e-6)
    # Losing lit vertical-descent engine 4 with the nominal set: three cannot trim.
    vd = operating_points(setup, [53.0])[0]
    assert vd.phase == Phase.VERTICAL_DESCENT
    assert not allocation_gain(setup, vd, LOSS4, "nominal")[1]
    assert allocation_gain(setup, vd, LOSS4, "true")[1]  # another square


def test_nominal_margins_meet_6db_45deg_along_the_descent():
    setup = load_setup(None)
    for op in operating_points(setup, [0.0, 20.0, 45.0, 52.0, 54.0]):
        r = analyse(setup, op)
        assert meets_requirement(r), (op, r["pitch"])


def test_linear_step_matches_a_pitch_step_in_the_nonlinear_simulation():
    from sim.config import load_scenario
    from sim.run import Simulation

    step, t0 = math.radians(0.2), 30.0  # small enough for the unlimited rate feed-forward
    base = Simulation(load_scenario()).run().history
    h = Simulation(load_scenario(), pointing_offset=lambda t: np.array(
        [0.0, step if t >= t0 else 0.0, 0.0])).run().history
    t = h["time_s"]
    e = h["pointing_error_rad"][:, 0]
    # Superposition: subtracting the unstepped flight removes the tracking of guidance.
    e0 = np.interp(t, base["time_s"], base["pointing_error_rad"][:, 0])
    k = (t >= t0) & (t < t0 + 15.0)
    y, tt = 1.0 - (e[k] - e0[k]) / step, t[k] - t0
    overshoot = (y.max() - 1.0) * 100.0
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    settling = tt[outside[-1] + 1]
    setup = load_setup(None)
    lin = analyse(setup, operating_points(setup, [t0])[0], engine_lag_s=0.0)["pitch"]
    assert overshoot == pytest.approx(lin["overshoot_pct"], rel=0.10)
    assert settling == pytest.approx(lin["settling_time_s"], rel=0.10)


def test_cli_writes_margins_json_and_plots(tmp_path, capsys):
    assert main(["--time-s", "25", "--failure", "engine=8,mode=partial", "--model", "true",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "GM up [dB]" in out and "margins.json" in out
    data = json.loads((tmp_path / "margins.json").read_text())
    assert data["failure_engine"] == 8 and data["model"] == "true"
    assert {"gain_margin_db", "phase_margin_deg", "delay_margin_s", "bandwidth_radps",
            "gain_crossover_radps"} <= set(data["pitch"])
    assert (tmp_path / "bode.png").stat().st_size > 0 and (tmp_path / "step.png").exists()
    assert main(["--failure", "engine=9,mode=loss", "--out", str(tmp_path)]) == 2
    assert main(["--failure", "engine=3,mode=wobble", "--out", str(tmp_path)]) == 2


def test_operating_points_from_a_flown_history_and_another_layout():
    hist = {"time_s": np.array([0.0, 10.0, 50.0, 53.0]),
            "mass_kg": np.array([46400.0, 45000.0, 39500.0, 39300.0]),
            "phase": np.array([0, 0, 0, 1]), "thrust_n": np.array([4.8e5, 4.7e5, 3e5, 1.46e5])}
    setup = load_setup(None)
    pts = operating_points(setup, [9.0, 53.0], hist)
    assert (pts[0].time_s, pts[0].phase, pts[0].mass_kg) == (10.0, Phase.GRAVITY_TURN, 45000.0)
    assert (pts[1].phase, pts[1].thrust_n) == (Phase.VERTICAL_DESCENT, 1.46e5)
    six = load_setup(Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml")
    assert six.vehicle.n_engines == 6
    r = analyse(six, operating_points(six, [20.0])[0])
    assert r["trimmed"] and len(r["lit_engines"]) == 6 and meets_requirement(r)
