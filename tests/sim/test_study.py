"""Studies: reduced end-to-end runs, local vs Dask, crashes recorded, kill and resume."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sim.__main__ import main
from sim.studies.imu import ERROR_COLUMNS, draw_errors, error_ranges, imu_cases, run_imu_study
from sim.studies.runner import ROWS_FILE, StudyError, read_rows, run_study

ROOT = Path(__file__).resolve().parents[2]
SMALL = dict(n_cases=2, T_s=1.5, amp=0.05, method="simplex", backend="pinv", plots=False,
             progress=False)
NUMERIC = ["fit_error", "touchdown_speed_mps", "touchdown_pitch_deg", "touchdown_fpa_deg",
           "vd_start_speed_mps", "fuel_used_kg", *ERROR_COLUMNS]


def _rows(df):
    return df.drop(columns=[c for c in df if c.startswith("td_")]).to_dict("records")


def test_imu_draws_span_the_presets_and_depend_only_on_seed_and_index():
    ranges = error_ranges(["ln200", "mimu", "hg9900"])
    assert ranges["gyro_bias_deg_hr"] == (0.003, 1.0)
    a = draw_errors(7, 50, ranges)
    b = draw_errors(7, 5, ranges)
    assert a[:5] == b  # case i does not depend on how many cases the study has
    assert draw_errors(8, 5, ranges) != b
    for key in ERROR_COLUMNS:
        vals = np.array([d[key] for d in a])
        lo, hi = ranges[key]
        assert np.all(vals >= lo) and np.all(vals <= hi)
    with pytest.raises(StudyError, match="presets must be among"):
        error_ranges(["ln200", "nope"])


def test_reduced_imu_study_two_workers_is_complete_finite_and_reproducible(tmp_path):
    df, paths = run_imu_study(**SMALL, workers=2, out_dir=tmp_path / "a")
    assert list(df.case_id) == ["imu-00000", "imu-00001"]
    assert (df.error == "").all() and df.landed.all()
    assert np.all(np.isfinite(df[NUMERIC].to_numpy(float)))
    assert (df.identified_engine == 3).all()
    table = pd.read_parquet(paths["results"])
    assert set(NUMERIC + ["landed", "case_id", "imu_seed", "td_speed_error_mps",
                          "td_fpa_error_deg"]) <= set(table.columns)
    assert "model fit error" in paths["ranges"].read_text()
    # The IMU errors must reach the flight: the two units navigate differently.
    assert df.nav_position_error_m.iloc[0] != df.nav_position_error_m.iloc[1]
    again, _ = run_imu_study(**SMALL, workers=1, out_dir=tmp_path / "b")
    assert _rows(again) == _rows(df)


def test_dask_local_cluster_gives_the_same_rows_as_local(tmp_path):
    from dask.distributed import LocalCluster

    local, _ = run_imu_study(**SMALL, workers=1, out_dir=tmp_path / "local")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        remote, _ = run_imu_study(**SMALL, dask_address=cluster.scheduler_address,
                                  out_dir=tmp_path / "dask")
    assert _rows(remote) == _rows(local)


def _raise_on_case_1(case, config=None):
    if case["case_id"] == "c1":
        raise RuntimeError("injected failure")
    return {"case_id": case["case_id"], "landed": True, "error": "", "x": case["meta"]["x"]}


def _die_on_case_1(case, config=None):
    if case["case_id"] == "c1":
        os._exit(3)  # a hard worker death, as from a segfault in a native solver
    return {"case_id": case["case_id"], "landed": True, "error": "", "x": case["meta"]["x"]}


CASES = [dict(case_id=f"c{i}", overrides=[], meta=dict(x=i)) for i in range(5)]


def test_a_raising_case_is_recorded_and_the_others_run(tmp_path):
    df = run_study("t", CASES, tmp_path, {}, workers=1, case_fn=_raise_on_case_1,
                   progress=False)
    assert list(df.case_id) == [c["case_id"] for c in CASES]
    assert df.set_index("case_id").loc["c1", "error"] == "RuntimeError: injected failure"
    assert (df[df.case_id != "c1"].error == "").all()


def test_a_case_that_kills_its_worker_is_isolated_and_recorded(tmp_path):
    df = run_study("t", CASES, tmp_path, {}, workers=2, case_fn=_die_on_case_1,
                   progress=False)
    assert sorted(df.case_id) == sorted(c["case_id"] for c in CASES)
    err = df.set_index("case_id").error
    assert err["c1"].startswith("worker process died")
    assert (err.drop("c1") == "").all()  # the cases in flight beside it were re-run


class _PoolThatBreaksOnSubmit:
    """A process pool stand-in that runs each case at once and, the first time it is made,
    finds itself broken at its third submit: a worker died between the runner's wait and
    its next submit (the race CI met at d2d68c0, where a real pool's death at that moment
    raised from ``submit`` and ended the study)."""

    made = 0

    def __init__(self, *args, **kwargs):
        type(self).made += 1
        self.breaks = type(self).made == 1
        self.submits = 0

    def submit(self, fn, *args):
        from concurrent.futures import Future
        from concurrent.futures.process import BrokenProcessPool

        self.submits += 1
        if self.breaks and self.submits == 3:
            raise BrokenProcessPool("a child process terminated abruptly")
        fut = Future()
        fut.set_result(fn(*args))
        return fut

    def shutdown(self, wait=True, cancel_futures=False):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()


def test_a_pool_found_broken_at_submit_runs_the_case_on_the_next_one(tmp_path, monkeypatch):
    import sim.studies.runner as runner

    monkeypatch.setattr(_PoolThatBreaksOnSubmit, "made", 0)
    monkeypatch.setattr(runner, "_pool", _PoolThatBreaksOnSubmit)
    df = run_study("t", CASES, tmp_path, {}, workers=2, case_fn=_every_case_runs,
                   progress=False)
    assert list(df.case_id) == [c["case_id"] for c in CASES]  # each once, none lost
    assert (df.error == "").all()
    assert _PoolThatBreaksOnSubmit.made == 2


def _every_case_runs(case, config=None):
    return {"case_id": case["case_id"], "landed": True, "error": "", "x": case["meta"]["x"]}


def test_existing_rows_need_resume_and_resume_needs_the_same_parameters(tmp_path):
    run_study("t", CASES[:2], tmp_path, {"a": 1}, workers=1, case_fn=_raise_on_case_1,
              progress=False)
    with pytest.raises(StudyError, match="--resume"):
        run_study("t", CASES, tmp_path, {"a": 1}, workers=1, case_fn=_raise_on_case_1)
    with pytest.raises(StudyError, match="other parameters"):
        run_study("t", CASES, tmp_path, {"a": 2}, workers=1, case_fn=_raise_on_case_1,
                  resume=True)


def test_killed_study_resumes_with_every_case_exactly_once(tmp_path):
    out = tmp_path / "imu"
    cmd = [sys.executable, "-m", "sim", "study", "imu", "--cases", "4", "--workers", "1",
           "--method", "simplex", "--backend", "pinv", "--no-plots", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    rows_path = out / ROWS_FILE
    deadline = time.time() + 120
    while time.time() < deadline and len(read_rows(out)) < 1:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = read_rows(out)
    assert 1 <= len(before) < 4, "the study must be killed part-way"
    assert main(cmd[3:] + ["--resume"]) == 0
    lines = [json.loads(x) for x in rows_path.read_text().splitlines() if x.strip()]
    ids = [r["case_id"] for r in lines]
    assert sorted(ids) == [f"imu-{i:05d}" for i in range(4)]  # each exactly once
    table = pd.read_parquet(out / "results.parquet")
    assert sorted(table.case_id) == sorted(set(ids))
    for cid, row in before.items():  # finished rows were kept, not re-flown
        assert read_rows(out)[cid] == row


def test_reduced_maneuver_study_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "man"
    rc = main(["study", "maneuver", "--amps", "0.05", "--lengths", "1.5", "--versions", "2",
               "--engines", "3", "--method", "simplex", "--workers", "2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "Least disruptive maneuver" in text and str(out / "summary.md") in text
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(df.method) == ["nominal", "none", "simplex", "simplex"]
    assert (df.error == "").all()
    runs = df[df.method == "simplex"]
    assert runs.landed.all() and np.all(np.isfinite(runs.fit_error))
    assert not df[df.method == "none"].landed.any()  # the failure matters without adaptation
    assert (out / "fit_error_vs_length.png").stat().st_size > 0
    assert len(list((out / "designs").glob("*.json"))) == 2
    # Different versions are different designs (seeded starts), hence different fits.
    assert runs.fit_error.nunique() == 2
    # The same study again, one worker, from scratch: the same table.
    out2 = tmp_path / "again"
    assert main(["study", "maneuver", "--amps", "0.05", "--lengths", "1.5", "--versions", "2",
                 "--engines", "3", "--method", "simplex", "--workers", "1", "--no-plots",
                 "--out", str(out2)]) == 0
    again = pd.read_parquet(out2 / "results.parquet")
    pd.testing.assert_frame_equal(again, df)


def test_study_cli_rejects_bad_input(capsys):
    assert main(["study", "maneuver", "--amps", "0.5", "--out", "/tmp/never"]) == 2
    assert "--amps 0.5" in capsys.readouterr().err
    assert main(["study", "imu", "--cases", "0", "--out", "/tmp/never"]) == 2


@pytest.mark.parametrize("flags, message", [
    (["--before-touchdown-s", "-1"], r"--before-touchdown-s -1: must be in \[0, 60\] s"),
    (["--before-touchdown-s", "61"], r"--before-touchdown-s 61: must be in \[0, 60\] s"),
    (["--step-s", "59", "--before-touchdown-s", "0"], r"no failure time before the nominal "
                                                       r"touchdown at 5\d\.\d s"),
])
def test_failure_time_grid_that_would_miss_the_flight_is_refused(tmp_path, capsys, flags,
                                                                 message):
    """A negative ``--before-touchdown-s`` once ran the grid past touchdown (1056 cases,
    the late ones never failing and counted as landed); a grid with no time before
    touchdown is refused too. One line, exit 2, nothing written."""
    out = tmp_path / "ft"
    assert main(["study", "failure-time", *flags, "--methods", "ours", "--engines", "1",
                 "--modes", "loss", "--workers", "1", "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and err.count("\n") == 1 and "Traceback" not in err
    assert not (out / "results.parquet").exists()


@pytest.mark.parametrize("argv, message", [
    (["compare", "--seeds", "-1"], "argument --seeds: '-1': expected"),
    (["compare", "--seeds", "5-2"], "argument --seeds: '5-2': the range 5-2 ends below"),
    (["study", "failure-time", "--engines", "abc"], "argument --engines: 'abc': expected"),
    (["study", "failure-time", "--engines", "3-1"], "the range 3-1 ends below its start"),
    (["study", "failure-pairs", "--engines", "x"], "argument --engines: 'x': expected"),
    (["study", "maneuver", "--engines", "4-2"], "the range 4-2 ends below its start"),
])
def test_range_flags_refuse_bad_text_in_one_line(tmp_path, capsys, argv, message):
    """``--seeds`` and ``--engines`` were converted after parsing: bad text was a
    traceback (exit 1), and a reversed range (``5-2``) ran with no seeds at all. Now the
    parser refuses both in one line naming the flag, exit 2, nothing flown."""
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_imu_cases_carry_the_drawn_errors_into_the_config():
    from sim.config import imu_errors, load_scenario

    c = imu_cases(3, 0, ["ln200", "hg9900"], 1.5, 0.05, 3, "loss", "casadi", "osqp")[2]
    errs = imu_errors(load_scenario(None, c["overrides"]).imu)
    assert errs["gyro_bias_radps"] == pytest.approx(
        c["meta"]["gyro_bias_deg_hr"] * np.pi / 180 / 3600, rel=1e-12)


def test_failure_time_study_tabulates_weak_engines_by_efficiency(tmp_path):
    from sim.studies import ExecutionOptions, run
    from sim.studies.failure_time import FailureTimeStudy

    study = FailureTimeStudy(modes=("partial", "loss"), methods=("ours",), engines=(5,),
                             overrides=("sim.max_time_s=20.5",), times_s=(20.0,),
                             efficiencies=(0.3, 0.5))
    res = run(study, ExecutionOptions(tmp_path / "ft", 1, None, plots=False, progress=False))
    df = res.table
    assert sorted(df.case_id) == ["t20-e5-loss-ours", "t20-e5-partial-eff0.3-ours",
                                  "t20-e5-partial-eff0.5-ours"]
    part = df[df["mode"] == "partial"].sort_values("efficiency")
    assert part.efficiency.tolist() == [0.3, 0.5]
    assert df[df["mode"] == "loss"].efficiency.isna().all()
    assert "efficiency" in res.text and "0.3, 0.5" in res.text


def test_a_failure_time_after_touchdown_is_its_own_phase_not_a_descent_landed(tmp_path):
    """A failure at 500 s never flies (the nominal lands at about 56 s): the table put it
    in the vertical descent as landed. It is the phase 'after touchdown', said so."""
    from sim.studies import ExecutionOptions, run
    from sim.studies.failure_time import FailureTimeStudy

    study = FailureTimeStudy(modes=("loss",), methods=("ours",), engines=(2,),
                             times_s=(500.0,))
    res = run(study, ExecutionOptions(tmp_path / "ft", 1, None, plots=False, progress=False))
    row = res.table.iloc[0]
    assert row.flight_time_s < 500.0 and row.phase == "after touchdown"
    assert "1 with the failure at or after touchdown (never flown" in res.text
    assert "vertical descent" not in res.text


def test_failure_time_study_fails_every_engine_of_the_vehicle_it_flies(tmp_path):
    """On the six-engine example the sweep's cases are its six engines (it used to list
    engines 7 and 8 too, each a configuration error in the table), and an engine the
    vehicle does not have is refused with the range."""
    from pathlib import Path

    from sim.studies import ExecutionOptions
    from sim.studies.failure_time import FailureTimeStudy
    from sim.studies.runner import StudyError

    six = str(Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml")
    opts = ExecutionOptions(tmp_path / "ft", 1, None, plots=False, progress=False)
    study = FailureTimeStudy(modes=("loss",), methods=("ours",), config=six, times_s=(20.0,))
    assert sorted(c["case_id"] for c in study.cases(opts)) == [
        f"t20-e{e}-loss-ours" for e in range(1, 7)]
    eight = FailureTimeStudy(modes=("loss",), methods=("ours",), times_s=(20.0,))
    assert len(eight.cases(opts)) == 8
    with pytest.raises(StudyError, match=r"--engines 7: must be in \[1, 6\]"):
        FailureTimeStudy(modes=("loss",), methods=("ours",), config=six, engines=(7,),
                         times_s=(20.0,)).cases(opts)


def test_failure_pairs_with_a_second_engine_stuck_fly_every_ordered_pair(tmp_path, capsys):
    """``--second-mode stuck-noshut``: which engine is out when the other sticks matters, so
    both orders fly; the table says whether a landing exists. Engine 5 lost, then 2 stuck
    and unable to shut, crashed at 27 deg before its leg left out the lost engine."""
    out = tmp_path / "sp"
    assert main(["study", "failure-pairs", "--second-mode", "stuck-noshut", "--first-s", "12",
                 "--second-s", "40", "--engines", "2,5", "--methods", "ours", "--workers",
                 "2", "--no-plots", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 ordered pairs, first lost at 12 s, second stuck-noshut at 40 s" in text
    assert "landed 2/2; 0 with no landing (infeasible_reason): landed 2/2 of the rest; 0 " \
        "of those with none left when the flight software knew" in text
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(zip(df["first"], df["second"], strict=True)) == [(2, 5), (5, 2)]
    assert df.landed.all() and (df.second_mode == "stuck-noshut").all()
    assert df.landing_exists.all()


def test_a_pair_that_leaves_only_a_set_on_a_line_cannot_hover():
    """On the six-engine layout two adjacent engines lost leave four on one side of the
    centre: only the opposite pair among them balances, and two engines on a line give no
    moment about it. The table counted that set and said all 15 pairs could hover while
    those six tumbled (77-88 deg); a set must now also steer both ways about both axes at
    the touchdown weight. Opposite engines lost leave sets that do."""
    from sim.studies.failure_pairs import FailurePairsStudy

    six = str(Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml")
    table = FailurePairsStudy(methods=("ours",), engines=(1, 2, 4), config=six).hover_table()
    rows = {(r.first, r.second): r for r in table.itertuples()}
    assert not rows[(1, 2)].six_can_hover and rows[(1, 2)].hover_sets == 0
    assert rows[(1, 4)].six_can_hover and rows[(1, 4)].hover_sets >= 1
    assert rows[(2, 4)].six_can_hover


def test_failure_pairs_study_flies_both_losses_and_tells_hover_apart(tmp_path, capsys):
    """Two pairs: each flight loses both engines at the given times, and the table says
    whether six engines can hover (both pairs can: a balanced set of the six holds the
    touchdown weight)."""
    out = tmp_path / "pairs"
    rc = main(["study", "failure-pairs", "--engines", "1,2,5", "--methods", "ours",
               "--workers", "2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "the six engines left can hover (and steer) with 3 / 3" in text
    assert str(out / "summary.md") in text
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(zip(df["first"], df["second"], strict=True)) == [(1, 2), (1, 5), (2, 5)]
    assert (df.detections >= 1).all() and df.landed.all()
    assert (out / "landed_pairs.png").stat().st_size > 0
    assert main(["study", "failure-pairs", "--first-s", "30", "--second-s", "20",
                 "--out", str(tmp_path / "bad")]) == 2
    assert "--first-s 30" in capsys.readouterr().err
