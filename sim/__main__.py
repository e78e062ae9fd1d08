"""Command line: ``python -m sim run|compare|study ...`` (see ``--help``)."""

from __future__ import annotations

import argparse
import os
import sys

from gnc.allocation import UnknownBackendError
from gnc.cli import OneLineParser
from gnc.config import ConfigError
from sim.cli_types import positive_int
from sim.outputs import OutputError
from sim.studies.runner import StudyError, StudyInterrupted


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


def _run_study(study, args) -> int:
    from sim.studies import ExecutionOptions, run

    res = run(study, ExecutionOptions.from_args(args))
    print(res.text)
    df = res.table
    errored = df[df.error != ""] if "error" in df else df.iloc[:0]
    print(f"{len(df)} cases, {int(df.landed.sum())} landed, {len(errored)} crashed "
          "(errors in the 'error' column)")
    for name, p in res.paths.items():
        print(f"  {name:<24s} -> {p}")
    if study.name == "compare" and len(errored):
        first = errored.iloc[0]
        where = " ".join(str(first.get(k, "")) for k in ("engine", "mode", "method"))
        print(f"error: {len(errored)} of {len(df)} cases crashed (first: {where}: "
              f"{first.error}); see the 'error' column of {res.paths['results_csv']}",
              file=sys.stderr)
        return 1
    return 0


def _cmd_compare(args) -> int:
    from sim.studies.compare import CompareStudy

    return _run_study(CompareStudy.from_args(args), args)


def _cmd_study(args) -> int:
    from sim.studies import registry

    return _run_study(registry()[args.study].from_args(args), args)


def _execution_flags(p, with_config: bool = True) -> None:
    """The flags every study shares (:class:`sim.studies.ExecutionOptions`)."""
    if with_config:
        p.add_argument("--config", default=None, help="scenario TOML every case starts from")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a config value in every case (repeatable), e.g. "
                        "imu.preset=ln200")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local worker processes (default: all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster whose scheduler is at ADDRESS")
    p.add_argument("--resume", action="store_true",
                   help="keep the cases already in --out and run only the missing ones")
    p.add_argument("--retry-errors", action="store_true",
                   help="with --resume, also re-run cases recorded with an error")
    p.add_argument("--no-plots", action="store_true")


def _study_parser(sub) -> None:
    from sim.studies import registry

    st = sub.add_parser("study", help="run a study: maneuver design space or IMU Monte Carlo",
                        description="Studies of the paper's Sec. V and beyond, locally or on "
                                    "Dask.")
    kinds = st.add_subparsers(dest="study", required=True)
    helps = {"maneuver": "maneuver design space (Table 1, Figures 4-5)",
             "imu": "IMU-error Monte Carlo (Tables 2-5)",
             "detection": "failure detector: false alarms vs delay per IMU preset (ROC)",
             "failure-time": "every engine and mode failing every few seconds of the descent",
             "failure-pairs": "every pair of engines lost in one flight, beside whether six "
                              "can hover",
             "compare": "failure cases x methods (also: python -m sim compare)"}
    for name, cls in registry().items():
        p = kinds.add_parser(name, help=helps.get(name, ""),
                             description=(cls.__doc__ or "").split("\n\n")[0])
        cls.add_arguments(p)
        _execution_flags(p)
        p.set_defaults(func=_cmd_study)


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
    from sim.studies.compare import CompareStudy

    c = sub.add_parser("compare", help="fly failure cases with each adaptation method",
                       description="Fly engine-failure cases with no adaptation, the paper's "
                                   "method (pinv + simplex multisine), ours (OSQP + CasADi) "
                                   "and the two crossings, on the study runner; write tables "
                                   "and plots.")
    CompareStudy.add_arguments(c)
    _execution_flags(c)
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
