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
