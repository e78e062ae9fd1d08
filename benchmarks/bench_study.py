"""IMU Monte Carlo throughput: cases per second on 1 worker and on all cores, and the
speed-up, measured in the same run on the default case (engine 3 loss, 1.5 s / 0.05,
CasADi maneuver, OSQP allocation), plus what that means for the full 2 000-case study.

    python benchmarks/bench_study.py [--cases 16]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from sim.studies.imu import run_imu_study


def rate(cases: int, workers: int) -> float:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        df, _ = run_imu_study(cases, out_dir=out, workers=workers, plots=False,
                              progress=False)
        wall = time.perf_counter() - t0
    assert (df.error == "").all(), df.error.unique()
    return cases / wall


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=16)
    a = p.parse_args()
    cores = os.cpu_count() or 1
    run_imu_study(1, out_dir=tempfile.mkdtemp(), workers=1, plots=False, progress=False)  # warm
    one = rate(a.cases, 1)
    alln = rate(a.cases, cores)
    print(f"IMU study, {a.cases} cases: 1 worker {one:.2f} cases/s, {cores} workers "
          f"{alln:.2f} cases/s, speed-up {alln / one:.2f}x")
    print(f"  2000 cases at {cores} workers: {2000 / alln / 60:.1f} min "
          "(target < 3 min, goal 60 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
