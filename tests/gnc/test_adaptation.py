"""The maneuver the adaptation flies (gnc.adaptation): one period or several."""

import numpy as np
import pytest


@pytest.fixture
def adaptation(nominal_fsw):
    return nominal_fsw.adaptation


@pytest.mark.parametrize("periods", [1, 2, 3])
def test_a_maneuver_of_several_periods_is_the_multisine_again_each_period(adaptation,
                                                                          periods):
    ad = adaptation
    T, dt = ad.cfg.maneuver_T_s, ad.dt
    ad.done, ad.start_s = True, None
    ad.start(10.0, 0, periods=periods)
    assert ad.window_s == pytest.approx(periods * T)
    assert ad._n_samples == round(periods * T / dt)
    # From before the window starts (a maneuver on an isolation is started 0.3 s ahead)
    # to after it ends.
    tau = np.arange(-0.5, periods * T + 0.5, 0.01)
    flown = np.array([ad.excitation(10.0 + t) for t in tau])
    one = np.array([ad.design.value(t % T) if 0.0 <= t < periods * T - 1e-12 else
                    np.zeros(ad.n) for t in tau])
    np.testing.assert_allclose(flown, one, atol=1e-12)
    # Whole periods of a zero-mean multisine, then nothing.
    inside = (tau >= 0.0) & (tau < periods * T - 1e-9)
    assert np.abs(flown[inside]).max() == pytest.approx(ad.cfg.maneuver_amp, rel=1e-6)
    assert not flown[~inside].any()
    ad.done = True


def test_a_maneuver_of_no_periods_is_refused(adaptation):
    adaptation.done = True
    with pytest.raises(ValueError, match="periods = 0"):
        adaptation.start(10.0, 0, periods=0)
