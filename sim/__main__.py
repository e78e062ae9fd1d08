"""Command line: ``python -m sim run|compare|study ...`` (see ``--help``)."""

from __future__ import annotations

import argparse
import os
import sys

from gnc.allocation import UnknownBackendError
from gnc.cli import OneLineParser
from gnc.config import ConfigError
from sim.outputs import OutputError
from sim.study_runner import StudyError, StudyInterrupted


def _cmd_run(args) -> int:
    from sim.config import load_scenario
    from sim.outputs import prepare_out_dir, summary_table, write_run
    from sim.run import Simulation

    scn = load_scenario(args.config, args.set or [])
    prepare_out_dir(args.out)  # before the flight: a bad --out fails now, not after it
    result = Simulation(scn).run()
    paths = write_run(result, args.out, plots=not args.no_plots)
    print(f"scenario: {args.config or 'built-in nominal'}  (allocation: "
          f"{scn.allocation.backend})")
    print(summary_table(result.summary))
    for name, p in paths.items():
        print(f"  {name:<16s} -> {p}")
    if result.summary.get("end_reason") == "non_finite_state":
        print(f"error: the simulated state became non-finite at t = "
              f"{result.summary['end_time_s']:.3f} s; the run stopped there (summary: "
              "landed false, end_reason non_finite_state)", file=sys.stderr)
        return 1
    return 0


def _cmd_compare(args) -> int:
    from sim.compare import compare

    methods = tuple(args.methods.split(",")) if args.methods else (
        "none", "paper", "ours", "qp+simplex", "pinv+casadi")
    df = compare(args.failures, methods, args.out, plots=not args.no_plots,
                 overrides=args.set or [], workers=args.workers, dask_address=args.dask,
                 resume=args.resume, retry_errors=args.retry_errors)
    cols = ["engine", "mode", "method", "landed", "touchdown_vertical_speed_mps",
            "touchdown_horizontal_speed_mps", "touchdown_pitch_deg", "fit_error"]
    print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    for m in methods:
        sub = df[df.method == m]
        print(f"  {m:<12s} landed {int(sub.landed.sum())}/{len(sub)}")
    print(f"  tables and plots -> {args.out}/ (results.csv, results.parquet, results.md)")
    errored = df[df.error != ""]
    if len(errored):
        first = errored.iloc[0]
        print(f"error: {len(errored)} of {len(df)} cases crashed (first: engine "
              f"{first.engine} {first['mode']} {first.method}: {first.error}); see the "
              f"'error' column of {args.out}/results.csv", file=sys.stderr)
        return 1
    return 0


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None


def _engines(text: str) -> list[int]:
    """``1-8``, ``3`` or ``1,4,5``."""
    out: list[int] = []
    try:
        for part in text.split(","):
            a, sep, b = part.partition("-")
            out += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected e.g. 1-8 or 1,4,5") from None
    return out


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number >= 1")
    return v


