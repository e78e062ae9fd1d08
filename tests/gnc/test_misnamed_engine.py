"""An engine locked out on the detector's word alone, lit again when the detector names
another engine soon after and the engines left without both could not hold the weight
(``gnc.flight_software.FlightSoftware._relight_if_misnamed``)."""

from pathlib import Path

import numpy as np
import pytest

from gnc.detection import Detection

SIX = Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml"


def _fsw(config=None):
    from gnc.flight_software import build_flight_software
    from sim.config import load_scenario
    from sim.maneuvers import maneuver_for
    from sim.run import initial_state, planet_model

    scn = load_scenario(config)
    init = initial_state(scn)
    return build_flight_software(scn.vehicle, scn.guidance, scn.control, scn.allocation,
                                 scn.adaptation, planet_model(scn), init.r_m, init.v_mps,
                                 init.q, init.omega_radps, init.plane_normal,
                                 maneuver=maneuver_for(scn))


def _named_twice(fsw, first: int, second: int, after_s: float) -> None:
    fsw._adopt_isolation(Detection(10.0, engine=first, mode="stuck", efficiency=0.0))
    assert fsw.locked_out[first - 1] and fsw.plant.efficiency[first - 1] == 0.0
    fsw._relight_if_misnamed(Detection(10.0 + after_s, engine=second, mode="stuck",
                                       efficiency=0.0))


def test_six_engines_cannot_balance_without_two_neighbours_so_the_first_is_lit_again():
    fsw = _fsw(SIX)
    _named_twice(fsw, 4, 3, 0.56)
    assert not fsw.locked_out[3] and fsw.relit_engines == 1
    assert fsw.plant.efficiency[3] == 1.0  # its efficiency before the isolation
    np.testing.assert_array_equal(fsw._q_eff, fsw.plant.effectiveness(fsw.geom))


def test_eight_engines_hold_the_weight_without_both_so_the_first_stays_out():
    fsw = _fsw()
    _named_twice(fsw, 4, 3, 0.56)
    assert fsw.locked_out[3] and fsw.relit_engines == 0


@pytest.mark.parametrize("after_s", [1.2, 5.0])
def test_a_second_failure_named_later_keeps_the_first_out(after_s):
    fsw = _fsw(SIX)
    _named_twice(fsw, 4, 3, after_s)
    assert fsw.locked_out[3] and fsw.relit_engines == 0


def test_an_estimate_since_the_isolation_is_believed():
    fsw = _fsw(SIX)
    fsw._adopt_isolation(Detection(10.0, engine=4, mode="stuck", efficiency=0.0))
    fsw._isolated_lockout = None  # what adopting an estimate does (FlightSoftware._adopt)
    fsw._relight_if_misnamed(Detection(10.5, engine=3, mode="stuck", efficiency=0.0))
    assert fsw.locked_out[3] and fsw.relit_engines == 0


def test_the_same_engine_named_again_is_not_lit():
    fsw = _fsw(SIX)
    _named_twice(fsw, 4, 4, 0.3)
    assert fsw.locked_out[3] and fsw.relit_engines == 0


# -- an isolation named wrong, put right by the estimate (FlightSoftware._restore_misnamed) --
def _estimate(theta, std_err):
    """What _restore_misnamed reads of an estimate: efficiencies then biases."""
    from types import SimpleNamespace

    return SimpleNamespace(theta=np.r_[theta, 0.0, 0.0, 0.0],
                           std_err=np.r_[std_err, 0.0, 0.0, 0.0])


def _named_then_estimated(named: int, mode: str, named_eff: float, seen, theta, std_err):
    from gnc.vehicle import PlantModel

    fsw = _fsw()
    fsw._adopt_isolation(Detection(52.08, engine=named, mode=mode, efficiency=named_eff))
    fsw.adaptation._lit_seen = np.isin(np.arange(8) + 1, seen)
    failed = np.asarray(theta) < fsw.adaptation.lockout
    plant = PlantModel(np.where(failed, 0.0, theta), np.zeros(3))
    guess, fsw._isolated_guess = fsw._isolated_guess, None
    return fsw, *fsw._restore_misnamed(guess, _estimate(theta, std_err), plant, failed)


