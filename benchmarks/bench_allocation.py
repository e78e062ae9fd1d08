"""Time per allocation solve of each backend on one problem stream, against pinv.

    python benchmarks/bench_allocation.py [--problems 3000]

The stream is a slowly varying command, as in the control loop (warm starts matter), with
one engine locked and a quarter of the commands outside the attainable set.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from gnc.allocation import Allocator
from gnc.config import VehicleConfig
from gnc.vehicle import PlantModel, engine_geometry, reference_scales


def stream(n_problems: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    geom = engine_geometry(VehicleConfig())
    q = PlantModel(np.r_[np.ones(7), 0.0]).effectiveness(geom)
    lo, hi = np.full(8, 0.2), np.ones(8)
    lo[7] = hi[7] = 0.0
    t = np.arange(n_problems) * 0.02
    fx = 4.8e5 + 1e5 * np.sin(0.3 * t)
    my = 8e4 * np.sin(1.1 * t) + rng.normal(0, 5e3, n_problems)
    mz = 8e4 * np.cos(0.7 * t) + rng.normal(0, 5e3, n_problems)
    big = rng.random(n_problems) < 0.25
    my[big] *= 4.0
    return q, np.c_[fx, my, mz], lo, hi


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=3000)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    q, cmds, lo, hi = stream(args.problems)
    scales = reference_scales(VehicleConfig())
    rows = {}
    for backend in ["pinv", "daqp", "osqp", "cvxpy"]:
        for compiled in ([False, True] if backend != "cvxpy" else [False]):
            alloc = Allocator(backend=backend, scales=scales, weights=np.array([1.0, 10, 10]),
                              compiled=compiled)
            alloc.solve(q, cmds[0], lo, hi)  # set-up and compilation are not timed
            n = args.problems if backend != "cvxpy" else min(args.problems, 300)
            times = np.empty(n)
            interior = np.zeros(n, bool)
            for k in range(n):
                t0 = time.perf_counter()
                r = alloc.solve(q, cmds[k], lo, hi)
                times[k] = time.perf_counter() - t0
                interior[k] = r.detail == "interior"
            sat = times[~interior] if (~interior).any() else times
            rows[backend + (" compiled" if compiled else "")] = (
                np.median(times) * 1e6, np.percentile(times, 99) * 1e6, np.median(sat) * 1e6,
                interior.mean())
    base = rows["pinv"][0]
    print(f"{'backend':<15s} {'median [us]':>12s} {'p99 [us]':>10s} {'median / pinv':>14s} "
          f"{'interior':>9s} {'median, bound active [us]':>26s}")
    for b, (med, p99, med_sat, frac) in rows.items():
        print(f"{b:<15s} {med:12.1f} {p99:10.1f} {med / base:14.2f} {frac:9.0%} "
              f"{med_sat:26.1f}")
    print("(times include the common front end: input checks, lockout, KKT check and polish, "
          "fallback guard; 'interior' steps touch no bound and are answered in closed form; "
          "'compiled': Allocator(compiled=True), the flight software's default)")
    raw, front, ref = _raw_daqp(q, cmds, lo, hi, scales)
    print(f"bound active, passes in turn: raw DAQP (daqp.Model update + solve on "
          f"the built QP) {raw:.1f} us; Allocator daqp compiled {front:.1f} us: "
          f"{front / raw:.2f}x (target <= 2x); reference {ref:.1f} us: {ref / raw:.1f}x")
    return 0


def _raw_daqp(q, cmds, lo, hi, scales) -> tuple[float, float, float]:
    """Median times [us] on the steps with a bound active of DAQP's own update + solve on
    the QP built for that step, of the compiled Allocator's daqp solve (best of five passes
    each, taken in turn) and of the reference Allocator's (one pass)."""
    import daqp

    from gnc.allocation import AllocationProblem, scaled_rows

    weights = np.array([1.0, 10, 10])
    fast = Allocator(backend="daqp", scales=scales, weights=weights, compiled=True)
    ref = Allocator(backend="daqp", scales=scales, weights=weights)
    active = hi > 0.0
    steps = []
    for c in cmds:
        if ref.solve(q, c, lo, hi).detail == "interior":
            continue
        prob = AllocationProblem(q[:, active], c, lo[active], hi[active], np.zeros(3),
                                 weights, scales, ref.regularization,
                                 0.5 * (lo[active] + hi[active]))
        a, y = scaled_rows(prob)
        eps = max(prob.regularization, 1e-12)
        steps.append((c, 2.0 * (a.T @ a + eps * np.eye(prob.n)),
                      -2.0 * (a.T @ y + eps * prob.preferred), prob.lower, prob.upper))
    model = daqp.Model()
    _, h0, f0, l0, u0 = steps[0]
    model.setup(h0, f0, np.zeros((0, len(f0))), u0, l0, np.zeros(len(f0), dtype=np.int32))
    fast.solve(q, steps[0][0], lo, hi)

    def raw_pass():
        out = np.empty(len(steps))
        for k, (_, h, f, lw, up) in enumerate(steps):
            t0 = time.perf_counter()
            model.update(H=h, f=f, bupper=up, blower=lw)
            model.solve()
            out[k] = time.perf_counter() - t0
        return np.median(out)

    def alloc_pass(alloc):
        out = np.empty(len(steps))
        for k, step in enumerate(steps):
            t0 = time.perf_counter()
            alloc.solve(q, step[0], lo, hi)
            out[k] = time.perf_counter() - t0
        return np.median(out)

    # Passes in turn, the best of five each: the machine's drift hits both alike.
    raw, front = [], []
    for _ in range(5):
        raw.append(raw_pass())
        front.append(alloc_pass(fast))
    slow = alloc_pass(ref)
    return float(min(raw) * 1e6), float(min(front) * 1e6), float(slow * 1e6)


if __name__ == "__main__":
    raise SystemExit(main())
