"""Cost of one SLSFD update (8 engines, stacked force + pitch + yaw, the flight's default
frequency set for a 1.5 s maneuver) and of one full solve, against numpy.linalg.lstsq on
the same stacked matrix, in one run (target: update under 50 us); then the engine-response
search (lag and dead time, variable projection): its objective against the full SLSFD solve
it stands for, and one whole fit.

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
    lag_search(freqs, dt, rng)
    return 0


def lag_search(freqs, dt, rng) -> None:
    from sysid import fit_with_lag, per_engine_lags
    from sysid.lag import _SearchResidual, _solve, engine_response

    q = rng.uniform(-1.0, 1.0, (3, 8))
    t = np.arange(200) * dt
    u = 0.6 + 0.05 * np.sin(2 * np.pi * np.outer(t, freqs[:8]) + rng.uniform(0, 6, 8))

    def reg(th):
        return q * th

    z = np.einsum("oi,ki->ko", q, engine_response(u, 0.05, dt, 0.02))[50:]
    z = z + rng.normal(0.0, 0.01, z.shape)
    fast = _SearchResidual(freqs, dt, u, z, reg, 50, None, True)
    fast_s = per_call(lambda: fast(0.05, 0.02), 300)
    full_s = per_call(lambda: _solve(freqs, dt, u, z, reg, 0.05, 50, None, True,
                                     delay=0.02), 300)
    same = abs(fast(0.05, 0.02) / _solve(freqs, dt, u, z, reg, 0.05, 50, None, True,
                                          delay=0.02)[1] - 1.0)
    pre, win = u[:50], u[50:]
    lag_s = per_call(lambda: fit_with_lag(freqs, dt, win, z, reg, pre_throttles=pre,
                                          transient=True), 5)
    both_s = per_call(lambda: fit_with_lag(freqs, dt, win, z, reg, pre_throttles=pre,
                                           transient=True, delay_range_s=(0.0, 0.06)), 5)
    fit = fit_with_lag(freqs, dt, win, z, reg, pre_throttles=pre, transient=True,
                       delay_range_s=(0.0, 0.06))
    each_s = per_call(lambda: per_engine_lags(freqs, dt, win, z, reg, fit, pre_throttles=pre,
                                              transient=True, delay_max_s=0.06), 5)
    print("engine response search (150 samples + 50 before, 8 engines, transient columns)")
    print(f"  objective       {fast_s * 1e6:8.1f} us   the full solve it stands for "
          f"{full_s * 1e6:.1f} us: {full_s / fast_s:.1f}x; relative difference {same:.1e}")
    print(f"  fit, lag only   {lag_s * 1e3:8.1f} ms")
    print(f"  fit, lag + dead time {both_s * 1e3:8.1f} ms (found {fit.lag_s:.4f} s, "
          f"{fit.delay_s:.4f} s; truth 0.05, 0.02)")
    print(f"  per-engine lags {each_s * 1e3:8.1f} ms")


if __name__ == "__main__":
    raise SystemExit(main())