DESCENT = (1, 3, 5, 7)  # the set the isolation's model chose: engine 8 out, engine 1 in


def test_an_engine_named_half_lost_gets_its_thrust_back_when_the_window_finds_another_lost():
    theta = [0.0, 1.0, 0.98, 1.0, 0.94, 1.0, 1.0, 0.476]  # engine 8: the isolation's, carried
    fsw, plant, failed = _named_then_estimated(8, "partial", 0.476, DESCENT, theta,
                                               [0.001, 0, 0.004, 0, 0.012, 0, 0.003, 0])
    assert plant.efficiency[7] == 1.0 and not failed[7] and failed[0]
    assert plant.efficiency[0] == 0.0 and fsw.restored_engines == 1


def test_an_engine_named_lost_and_locked_out_is_lit_again_when_another_is_found_lost():
    theta = [1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 0.0]
    fsw, plant, failed = _named_then_estimated(8, "loss", 0.0, (2, 3, 4, 6), theta,
                                               [0, 0.01, 0.01, 0.01, 0, 0.01, 0, 0])
    assert not fsw.locked_out[7] and not failed[7] and plant.efficiency[7] == 1.0
    assert failed[3] and fsw.restored_engines == 1


def test_the_named_engine_measured_in_the_window_is_left_to_the_estimate():
    theta = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.47]
    fsw, plant, failed = _named_then_estimated(8, "partial", 0.476, (1, 4, 5, 8), theta,
                                               [0.01, 0, 0, 0.01, 0.01, 0, 0, 0.01])
    assert plant.efficiency[7] == 0.47 and fsw.restored_engines == 0


@pytest.mark.parametrize("theta1, se1", [(0.95, 0.01),  # no other engine lost thrust
                                         (0.85, 0.01),  # less than half the thrust named
                                         (0.6, 0.2)])  # inside three standard errors
def test_the_isolation_stands_unless_another_engine_is_found_failed(theta1, se1):
    theta = [theta1, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.476]
    fsw, plant, failed = _named_then_estimated(8, "partial", 0.476, DESCENT, theta,
                                               [se1, 0, 0.01, 0, 0.01, 0, 0.01, 0])
    assert plant.efficiency[7] == 0.476 and fsw.restored_engines == 0


# -- an engine a repeat alone reads failed (FlightSoftware._unconfirmed) -----------------

def _estimate(theta, se):
    from types import SimpleNamespace

    return SimpleNamespace(theta=np.asarray(theta, float), std_err=np.asarray(se, float))


@pytest.mark.parametrize("theta8, se8, named, held", [
    (1.17, 0.13, 7, {7: 1.0}),  # read healthy beyond 3 se: held at 1 (at most 1)
    (0.80, 0.10, 7, {7: 0.8}),  # 0.8 - 0.3 > 0.3: held at its value
    (0.55, 0.10, 7, {}),  # within 3 se of the lockout line: the repeat may shut it
    (1.17, 0.0, 7, {}),  # not estimated (held) in the window repeated: nothing to go by
    (1.17, 0.13, 8, {}),  # the engine the detection named: the repeat confirms it
])
def test_an_engine_a_repeat_alone_reads_failed_is_held_unless_named_or_doubtful(
        theta8, se8, named, held):
    fsw = _fsw()
    assert fsw.adaptation.lockout == pytest.approx(0.3)
    fsw.detections.append(Detection(8.88, engine=named, mode="stuck", efficiency=0.0))
    theta = np.ones(8)
    theta[6], theta[7] = 0.0, theta8
    se = np.full(8, 0.1)
    se[7] = se8
    new = np.zeros(8, bool)
    new[7] = True
    assert fsw._unconfirmed(_estimate(theta, se), new) == held
    assert fsw._unconfirmed(None, new) == {}  # not a repeat
    assert fsw._unconfirmed(_estimate(theta, se), np.zeros(8, bool)) == {}
