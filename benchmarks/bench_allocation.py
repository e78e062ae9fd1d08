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
        alloc = Allocator(backend=backend, scales=scales, weights=np.array([1.0, 10, 10]))
        n = args.problems if backend != "cvxpy" else min(args.problems, 300)
        times = np.empty(n)
        interior = np.zeros(n, bool)
        for k in range(n):
            t0 = time.perf_counter()
            r = alloc.solve(q, cmds[k], lo, hi)
            times[k] = time.perf_counter() - t0
            interior[k] = r.detail == "interior"
        sat = times[~interior] if (~interior).any() else times
        rows[backend] = (np.median(times) * 1e6, np.percentile(times, 99) * 1e6,
                         np.median(sat) * 1e6, interior.mean())
    base = rows["pinv"][0]
    print(f"{'backend':<8s} {'median [us]':>12s} {'p99 [us]':>10s} {'median / pinv':>14s} "
          f"{'interior':>9s} {'median, bound active [us]':>26s}")
    for b, (med, p99, med_sat, frac) in rows.items():
        print(f"{b:<8s} {med:12.1f} {p99:10.1f} {med / base:14.2f} {frac:9.0%} {med_sat:26.1f}")
    print("(times include the common front end: input checks, lockout, fallback guard; "
          "'interior' steps touch no bound and are answered in closed form)")
    raw, front = _raw_daqp(q, cmds, lo, hi, scales)
    print(f"bound active: raw DAQP (update + solve on the built QP) {raw:.1f} us, Allocator "
          f"daqp {front:.1f} us: {front / raw:.2f}x (target <= 2x)")
    return 0


def _raw_daqp(q, cmds, lo, hi, scales) -> tuple[float, float]:
    """Median time [us] of DAQP's own update + solve on the saturated steps' QPs, and of
    the Allocator's daqp solve on the same steps (same run)."""
    import daqp

    from gnc.allocation import AllocationProblem, scaled_rows

    weights = np.array([1.0, 10, 10])
    alloc = Allocator(backend="daqp", scales=scales, weights=weights)
    active = hi > 0.0
    built, front = [], []
    for c in cmds:
        t0 = time.perf_counter()
        r = alloc.solve(q, c, lo, hi)
        dt = time.perf_counter() - t0
        if r.detail == "interior":
            continue
        front.append(dt)
        prob = AllocationProblem(q[:, active], c, lo[active], hi[active], np.zeros(3),
                                 weights, scales, alloc.regularization,
                                 0.5 * (lo[active] + hi[active]))
        a, y = scaled_rows(prob)
        n = prob.n
        eps = max(prob.regularization, 1e-12)
        built.append((2.0 * (a.T @ a + eps * np.eye(n)),
                      -2.0 * (a.T @ y + eps * prob.preferred), prob.lower, prob.upper))
    model = daqp.Model()
    h0, f0, l0, u0 = built[0]
    model.setup(h0, f0, np.zeros((0, len(f0))), u0, l0, np.zeros(len(f0), dtype=np.int32))
    raw = []
    for h, f, lw, up in built:
        t0 = time.perf_counter()
        model.update(H=h, f=f, bupper=up, blower=lw)
        model.solve()
        raw.append(time.perf_counter() - t0)
    return float(np.median(raw) * 1e6), float(np.median(front) * 1e6)


if __name__ == "__main__":
    raise SystemExit(main())
