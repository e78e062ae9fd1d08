"""Cost of one SLSFD update (8 engines, stacked force + pitch + yaw, the flight's default
frequency set for a 1.5 s maneuver) and of one full solve, against numpy.linalg.lstsq on
the same stacked matrix, in one run (target: update under 50 us).

    python benchmarks/bench_sysid.py
"""

from __future__ import annotations

import time

import numpy as np

from sysid import SLSFD, harmonic_frequencies


def per_call(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main() -> int:
    rng = np.random.default_rng(0)
    freqs = harmonic_frequencies(1.5, 12.0, 2.0 / 1.5)
    dt = 0.01
    est = SLSFD(freqs, dt)
    xs = rng.normal(size=(150, 3, 8))
    zs = rng.normal(size=(150, 3))
    samples = iter(range(10**9))

    def update():
        k = next(samples) % 150
        est.update(xs[k], zs[k])

    update_s = per_call(update, 3000)
    solve_s = per_call(est.solve, 200)
    a, y = est.stacked()
    lstsq_s = per_call(lambda: np.linalg.lstsq(a, y, rcond=None), 200)
    th = est.solve().theta
    agree = float(np.abs(th - np.linalg.lstsq(a, y, rcond=None)[0]).max())
    print(f"{len(freqs)} frequencies, stacked matrix {a.shape[0]} x {a.shape[1]}")
    print(f"  update          {update_s * 1e6:8.1f} us   (target < 50 us)")
    print(f"  solve (SVD, covariance, biases) {solve_s * 1e6:8.1f} us")
    print(f"  numpy lstsq     {lstsq_s * 1e6:8.1f} us   solve / lstsq = {solve_s / lstsq_s:.2f}; "
          f"max |theta difference| = {agree:.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
