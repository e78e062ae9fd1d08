import json

import numpy as np
import pytest

from sim import maneuvers
from sim.config import load_scenario
from sim.maneuvers import DeferredManeuver, carried_maneuver, maneuver_for, spec_for
from sim.run import Simulation


def test_the_carried_maneuver_is_the_designed_one_to_the_bit():
    scn = load_scenario()
    lazy = carried_maneuver(scn)
    assert isinstance(lazy, DeferredManeuver) and not lazy.designed
    d = maneuver_for(scn)
    assert (lazy.T_s, lazy.amp) == (d.T_s, d.amp)
    for t in np.linspace(-0.1, d.T_s + 0.1, 57):
        assert np.array_equal(lazy.value(t), d.value(t))
    assert lazy.designed


def test_no_maneuver_is_carried_without_adaptation():
    assert carried_maneuver(load_scenario(None, ["adaptation.enabled=false"])) is None


def test_a_flight_that_flies_no_maneuver_designs_none():
    maneuvers._designed.cache_clear()
    res = Simulation(load_scenario(), history=False).run()
    assert res.summary["landed"]
    assert maneuvers._designed.cache_info().currsize == 0


@pytest.mark.parametrize("sets", [["failure.engine=3", "failure.mode=loss"]])
def test_a_flight_designing_its_maneuver_on_use_flies_as_one_handed_it(sets):
    scn = load_scenario(None, sets)
    maneuvers._designed.cache_clear()
    lazy = Simulation(scn, history=False).run().summary
    assert maneuvers._designed.cache_info().currsize == 1  # designed when flown
    handed = Simulation(scn, history=False, maneuver=maneuver_for(scn)).run().summary
    assert lazy["maneuvers"] >= 1 and lazy["landed"]
    # NaN-aware: the same numbers to the bit, NaN where NaN.
    assert json.dumps(lazy, sort_keys=True, default=str) == json.dumps(handed, sort_keys=True,
                                                                   default=str)
    assert spec_for(scn).T_s == scn.adaptation.maneuver_T_s
