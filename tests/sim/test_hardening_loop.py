"""The simulation loop on bad numbers: non-finite states stop the run, propellant runs out
cleanly, and a burst of non-finite commands is flown through on the allocator's fallback."""

import math

import numpy as np

from sim.config import load_scenario
from sim.run import Simulation


def test_a_burst_of_nan_commands_is_flown_through_on_the_held_solution():
    """The documented safe fallback, in closed loop: for 0.4 s at 30 s the attitude
    command is NaN; the allocator holds its previous throttles and the vehicle lands."""
    def offset(t):
        return np.full(3, np.nan) if 30.0 <= t < 30.4 else np.zeros(3)

    scn = load_scenario(None, ["allocation.backend=osqp"])
    res = Simulation(scn, pointing_offset=offset).run()
    s = res.summary
    assert s["allocator_fallbacks"] == 20  # 0.4 s at 50 Hz, every one said so
    assert s["landed"], s
    assert np.isfinite(res.history["throttle_cmd"]).all()


def test_a_non_finite_state_stops_the_run_at_once():
    """An absurd inertia makes the rigid body blow up on the first moment (an engine lost
    at 2 s makes one: a nominal flight's can be exactly zero on one machine's rounding);
    the loop must stop at the first non-finite state instead of running to max_time_s."""
    scn = load_scenario(None, ["vehicle.inertia_full_kgm2=[1e-300, 1e-300, 1e-300]",
                               "failure.engine=3", "failure.time_s=2", "sim.max_time_s=150"])
    res = Simulation(scn, history=False).run()
    s = res.summary
    assert s["end_reason"] == "non_finite_state"
    assert s["landed"] is False and s["touched_down"] is False
    assert s["end_time_s"] < 150.0


def test_propellant_runs_out_cleanly_and_mass_stays_above_dry():
    scn = load_scenario(None, ["vehicle.propellant_kg=3000"])
    res = Simulation(scn).run()
    s = res.summary
    dry = scn.vehicle.mass_kg - scn.vehicle.propellant_kg
    assert s["propellant_exhausted"] is True
    assert math.isfinite(s["propellant_exhausted_time_s"])
    assert s["fuel_used_kg"] <= scn.vehicle.propellant_kg + 1e-6
    assert res.history["mass_kg"].min() >= dry - 1e-6
    # After burnout no thrust at all.
    after = res.history["time_s"] > s["propellant_exhausted_time_s"] + 0.05
    assert np.all(res.history["thrust_n"][after] == 0.0)
