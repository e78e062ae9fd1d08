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


def test_a_lag_window_adds_nothing_and_gives_way_to_a_maneuver(adaptation):
    ad = adaptation
    ad.done, ad.start_s = True, None
    ad.listen_for_lag(30.0, 0, np.ones(ad.n))
    assert ad.listening and not ad.active
    assert not ad.excitation(30.5).any()
    assert ad._fixed() == {i: 1.0 for i in range(ad.n)}  # every efficiency held
    ad.listen_for_lag(30.1, 5, np.ones(ad.n))  # one window at a time
    assert ad.start_s == 30.0
    ad.start(30.2, 10)  # a failure detected meanwhile flies its maneuver over it
    assert ad.active and not ad.listening and ad.maneuvers == 1
    assert ad.excitation(30.2 + 0.3).any()
    ad.listen_for_lag(30.3, 15, np.ones(ad.n))  # not over a maneuver
    assert ad.active and ad.start_s == 30.2
    ad.done = True


@pytest.mark.parametrize("sets", [dict(closed_loop_lag=False),
                                  dict(engine_model_lag_s=0.05)])
def test_no_lag_window_when_switched_off_or_the_lag_is_known(adaptation, sets):
    from dataclasses import replace

    ad = adaptation
    ad.cfg = replace(ad.cfg, **sets)
    ad.done, ad.start_s = True, None
    ad.listen_for_lag(30.0, 0, np.ones(ad.n))
    assert not ad.listening and not ad.active


@pytest.mark.parametrize("status, lag_s, se_s, told", [
    ("estimated", 0.08, 0.002, True),
    ("estimated", 0.08, 0.015, True),
    ("estimated", 0.08, 0.017, False),  # standard error over a fifth of the lag
    ("estimated", 0.08, float("nan"), False),
    ("at bound", 0.3, 0.001, False),
    ("not identifiable", 0.0, float("nan"), False),
])
def test_a_closed_loop_lag_is_taken_only_when_the_data_tell_it(adaptation, status, lag_s,
                                                                se_s, told):
    from sysid import LagFit

    ad = adaptation
    ad.new_lag = ad.lag_fit = None
    fit = LagFit(result=None, lag_s=lag_s, lag_std_err_s=se_s, status=status)
    ad._take_closed_loop_lag(fit)
    assert (ad.new_lag is fit) is told and (ad.lag_fit is fit) is told
    assert ad.closed_loop_windows == 1


def _feed(ad, level, first_interval, count):
    from sysid.regressors import AlignedSample

    for k in range(first_interval, first_interval + count):
        ad.on_sample(AlignedSample(np.zeros(3), np.zeros(3), np.zeros(3),
                                   np.full(ad.n, level)), k, 4.0e4)
    return first_interval + count


def test_a_maneuver_flown_again_starts_its_engine_model_from_the_window_before(adaptation):
    """A repeat flown straight after a window: the engine model of its fit runs through
    the throttles flown last (the window's), not those before the first window; the
    completed window, fitted again, keeps the history it had."""
    ad = adaptation
    ad.done, ad.start_s = True, None
    k = _feed(ad, 0.6, 0, 300)  # before the failure
    ad.start(3.0, k)
    while ad.active:  # the first window, at other throttles (no excitation: no estimate)
        k = _feed(ad, 0.9, k, 1)
    before = ad._window()[2]
    assert before.shape[0] == ad._history.maxlen and (before[:-2] == 0.6).all()
    ad.start(k * ad.dt, k)  # flown again at once
    pre = ad._window()[2]
    assert pre.shape[0] == ad._history.maxlen and (pre == 0.9).all()
    ad.done = True
