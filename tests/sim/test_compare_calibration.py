"""The closed-loop standard-error check of `sim compare` on rows with known errors."""

import json

import numpy as np
import pandas as pd
import pytest

from sim.studies.compare import standard_error_calibration


def test_calibration_reads_one_for_errors_as_large_as_reported():
    rng = np.random.default_rng(0)
    rows = []
    truth = np.r_[np.ones(8), np.zeros(3)]
    se = np.full(11, 0.01)
    for _ in range(4000):
        # The last parameter errs twice as much as it reports.
        est = truth + rng.normal(0.0, 1.0, 11) * se * np.r_[np.ones(10), 2.0]
        rows.append(dict(theta_hat=json.dumps(est.tolist()), theta_std_err=json.dumps(
            se.tolist()), theta_true=json.dumps(truth.tolist()), error=""))
    rows.append(dict(theta_hat="", theta_std_err="", theta_true="", error=""))  # no fit
    cal = standard_error_calibration(pd.DataFrame(rows))
    assert (cal.cases == 4000).all()
    assert cal.rms_normalised_error.iloc[:10].to_numpy() == pytest.approx(1.0, abs=0.05)
    assert cal.loc["bias Mz", "rms_normalised_error"] == pytest.approx(2.0, abs=0.1)
    assert cal.loc["eff 1", "median_abs_normalised_error"] == pytest.approx(0.674, abs=0.05)
    assert standard_error_calibration(pd.DataFrame(rows[-1:])) is None
