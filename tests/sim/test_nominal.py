"""The nominal descent: the issue's acceptance numbers, flown end to end."""

import json

import numpy as np
import pytest

from sim.__main__ import main
from sim.config import load_scenario
from sim.run import Simulation


def test_nominal_gate_and_touchdown(nominal_run):
    s = nominal_run.summary
    assert s["landed"]
    assert abs(s["vd_start_altitude_m"] - 12.5) <= 1.0
    assert abs(s["vd_start_speed_mps"] - 2.5) <= 0.3
    assert 45.0 < s["vd_start_time_s"] < 57.0  # the paper: about 51 s
    assert abs(s["touchdown_speed_mps"] - 2.5) <= 0.2
    assert s["touchdown_pitch_deg"] < 1.0
    assert 0.2 <= s["gt_guidance_throttle_min"] <= s["gt_guidance_throttle_max"] <= 0.8
    assert 6000 < s["fuel_used_kg"] < 8000  # the point-mass check: about 7.0 t


def test_vertical_descent_shuts_engines_2_3_6_7(nominal_run):
    h = nominal_run.history
    vd = h["phase"] == 1
    thr = h["throttle"][vd]
    assert np.all(thr[:, [1, 2, 5, 6]] == 0.0)
    assert np.all(thr[:, [0, 3, 4, 7]] >= 0.2 - 1e-12)


def test_navigation_with_a_perfect_imu_tracks_the_truth(nominal_run):
    h = nominal_run.history
    assert h["nav_position_error_m"].max() < 0.05
    assert h["nav_velocity_error_mps"].max() < 0.005
    assert h["nav_attitude_error_deg"].max() < 1e-3


def test_navigation_errors_grow_with_a_tactical_imu():
    res = Simulation(load_scenario(None, ["imu.preset=ln200", "imu.seed=3"])).run()
    h = res.history
    assert h["nav_velocity_error_mps"].max() > 0.01  # the IMU errors reach navigation
    assert res.summary["touched_down"]


def test_second_engine_layout_lands():
    res = Simulation(load_scenario("configs/six_engines.toml")).run()
    assert res.history["throttle"].shape[1] == 6
    assert res.summary["landed"]


def test_cli_run_writes_summary_history_and_plot(tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path), "--set", "sim.max_time_s=3"]) == 0
    printed = capsys.readouterr().out
    assert str(tmp_path / "summary.json") in printed
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ["landed", "touchdown_speed_mps", "touchdown_vertical_speed_mps",
                "touchdown_horizontal_speed_mps", "touchdown_pitch_deg", "touchdown_fpa_deg",
                "vd_start_time_s", "vd_start_altitude_m", "vd_start_speed_mps",
                "vd_start_pitch_deg", "vd_start_fpa_deg", "fuel_used_kg", "flight_time_s",
                "throttle_clip_fraction"]:
        assert key in summary
    assert summary["landed"] is False  # 3 s of flight does not reach the ground
    import pandas as pd
    hist = pd.read_parquet(tmp_path / "history.parquet")
    assert {"time_s", "altitude_m", "throttle_cmd_8"} <= set(hist.columns)
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000


@pytest.mark.parametrize("backend", ["pinv", "osqp"])
def test_backend_is_one_config_line(backend):
    res = Simulation(load_scenario(None, [f"allocation.backend={backend}"])).run()
    assert res.summary["allocation_backend"] == backend and res.summary["landed"]


def test_a_study_flights_light_log_gives_the_full_logs_summary(nominal_run):
    """Studies fly without the full history (the navigation errors kept only for the last
    step): the summary must be the one the full log gives, to the bit."""
    light = Simulation(load_scenario(), history=False).run()
    full = nominal_run.summary
    assert light.summary.keys() == full.keys()
    for k, v in full.items():
        w = light.summary[k]
        assert w == v or (isinstance(v, float) and np.isnan(v) and np.isnan(w)), k
    assert set(light.history) == {"time_s", "guidance_throttle", "phase"}
    np.testing.assert_array_equal(light.history["time_s"], nominal_run.history["time_s"])
