"""Shared fixtures: runs that several tests read are flown once per session."""

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def nominal_run():
    from sim.config import load_scenario
    from sim.run import Simulation

    return Simulation(load_scenario()).run()


@pytest.fixture
def nominal_fsw():
    """A fresh flight software on the built-in scenario, at its initial state (not flown)."""
    from gnc.flight_software import build_flight_software
    from sim.config import load_scenario
    from sim.maneuvers import maneuver_for
    from sim.run import initial_state, planet_model

    scn = load_scenario()
    init = initial_state(scn)
    return build_flight_software(scn.vehicle, scn.guidance, scn.control, scn.allocation,
                                 scn.adaptation, planet_model(scn), init.r_m, init.v_mps,
                                 init.q, init.omega_radps, init.plane_normal,
                                 maneuver=maneuver_for(scn))
