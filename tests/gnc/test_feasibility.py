"""Balanced thrust with a stuck engine that cannot shut (gnc.feasibility), against the
closed form of the ring layout, and the run's infeasible_reason."""

import pytest

from gnc.config import VehicleConfig
from gnc.feasibility import balanced_thrust
from gnc.vehicle import engine_geometry


@pytest.mark.parametrize("stuck", range(1, 9))
def test_ring_needs_the_opposite_engine_at_full_thrust(stuck):
    # On a ring, only the diametrically opposite engine cancels the stuck one's moment at
    # the least thrust, and with the same arm it must match it: 2 x 100 kN.
    b = balanced_thrust(engine_geometry(VehicleConfig()), stuck)
    assert b.min_thrust_n == pytest.approx(200e3, rel=1e-9)
    assert b.min_lit == ((stuck + 3) % 8 + 1,)
    assert b.max_thrust_n == pytest.approx(800e3, rel=1e-9)
    # Heavier than 53.8 t it could hover on Mars; the 46.4 t lander cannot.
    assert b.hover_mass_limit_kg(3.7183) == pytest.approx(200e3 / 3.7183)


def test_run_says_why_a_stuck_engine_that_cannot_shut_cannot_hover():
    from sim.config import load_scenario
    from sim.run import Simulation

    base = ["failure.engine=2", "failure.mode=stuck", "sim.max_time_s=20.5",
            "adaptation.enabled=false"]
    stuck = Simulation(load_scenario(None, base + ["failure.can_shut_down=false"]),
                       history=False).run().summary
    assert "200 kN" in stuck["infeasible_reason"] and "terminal burn" in stuck[
        "infeasible_reason"]
    shut = Simulation(load_scenario(None, base), history=False).run().summary
    assert shut["infeasible_reason"] is None