def _words(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _cmd_study(args) -> int:
    common = dict(out_dir=args.out, config=args.config, overrides=args.set or [],
                  workers=args.workers, dask_address=args.dask, resume=args.resume,
                  retry_errors=args.retry_errors, plots=not args.no_plots)
    if args.study == "maneuver":
        from sim.study_maneuver import run_maneuver_study

        modes = _words(args.modes)
        bad = [m for m in modes if m not in ("loss", "stuck", "partial")]
        if bad:
            raise StudyError(f"--modes {','.join(bad)}: each must be loss, stuck or partial")
        df, paths = run_maneuver_study(args.amps, args.lengths, args.versions, args.engines,
                                       modes, _words(args.method), args.starts, **common)
        print(paths["summary"].read_text().split("\n\n")[0])
        print(paths["summary"].read_text().split("\n\n")[1])
    else:
        from sim.study_imu import run_imu_study

        df, paths = run_imu_study(args.cases, _words(args.preset_range), args.T, args.amp,
                                  args.engine, args.mode, args.seed, args.method,
                                  args.backend, **common)
        print(paths["correlation"].read_text())
        print(paths["ranges"].read_text())
    crashed = int((df.error != "").sum())
    print(f"{len(df)} cases, {int(df.landed.sum())} landed, {crashed} crashed "
          "(errors in the 'error' column)")
    for name, p in paths.items():
        print(f"  {name:<24s} -> {p}")
    return 0


def _study_parser(sub) -> None:
    st = sub.add_parser("study", help="run a study: maneuver design space or IMU Monte Carlo",
                        description="Studies of the paper's Sec. V, locally or on Dask.")
    kinds = st.add_subparsers(dest="study", required=True)

    def common(p):
        p.add_argument("--config", default=None, help="scenario TOML every case starts from")
        p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                       help="override a config value in every case (repeatable)")
        p.add_argument("--workers", type=_positive_int, default=None,
                       help="local worker processes (default: all cores)")
        p.add_argument("--dask", default=None, metavar="ADDRESS",
                       help="run on the Dask cluster whose scheduler is at ADDRESS")
        p.add_argument("--resume", action="store_true",
                       help="keep the rows already in --out and run only missing cases")
        p.add_argument("--retry-errors", action="store_true",
                       help="with --resume, also re-run cases recorded with an error")
        p.add_argument("--no-plots", action="store_true")
        p.set_defaults(func=_cmd_study)

    m = kinds.add_parser("maneuver", help="maneuver design space (Table 1, Figures 4-5)",
                         description="Fly every amplitude x length x design version x "
                                     "failure with adaptation, plus no-adaptation and "
                                     "nominal references.")
    m.add_argument("--amps", type=_floats, default=[0.3, 0.2, 0.1, 0.05],
                   help="throttle amplitudes, fractions of full thrust (default 0.3,0.2,0.1,0.05)")
    m.add_argument("--lengths", type=_floats, default=[4.0, 3.5, 3.0, 2.5, 2.0, 1.7, 1.5],
                   help="maneuver lengths [s] (default 4.0,3.5,3.0,2.5,2.0,1.7,1.5)")
    m.add_argument("--versions", type=int, default=10,
                   help="multisine designs per combination, seeds 0..N-1 (default 10)")
    m.add_argument("--engines", type=_engines, default=list(range(1, 9)),
                   help="failed engines, e.g. 1-8 or 3,6 (default 1-8)")
    m.add_argument("--modes", default="loss", help="failure modes, comma list (default loss)")
    m.add_argument("--method", default="casadi",
                   help="casadi (with OSQP allocation) or simplex (with pinv); a comma list "
                        "runs both (default casadi)")
    m.add_argument("--starts", type=int, default=10, help="CasADi starts per design")
    m.add_argument("--out", default="out/study_maneuver", help="output directory")
    common(m)
    i = kinds.add_parser("imu", help="IMU-error Monte Carlo (Tables 2-5)",
                         description="Disperse IMU noise, bias and scale factor over the "
                                     "range of the presets; one failure, one maneuver.")
    i.add_argument("--cases", type=int, default=2000, help="number of cases (default 2000)")
    i.add_argument("--preset-range", default="ln200,mimu,hg9900",
                   help="presets whose values span the dispersion (default ln200,mimu,hg9900)")
    i.add_argument("--T", type=float, default=1.5, help="maneuver length [s] (default 1.5)")
    i.add_argument("--amp", type=float, default=0.05, help="maneuver amplitude (default 0.05)")
    i.add_argument("--engine", type=int, default=3, help="failed engine (default 3)")
    i.add_argument("--mode", choices=("loss", "stuck", "partial"), default="loss")
    i.add_argument("--seed", type=int, default=0, help="seed of the dispersion (default 0)")
    i.add_argument("--method", choices=("casadi", "simplex", "schroeder"), default="casadi",
                   help="multisine design (default casadi)")
    i.add_argument("--backend", default="osqp", help="allocation backend (default osqp)")
    i.add_argument("--out", default="out/study_imu", help="output directory")
    common(i)


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m sim", description=(
        "6-DoF Mars powered-descent simulation with engine failures and adaptive control "
        "allocation."))
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="fly one scenario to touchdown",
                       description="Fly one scenario (default: the built-in nominal one) and "
                                   "write summary.json, history.parquet and trajectory.png.")
    r.add_argument("config", nargs="?", default=None, help="scenario TOML (default: built-in)")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a config value (repeatable), e.g. allocation.backend=osqp")
    r.add_argument("--out", default="out/run", help="output directory (default: out/run)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.set_defaults(func=_cmd_run)
    c = sub.add_parser("compare", help="fly failure cases with each adaptation method",
                       description="Fly engine-failure cases with no adaptation, the paper's "
                                   "method (pinv + simplex multisine), ours (OSQP + CasADi) "
                                   "and the two crossings; write tables and plots.")
    c.add_argument("--failures", choices=("paper", "all"), default="paper",
                   help="paper: engine 3 loss, 6 stuck, 8 at 50 %%; all: 8 engines x 3 modes")
    c.add_argument("--methods", default=None,
                   help="comma list of none,paper,ours,qp+simplex,pinv+casadi (default all)")
    c.add_argument("--out", default="out/compare", help="output directory")
    c.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a config value in every case, e.g. imu.preset=ln200")
    c.add_argument("--no-plots", action="store_true")
    c.add_argument("--workers", type=_positive_int, default=None,
                   help="local worker processes (default: all cores)")
    c.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster whose scheduler is at ADDRESS")
    c.add_argument("--resume", action="store_true",
                   help="keep the cases already in --out and run only the missing ones")
    c.add_argument("--retry-errors", action="store_true",
                   help="with --resume, also re-run cases recorded with an error")
    c.set_defaults(func=_cmd_compare)
    _study_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    # Plots are files: the CLI (not the library) picks the non-interactive backend, before
    # anything imports matplotlib; spawned study workers inherit it.
    os.environ.setdefault("MPLBACKEND", "Agg")
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except StudyInterrupted as exc:
        print(str(exc), file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ConfigError, UnknownBackendError, StudyError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
