"""Full-size checks, deselected by default (``pytest -m slow``): minutes, not seconds."""

import pytest

pytestmark = pytest.mark.slow


def test_ours_lands_all_24_single_engine_failures_and_finds_each_engine(tmp_path):
    from sim.studies.compare import compare

    df = compare("all", ("ours",), tmp_path, plots=False)
    assert len(df) == 24 and (df.error == "").all()
    assert df.landed.all(), df[~df.landed][["engine", "mode"]]
    assert (df.identified_engine == df.engine).all()
    assert (df.touchdown_pitch_deg < 5.0).all() and (df.touchdown_horizontal_speed_mps < 1.4).all()


def test_imu_monte_carlo_slice_lands_every_case(tmp_path):
    from sim.studies.imu import run_imu_study

    df, _ = run_imu_study(40, out_dir=tmp_path, workers=2, plots=False, progress=False)
    assert (df.error == "").all() and df.landed.all()
    assert (df.identified_engine == 3).all()
