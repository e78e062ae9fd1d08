"""Shared fixtures: runs that several tests read are flown once per session."""

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def nominal_run():
    from sim.config import load_scenario
    from sim.run import Simulation

    return Simulation(load_scenario()).run()
