"""Command line: ``python -m sim run|compare|study ...`` (see ``--help``)."""

from __future__ import annotations

import argparse
import sys

from gnc.allocation import UnknownBackendError
from gnc.config import ConfigError


def _cmd_run(args) -> int:
    from sim.config import load_scenario
    from sim.outputs import summary_table, write_run
    from sim.run import Simulation

    scn = load_scenario(args.config, args.set or [])
    result = Simulation(scn).run()
    paths = write_run(result, args.out, plots=not args.no_plots)
    print(f"scenario: {args.config or 'built-in nominal'}  (allocation: "
          f"{scn.allocation.backend})")
    print(summary_table(result.summary))
    for name, p in paths.items():
        print(f"  {name:<16s} -> {p}")
    return 0


def _cmd_compare(args) -> int:
    from sim.compare import compare

    methods = tuple(args.methods.split(",")) if args.methods else (
        "none", "paper", "ours", "qp+simplex", "pinv+casadi")
    df = compare(args.failures, methods, args.out, plots=not args.no_plots)
    cols = ["engine", "mode", "method", "landed", "touchdown_vertical_speed_mps",
            "touchdown_horizontal_speed_mps", "touchdown_pitch_deg", "fit_error"]
    print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    for m in methods:
        sub = df[df.method == m]
        print(f"  {m:<12s} landed {int(sub.landed.sum())}/{len(sub)}")
    print(f"  tables and plots -> {args.out}/ (results.csv, results.parquet, results.md)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim", description=(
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
    c.add_argument("--no-plots", action="store_true")
    c.set_defaults(func=_cmd_compare)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, UnknownBackendError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
