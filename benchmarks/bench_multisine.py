"""Wall time of the default multisine design (8 inputs, 10 starts) for T = 1.5 s and 4.0 s,
CasADi against the simplex baseline, in one run (target: CasADi T = 1.5 s under 3 s).

    python benchmarks/bench_multisine.py
"""

from __future__ import annotations

import time

import numpy as np

from design.multisine import design, rpf

# SIDPAC mkmsswp's own figures (GNU Octave; 100 Hz, fmax 12 Hz, fmin 2/T, t = 0:dt:T), as
# quoted by the estimation-fidelity issue: (worst, median) RPF over the 8 inputs.
SIDPAC = {1.5: (1.416, 1.362), 4.0: (1.248, 1.225)}


def rpf_inclusive(d) -> np.ndarray:
    """Each input's RPF on t = 0:dt:T, both ends (SIDPAC's grid)."""
    t = np.arange(int(round(d.T_s * d.fs_hz)) + 1) / d.fs_hz
    return np.array([rpf((i.amplitudes[:, None] * np.sin(
        2 * np.pi * i.freqs_hz[:, None] * t + i.phases_rad[:, None])).sum(0))
        for i in d.inputs])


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
            if method == "simplex":
                v = rpf_inclusive(d)
                w, m = SIDPAC[T]
                print(f"{'':6s} {'':8s} on t = 0:dt:T: worst {v.max():.3f} (SIDPAC {w}), "
                      f"median {np.median(v):.3f} (SIDPAC {m})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
