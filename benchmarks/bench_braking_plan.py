"""What a planned braking (gnc.braking_plan) costs the flight software, against its period.

    python benchmarks/bench_braking_plan.py [--repeats 20]

From the state of two engines lost in the gravity turn (the second at 30 s: 1457 m above
the gate, 156 m/s across, 118 m/s down, 42.3 t, 433 kN balanced, planned on 90 % of it):
the first plan (the whole search), a plan from the last one's final time (every later
update), and one fixed-time cone program, each as a share of the 0.5 s guidance update.
And an update at the edge of the thrust (the second loss at 40 s, where only all of it
meets the gate): the plan on 90 %, on all of it, then the least share that meets
(``least_share_plan``), the search a guidance update makes there.
"""

from __future__ import annotations

import argparse
import time

from gnc.braking_plan import least_share_plan, plan_braking, solve_fixed_time

THRUST_N, MASS_KG, ISP_S, G0 = 0.9 * 433e3, 42300.0, 360.0, 9.80665
STATE = dict(height=1456.8, v_across=155.9, v_up=-118.3, gate_speed=2.5, g=3.71,
             accel0=THRUST_N / MASS_KG, mdot_over_m=433e3 / (ISP_S * G0) / MASS_KG)
UPDATE_S = 0.5  # guidance.update_hz = 2
# Pair 1 / 3 at its second loss at 40 s: height, across, up, gate speed, gravity; the
# thrust over the mass on all 433 kN; the flow over the mass.
EDGE, EDGE_FULL, EDGE_MDOT = (463.1, 68.31, -75.92, 2.5, 3.717), 10.59, 0.003


def _edge_update():
    from gnc.guidance import BRAKING_PLAN_MISS_MPS, BRAKING_PLAN_SHARE, BRAKING_PLAN_SHARE_STEPS

    plan_braking(*EDGE, BRAKING_PLAN_SHARE * EDGE_FULL, EDGE_MDOT)
    full = plan_braking(*EDGE, EDGE_FULL, EDGE_MDOT)
    return least_share_plan(full, *EDGE, EDGE_FULL, EDGE_MDOT, BRAKING_PLAN_SHARE,
                            BRAKING_PLAN_SHARE_STEPS, BRAKING_PLAN_MISS_MPS)


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=20)
    a = p.parse_args()
    first = plan_braking(**STATE)  # also warms the imports
    print(f"plan: t_f {first.t_f_s:.2f} s, gate velocity error {first.gate_error_mps:.2g} m/s")
    rows = [("first plan (grid + golden section)", lambda: plan_braking(**STATE)),
            ("plan from the last one's final time",
             lambda: plan_braking(**STATE, t_guess_s=first.t_f_s - UPDATE_S)),
            ("one fixed-time cone program", lambda: solve_fixed_time(first.t_f_s, **STATE)),
            ("an update at the edge (90 %, all, least)", _edge_update)]
    for name, fn in rows:
        s = _best(fn, a.repeats)
        print(f"{name:<42s} {s * 1e3:7.2f} ms = {s / UPDATE_S:6.1%} of a {UPDATE_S:g} s update")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
