"""`python -m sim run` end to end against the floor its libraries set: how long the
interpreter takes to import what the run needs, before any of our code runs, measured in
the same run as the command itself, each the best of ``--repeats`` fresh processes.

    python benchmarks/bench_startup.py [--repeats 3]

The issue's target is the run at 100x real time, start-up and plots included: the
nominal flight's simulated time over 100 is the budget, and the libraries' imports alone
are set against it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# What `python -m sim run` imports from outside the project (`python -X importtime -m sim
# run --no-plots`): the numerics, the history's table and its parquet writer, the JIT,
# the allocation solvers; matplotlib for the plot.
RUN_LIBRARIES = ("numpy", "scipy.optimize", "scipy.sparse", "pandas", "pyarrow.parquet",
                 "numba", "osqp", "daqp")
PLOT_LIBRARIES = ("matplotlib.pyplot",)


def best_wall_s(argv: list[str], repeats: int) -> float:
    """The least wall time [s] of ``repeats`` runs of ``python argv`` (a failure raises)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *argv], check=True, stdout=subprocess.DEVNULL,
                       env={**os.environ, "MPLBACKEND": "Agg"})
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="processes per row (default 3)")
    a = p.parse_args()
    if a.repeats < 1:
        p.error(f"--repeats = {a.repeats}: must be >= 1")
    with tempfile.TemporaryDirectory() as out:
        run = ["-m", "sim", "run", "--out", out]
        best_wall_s(run, 1)  # numba's on-disk cache and the OS's file cache warm
        flight_s = json.loads((Path(out) / "summary.json").read_text())["flight_time_s"]
        rows = [
            ("interpreter alone (python -c pass)", ["-c", "pass"]),
            ("the run's libraries imported", ["-c", "import " + ", ".join(RUN_LIBRARIES)]),
            ("  and matplotlib for the plot",
             ["-c", "import " + ", ".join(RUN_LIBRARIES + PLOT_LIBRARIES)]),
            ("python -m sim --help", ["-m", "sim", "--help"]),
            ("python -m sim run --no-plots", [*run, "--no-plots"]),
            ("python -m sim run", run),
        ]
        walls = {name: best_wall_s(argv, a.repeats) for name, argv in rows}
    budget = flight_s / 100.0
    print(f"nominal flight {flight_s:.2f} s simulated; 100x real time allows {budget:.3f} s "
          f"end to end (best of {a.repeats} processes each)")
    for name, wall in walls.items():
        print(f"  {name:<40s} {wall:6.3f} s  {flight_s / wall:6.1f}x real time  "
              f"{wall / budget:5.2f} budgets")
    floor = walls["  and matplotlib for the plot"]
    print(f"the libraries' imports alone take {floor / budget:.2f}x the 100x budget: "
          f"at most {flight_s / floor:.0f}x with them however fast the rest")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
