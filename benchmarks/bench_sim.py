"""Simulated seconds per wall second of the nominal run, and the cost of one FSW step.

    python benchmarks/bench_sim.py
"""

from __future__ import annotations

import time

from sim.config import load_scenario
from sim.run import Simulation


def main() -> int:
    for backend in ("pinv", "osqp"):
        scn = load_scenario(None, [f"allocation.backend={backend}"])
        t0 = time.perf_counter()
        res = Simulation(scn).run()
        wall = time.perf_counter() - t0
        sim_s = res.summary["flight_time_s"]
        print(f"{backend:<5s} nominal run: {sim_s:.1f} s simulated in {wall:.2f} s wall = "
              f"{sim_s / wall:.0f}x real time")
    from gnc.flight_software import build_flight_software
    from sim.run import initial_state, planet_model

    scn = load_scenario()
    init = initial_state(scn)
    from sim.maneuvers import maneuver_for

    fsw = build_flight_software(scn.vehicle, scn.guidance, scn.control, scn.allocation,
                                scn.adaptation, planet_model(scn), init.r_m, init.v_mps,
                                init.q, init.omega_radps, init.plane_normal,
                                maneuver=maneuver_for(scn))
    n = 500
    t0 = time.perf_counter()
    for _ in range(n):
        fsw.step()
    print(f"one flight-software step (guidance+control+pinv allocation): "
          f"{(time.perf_counter() - t0) / n * 1e6:.0f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
