"""Wall time of the default multisine design (8 inputs, 10 starts) for T = 1.5 s and 4.0 s,
CasADi against the simplex baseline, in one run (target: CasADi T = 1.5 s under 3 s).

    python benchmarks/bench_multisine.py
"""

from __future__ import annotations

import time

from design.multisine import design


def main() -> int:
    design(1.5, 0.05, starts=1)  # import casadi and IPOPT once, outside the timing
    print(f"{'T [s]':>6s} {'method':>8s} {'wall [s]':>9s} {'worst RPF':>10s} {'vs simplex':>11s}")
    for T in (1.5, 4.0):
        walls = {}
        for method in ("simplex", "casadi"):
            t0 = time.perf_counter()
            d = design(T, 0.05, method=method, starts=10)
            walls[method] = time.perf_counter() - t0
            worst = max(i.rpf for i in d.inputs)
            print(f"{T:6.1f} {method:>8s} {walls[method]:9.2f} {worst:10.3f} "
                  f"{walls[method] / walls['simplex']:10.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
