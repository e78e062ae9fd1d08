"""Every CLI on bad input: exit 2, one line on stderr naming the field or flag, no
traceback, and nothing stale or partial left behind. Run as a user would, in a subprocess."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(args, cwd, timeout=120):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "latin1.toml").write_bytes("[vehicle]\n# caf\xe9\nmass_kg = 46400.0\n".encode("latin-1"))
    one_point = "[vehicle]\nengines_off_in_vertical = []\n" + "".join(
        "[[vehicle.engines]]\nposition_m = [-3.0, 0.0, 0.0]\n" for _ in range(4))
    (d / "one_point.toml").write_text(one_point)
    (d / "bad_sim.toml").write_text('[sim]\nrate_hz = "fast"\n')
    (d / "corrupt.json").write_text("{not json")
    (d / "no_theta.json").write_text(json.dumps({"landed": True}))
    (d / "a_file").write_text("x")
    return d


# (module and arguments, text the one stderr line must contain)
CASES = [
    (["sim", "run", "--set", "vehicle.mass_kg=-5"], "vehicle.mass_kg"),
    (["sim", "run", "{d}/latin1.toml"], "UTF-8"),
    (["sim", "run", "{d}/one_point.toml"], "uncontrollable"),
    (["sim", "run", "--set", "vehicle.engine_max_thrust_n=1e308"],
     "vehicle.engine_max_thrust_n"),
    (["sim", "run", "--set", "vehicle.engines.2.position_m=[1e308, 0.0, 0.0]"],
     "vehicle.engines[1].position_m"),
    (["sim", "run", "--set", "vehicle.engines.2.max_thrust_n=1e308"], "max_thrust_n"),
    (["sim", "run", "--set", "initial.altitude_m=1e308"], "initial.altitude_m"),
    (["sim", "run", "--set", "adaptation.maneuver_T_s=0.5"], "adaptation.maneuver_T_s"),
    (["sim", "run", "--set", "adaptation.maneuver_T_s=30"], "adaptation.maneuver_T_s"),
    (["sim", "run", "--out", "{d}/a_file"], "--out"),
    (["sim", "compare", "--set", "failure.engine=0", "--out", "{d}/c1"], "failure.engine"),
    (["sim", "study", "imu", "--cases", "2", "--set", "failure.engine=0", "--out", "{d}/s1"],
     "failure.engine"),
    (["sim", "study", "imu", "--cases", "2", "--set", "imu.seed=4", "--out", "{d}/s2"],
     "imu.seed"),
    (["sim", "study", "maneuver", "--set", "adaptation.seed=3", "--out", "{d}/s3"],
     "adaptation.seed"),
    (["sim", "study", "imu", "--workers", "0"], "--workers"),
    (["design.multisine", "--T", "1.5", "--amp", "0.05", "--starts", "0"], "--starts"),
    (["design.multisine", "--T", "1.5", "--amp", "0.05", "--fmax", "0"], "--fmax"),
    (["design.multisine", "--T", "1.5", "--amp", "nan"], "--amp"),
    (["design.multisine", "--T", "1.5", "--amp", "inf"], "--amp"),
    (["design.multisine", "--T", "nan", "--amp", "0.05"], "--T"),
    (["design.multisine", "--T", "1.5", "--amp", "0.05", "--fs", "nan"], "--fs"),
    (["design.multisine", "--T", "1.5", "--amp", "0.05", "--out", "{d}"], "--out"),
    (["sim", "study", "failure-time", "--modes", "stuck-forever", "--out", "{d}/f1"],
     "--modes"),
    (["sim.excursion", "--objectives", "peak", "--out", "{d}/e1"], "--objectives"),
    (["sim.excursion", "--at-s", "90", "--out", "{d}/e2"], "--at-s"),
    (["sim.excursion", "--amp", "5", "--out", "{d}/e3"], "adaptation.maneuver_amp"),
    (["gnc.linear_analysis", "--failure", "engine=x"], "--failure engine"),
    (["gnc.linear_analysis", "--failure", "engine=-1"], "--failure engine"),
    (["gnc.linear_analysis", "--failure", "engin=3"], "engin=3"),
    (["gnc.linear_analysis", "--failure", "engine=9"], "--failure engine"),
    (["gnc.linear_analysis", "--model", "estimated", "--estimate", "{d}/missing.json"],
     "--estimate"),
    (["gnc.linear_analysis", "--model", "estimated", "--estimate", "{d}/corrupt.json"],
     "--estimate"),
    (["gnc.linear_analysis", "--model", "estimated", "--estimate", "{d}/no_theta.json"],
     "theta_hat"),
    (["gnc.linear_analysis", "--time-s", "500"], "--time-s"),
    (["gnc.linear_analysis", "--time-s", "-1"], "--time-s"),
    (["gnc.linear_analysis", "--engine-lag-s", "-0.05"], "--engine-lag-s"),
    (["gnc.linear_analysis", "{d}/bad_sim.toml"], "sim.rate_hz"),
    (["gnc.linear_analysis", "--history", "{d}/corrupt.json"], "--history"),
]


@pytest.mark.parametrize("args,needle", CASES, ids=[" ".join(a[:4]) for a, _ in CASES])
def test_bad_input_is_one_line_exit_2(files, tmp_path, args, needle):
    argv = [a.replace("{d}", str(files)) for a in args]
    if argv[0] != "sim" or argv[1] != "run" or "--out" not in argv:
        if argv[:2] == ["sim", "run"]:
            argv += ["--out", str(tmp_path / "run")]
    before = set(os.listdir(files))
    r = run(argv, tmp_path)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    assert len(lines) == 1, r.stderr
    assert needle in lines[0], lines[0]
    # Nothing made for a refused request: no output folder, no new file beside the inputs.
    assert not (tmp_path / "run").exists()
    assert set(os.listdir(files)) == before


def test_a_failed_run_leaves_no_stale_success(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"landed": True}))
    (out / "history.parquet").write_text("old")
    # A vanishing inertia blows up on the first moment; an engine lost at 2 s makes one
    # (the nominal flight's moments can be exactly zero, which some machines' rounding
    # gives and others' does not).
    r = run(["sim", "run", "--no-plots", "--out", str(out),
             "--set", "vehicle.inertia_full_kgm2=[1e-300, 1e-300, 1e-300]",
             "--set", "failure.engine=3", "--set", "failure.time_s=2"], tmp_path)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr and "non-finite" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["landed"] is False and summary["end_reason"] == "non_finite_state"
    assert (out / "history.parquet").read_bytes() != b"old"


def test_a_refused_config_loses_nothing(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"landed": True}))
    r = run(["sim", "run", "--out", str(out), "--set", "vehicle.mass_kg=-5"], tmp_path)
    assert r.returncode == 2
    assert json.loads((out / "summary.json").read_text()) == {"landed": True}


def test_dask_address_where_nothing_listens_fails_fast_and_makes_no_folder(tmp_path):
    out = tmp_path / "study"
    t0 = time.perf_counter()
    r = run(["sim", "study", "imu", "--cases", "1", "--method", "schroeder", "--backend",
             "pinv", "--dask", "tcp://127.0.0.1:9", "--out", str(out)], tmp_path)
    wall = time.perf_counter() - t0
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--dask" in lines[0], r.stderr
    assert not out.exists()
    assert wall < 30.0, wall  # 10 s connect timeout plus start-up; a hang would be minutes
