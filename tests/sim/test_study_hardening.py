"""The study runner on what goes wrong: torn rows, missing or corrupt manifests and rows,
edited design files, keys a study owns, a compare that must run on the runner."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from sim.__main__ import main
from sim.studies.runner import (
    MANIFEST_FILE,
    ROWS_FILE,
    StudyError,
    read_rows,
    repair_rows,
    run_study,
)

ROOT = Path(__file__).resolve().parents[2]


def _ok(case, config=None):
    return {"case_id": case["case_id"], "landed": True, "error": "", "x": case["meta"]["x"]}


def _boom(case, config=None):
    raise RuntimeError("always")


CASES = [dict(case_id=f"c{i}", overrides=[], meta=dict(x=i)) for i in range(4)]


def test_a_torn_last_line_is_repaired_and_no_case_is_lost(tmp_path):
    run_study("t", CASES[:2], tmp_path, {}, workers=1, case_fn=_ok, progress=False)
    path = tmp_path / ROWS_FILE
    with open(path, "a") as f:
        f.write('{"case_id": "c2", "lan')  # a kill mid-write
    df = run_study("t", CASES[:2], tmp_path, {}, workers=1, case_fn=_ok, progress=False,
                   resume=True)
    assert list(df.case_id) == ["c0", "c1"]
    assert path.read_bytes().endswith(b"\n")
    assert repair_rows(tmp_path) == 0


def test_torn_tail_then_resume_of_the_whole_study_keeps_every_case(tmp_path):
    params = {"n": 4}
    run_study("t", CASES[:2], tmp_path / "x", params, workers=1, case_fn=_ok, progress=False)
    # Simulate a study of 4 that was killed after 2 rows with a torn third line.
    man = json.loads((tmp_path / "x" / MANIFEST_FILE).read_text())
    man["n_cases"] = 4
    (tmp_path / "x" / MANIFEST_FILE).write_text(json.dumps(man))
    with open(tmp_path / "x" / ROWS_FILE, "a") as f:
        f.write('{"case_id": "c2", "landed": tr')
    df = run_study("t", CASES, tmp_path / "x", params, workers=1, case_fn=_ok,
                   progress=False, resume=True)
    assert list(df.case_id) == ["c0", "c1", "c2", "c3"]
    lines = (tmp_path / "x" / ROWS_FILE).read_text().splitlines()
    assert [json.loads(x)["case_id"] for x in lines] == ["c0", "c1", "c2", "c3"]


def test_resume_without_manifest_is_refused(tmp_path):
    run_study("t", CASES[:2], tmp_path, {}, workers=1, case_fn=_ok, progress=False)
    (tmp_path / MANIFEST_FILE).unlink()
    with pytest.raises(StudyError, match="no study.json"):
        run_study("t", CASES, tmp_path, {}, workers=1, case_fn=_ok, resume=True)


def test_corrupt_manifest_and_rows_are_one_line_errors(tmp_path):
    run_study("t", CASES[:2], tmp_path, {}, workers=1, case_fn=_ok, progress=False)
    (tmp_path / MANIFEST_FILE).write_text("{broken")
    with pytest.raises(StudyError, match="not a study manifest"):
        run_study("t", CASES[:2], tmp_path, {}, workers=1, case_fn=_ok, resume=True)
    (tmp_path / MANIFEST_FILE).unlink()
    (tmp_path / ROWS_FILE).write_text('[1, 2, 3]\n{"case_id": "c1"}\n')
    with pytest.raises(StudyError, match="line 1 is not a study row"):
        read_rows(tmp_path)


def test_every_case_errored_compare_exits_non_zero(tmp_path, capsys, monkeypatch):
    import sim.studies.compare as cmp

    monkeypatch.setattr(cmp, "compare_case", lambda case, config=None: _boom(case))
    rc = main(["compare", "--failures", "paper", "--methods", "none", "--no-plots",
               "--workers", "1", "--out", str(tmp_path)])
    assert rc == 1
    assert "3 of 3 cases crashed" in capsys.readouterr().err


def test_an_edited_design_file_is_refused(tmp_path):
    args = ["study", "maneuver", "--amps", "0.05", "--lengths", "1.5", "--versions", "1",
            "--engines", "3", "--method", "simplex", "--workers", "1", "--no-plots"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    (design,) = (tmp_path / "a" / "designs").glob("*.json")
    data = json.loads(design.read_text())
    data["inputs"][0]["phases_rad"][0] += 0.5  # edited, label unchanged
    design.write_text(json.dumps(data))
    assert main(args + ["--out", str(tmp_path / "a"), "--resume"]) == 2
    design.write_text("{corrupt")
    assert main(args + ["--out", str(tmp_path / "a"), "--resume"]) == 2


def test_compare_on_two_workers_equals_one_and_a_killed_compare_resumes(tmp_path):
    base = ["compare", "--failures", "paper", "--methods", "none,paper", "--no-plots"]
    assert main(base + ["--workers", "2", "--out", str(tmp_path / "w2")]) == 0
    assert main(base + ["--workers", "1", "--out", str(tmp_path / "w1")]) == 0
    a = pd.read_csv(tmp_path / "w2" / "results.csv")
    b = pd.read_csv(tmp_path / "w1" / "results.csv")
    pd.testing.assert_frame_equal(a, b)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "sim", *base, "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(read_rows(out)) < 1:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 1 <= len(read_rows(out)) < 6
    assert main(base + ["--workers", "1", "--out", str(out), "--resume"]) == 0
    pd.testing.assert_frame_equal(pd.read_csv(out / "results.csv"), b)


def test_workers_of_a_killed_study_exit(tmp_path):
    """A study killed with SIGKILL cannot shut its pool down; its workers must not wait on
    their queues for ever."""
    import psutil

    out = tmp_path / "imu"
    cmd = [sys.executable, "-m", "sim", "study", "imu", "--cases", "6", "--workers", "2",
           "--method", "schroeder", "--backend", "pinv", "--no-plots", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    kids = []
    while time.time() < deadline and len(read_rows(out)) < 1:
        kids = psutil.Process(proc.pid).children(recursive=True) or kids
        time.sleep(0.05)
    kids = psutil.Process(proc.pid).children(recursive=True) or kids
    assert kids
    proc.kill()
    proc.wait()
    gone, alive = psutil.wait_procs(kids, timeout=20)
    for p in alive:
        p.kill()
    assert not alive, f"{len(alive)} workers outlived the study"


def test_ctrl_c_exits_cleanly_and_says_where_the_rows_are(tmp_path):
    out = tmp_path / "imu"
    cmd = [sys.executable, "-m", "sim", "study", "imu", "--cases", "6", "--workers", "2",
           "--method", "schroeder", "--backend", "pinv", "--no-plots", "--out", str(out)]
    # A shell without job control starts background jobs with SIGINT ignored, and Python
    # then keeps it ignored: give the study the terminal's default, as a user's Ctrl-C has.
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and len(read_rows(out)) < 1:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "--resume" in err and str(out / ROWS_FILE) in err


def test_compare_cases_draw_independent_imu_noise_per_failure():
    from sim.studies.compare import case_seeds, compare_cases

    todo = compare_cases("all", ("paper", "ours"), base_seed=0)
    seeds = {}
    for c in todo:
        seeds.setdefault((c["meta"]["engine"], c["meta"]["mode"]), set()).add(
            c["meta"]["imu_seed"])
        assert c["overrides"][-1] == f"imu.seed={c['meta']['imu_seed']}"
    assert all(len(v) == 1 for v in seeds.values())  # methods of a case share the draw
    assert len({next(iter(v)) for v in seeds.values()}) == 24  # cases do not
    assert case_seeds(0, 24) == case_seeds(0, 24) and case_seeds(1, 3) != case_seeds(0, 3)
