"""Where an IMU-study flight's time goes: each part's share of ``Simulation.run``.

    python benchmarks/profile_study.py [--cases 6]

Flies ``--cases`` cases of the IMU study on one worker under cProfile, after a 2-case
warm-up (numba's caches loaded, imports done), and prints each part's cumulative time as
a share of the flights' (cProfile charges every Python call, so small calls read
heavier than they run; the shares rank the parts, they are not timings).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile

from sim.studies.imu import run_imu_study

# (file suffix, function name, label), in the order printed.
PARTS = [
    ("gnc/flight_software.py", "step", "flight-software step"),
    ("gnc/allocation/__init__.py", "solve", "  allocation"),
    ("gnc/guidance.py", "command", "  guidance"),
    ("gnc/navigation.py", "state", "  navigated state"),
    ("gnc/flight_software.py", "_update_balanced_share", "  balanced share"),
    ("gnc/control.py", "moment_command", "  attitude control"),
    ("gnc/flight_software.py", "on_imu", "IMU-rate path"),
    ("gnc/detection.py", "on_sample", "  detector"),
    ("gnc/adaptation.py", "_finish_with_lag", "  lag fit"),
    ("sysid/regressors.py", "push", "  aligner"),
    ("gnc/navigation.py", "update", "  strapdown navigation"),
    ("sim/compiled.py", "step", "physics step"),
    ("sim/run.py", "add", "log"),
]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=6)
    a = p.parse_args()
    if a.cases < 1:
        p.error(f"--cases = {a.cases}: must be >= 1")
    run_imu_study(2, out_dir=tempfile.mkdtemp(), workers=1, plots=False, progress=False)
    prof = cProfile.Profile()
    prof.enable()
    run_imu_study(a.cases, out_dir=tempfile.mkdtemp(), workers=1, plots=False,
                  progress=False)
    prof.disable()
    cum = {}
    for (path, _, name), (_, _, _, ct, _) in pstats.Stats(prof).stats.items():
        key = (path.replace("\\", "/"), name)
        cum[key] = cum.get(key, 0.0) + ct
    total = next((v for (f, n), v in cum.items() if f.endswith("sim/run.py") and n == "run"),
                 None)
    if not total:
        raise SystemExit("no Simulation.run in the profile")
    print(f"IMU study, {a.cases} cases on 1 worker under cProfile: {total:.2f} s in "
          "Simulation.run; shares of it:")
    for suffix, name, label in PARTS:
        t = sum(v for (f, n), v in cum.items() if f.endswith(suffix) and n == name)
        print(f"  {label:<24s} {100.0 * t / total:5.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
