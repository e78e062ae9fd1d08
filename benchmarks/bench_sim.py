"""Simulated seconds per wall second of the nominal run, and the cost of one FSW step.

    python benchmarks/bench_sim.py
"""

from __future__ import annotations

import time

from sim.config import load_scenario
from sim.run import Simulation


def _core_loop(compiled: bool, repeats: int = 3) -> tuple[float, float]:
    """Best wall time of the nominal flight without histories or plots (the core loop)."""
    scn = load_scenario(None, [f"sim.compiled={'true' if compiled else 'false'}"])
    Simulation(scn, history=False).run()  # warm: numba's cache, imports
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = Simulation(scn, history=False).run()
        best = min(best, time.perf_counter() - t0)
    return res.summary["flight_time_s"], best


def _rk4(repeats: int = 20000) -> tuple[float, float]:
    import numpy as np

    from sim import compiled
    from sim.dynamics import BodyParams, rk4_step

    p = BodyParams(4.2828e13, 3.3962e6, 1.96e-3, (1e-2, 3.0, 3.0), (0.4, 0.0, 0.0), 1.0)
    s = np.zeros(20)
    s[0], s[3], s[9], s[13] = 3.4e6, -100.0, 1.0, 4e4
    f, m, packed = np.array([3e5, 0, 0]), np.array([0, 1e3, -1e3]), compiled.pack_params(p)
    compiled.rk4_step(s, 0.01, f, m, 30.0, packed)
    out = []
    for fn, arg in ((rk4_step, p), (compiled.rk4_step, packed)):
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn(s, 0.01, f, m, 30.0, arg)
        out.append((time.perf_counter() - t0) / repeats)
    return out[0], out[1]


def main() -> int:
    ref_us, fast_us = _rk4()
    print(f"RK4 step: reference {ref_us * 1e6:.1f} us, compiled {fast_us * 1e6:.2f} us "
          f"({ref_us / fast_us:.0f}x)")
    sim_s, ref = _core_loop(False)
    _, fast = _core_loop(True)
    print(f"core loop (nominal, no history): reference {sim_s / ref:.0f}x real time, "
          f"compiled {sim_s / fast:.0f}x real time (ratio {ref / fast:.2f})")
    for backend in ("pinv", "osqp"):
        scn = load_scenario(None, [f"allocation.backend={backend}"])
        t0 = time.perf_counter()
        res = Simulation(scn).run()
        wall = time.perf_counter() - t0
        sim_s = res.summary["flight_time_s"]
        print(f"{backend:<5s} nominal run: {sim_s:.1f} s simulated in {wall:.2f} s wall = "
              f"{sim_s / wall:.0f}x real time")
    from gnc.flight_software import build_flight_software
    from sim.maneuvers import maneuver_for
    from sim.run import initial_state, planet_model

    scn = load_scenario()
    init = initial_state(scn)
    per_step = {}
    for compiled in (False, True):
        fsw = build_flight_software(scn.vehicle, scn.guidance, scn.control, scn.allocation,
                                    scn.adaptation, planet_model(scn), init.r_m, init.v_mps,
                                    init.q, init.omega_radps, init.plane_normal,
                                    maneuver=maneuver_for(scn), compiled=compiled)
        fsw.step()  # warm: the compiled predictor's cache, the first allocation
        n, best = 500, float("inf")
        for _ in range(5):  # best of five passes: this machine's speed wanders
            t0 = time.perf_counter()
            for _ in range(n):
                fsw.step()
            best = min(best, (time.perf_counter() - t0) / n * 1e6)
        per_step[compiled] = best
    print(f"one flight-software step (guidance+control+pinv allocation, gravity turn): "
          f"reference {per_step[False]:.0f} us, compiled {per_step[True]:.0f} us "
          f"(target <= 20 us)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
