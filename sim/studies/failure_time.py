"""Failures at any time: every engine in every mode, every few seconds of the descent.

``python -m sim study failure-time [--step-s 2.5] [--methods ours,paper]``: each engine
(loss, stuck, 50 %) fails at 2.5 s, 5 s, ... up to ``--before-touchdown-s`` before the
nominal touchdown, flown with each method; the table gives the landed share per method,
phase and mode, and the plot the outcome against the failure time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from sim.config import load_scenario
from sim.studies import ExecutionOptions, StudyResult
from sim.studies.compare import METHODS, compare_case
from sim.studies.runner import StudyError, no_text, refuse_owned_overrides, study_engines

OWNED_KEYS = ("failure.", "allocation.backend", "adaptation.enabled", "adaptation.method",
              "detection.method")
# A study mode beyond the failure modes: stuck at full thrust and unable to shut down.
MODES = {"loss": ("loss", []), "stuck": ("stuck", []), "partial": ("partial", []),
         "stuck-noshut": ("stuck", ["failure.can_shut_down=false"])}


@dataclass(frozen=True)
class FailureTimeStudy:
    """The failure-time sweep (a :class:`sim.studies.Study`).

    Attributes
    ----------
    step_s : float
        Spacing of the failure times [s] (the first at ``step_s``).
    before_touchdown_s : float
        The last failure this long before the nominal touchdown [s].
    modes : tuple of str
    methods : tuple of str
        Keys of :data:`sim.studies.compare.METHODS`.
    engines : tuple of int
    config, overrides
        Scenario TOML and ``--set`` values every case starts from.
    """

    name: ClassVar[str] = "failure-time"
    step_s: float = 2.5
    before_touchdown_s: float = 1.0
    modes: tuple = ("loss", "stuck", "partial")
    methods: tuple = ("ours", "paper")
    engines: tuple = ()  # () = every engine of the scenario's vehicle
    config: str | None = None
    overrides: tuple = ()
    times_s: tuple = ()
    efficiencies: tuple = (0.5,)

    def params(self) -> dict:
        return dict(step_s=self.step_s, before_touchdown_s=self.before_touchdown_s,
                    modes=list(self.modes), methods=list(self.methods),
                    engines=list(self.engines), overrides=list(self.overrides),
                    times_s=list(self.times_s), efficiencies=list(self.efficiencies))

    def times(self) -> list[float]:
        """Failure times [s]: ``times_s`` if given, else from ``step_s`` to
        ``before_touchdown_s`` before the nominal touchdown (flown once to find it)."""
        from sim.run import Simulation

        if self.times_s:
            return [float(t) for t in self.times_s]

        nominal = Simulation(load_scenario(self.config, list(self.overrides)),
                             history=False).run().summary
        end = float(nominal["flight_time_s"]) - self.before_touchdown_s
        times = [float(t) for t in np.arange(self.step_s, end + 1e-9, self.step_s)]
        if not times:
            raise StudyError(f"--step-s {self.step_s:g} with --before-touchdown-s "
                             f"{self.before_touchdown_s:g}: no failure time before the "
                             f"nominal touchdown at {float(nominal['flight_time_s']):.1f} s")
        return times

    def cases(self, options: ExecutionOptions) -> list[dict]:
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise StudyError(f"--methods {','.join(bad)}: each must be one of "
                             f"{', '.join(METHODS)}")
        if not 0.1 <= self.step_s <= 60.0:
            raise StudyError(f"--step-s {self.step_s:g}: must be in [0.1, 60] s")
        if not 0.0 <= self.before_touchdown_s <= 60.0:
            # Negative, the grid ran past touchdown: flights the failure never reached,
            # counted as landed.
            raise StudyError(f"--before-touchdown-s {self.before_touchdown_s:g}: must be "
                             "in [0, 60] s")
        bad_t = [t for t in self.times_s if not 0.0 <= t <= 1e4]
        if bad_t:
            raise StudyError(f"--times-s {bad_t[0]:g}: each must be in [0, 10000] s")
        bad_e = [e for e in self.efficiencies if not 0.0 <= e < 1.0]
        if bad_e:
            raise StudyError(f"--efficiencies {bad_e[0]:g}: each must be in [0, 1)")
        bad_m = [m for m in self.modes if m not in MODES]
        if bad_m:
            raise StudyError(f"--modes {bad_m[0]}: each must be one of {', '.join(MODES)}")
        refuse_owned_overrides(self.overrides, OWNED_KEYS, "failure-time")
        from sim.studies.compare import _method_overrides

        engines = study_engines(self.engines, self.config, self.overrides)
        out = []
        for t in self.times():
            for e in engines:
                for mode in self.modes:
                    effs = self.efficiencies if mode == "partial" else (None,)
                    for eff in effs:
                        tag = "" if eff is None or len(effs) == 1 else f"-eff{eff:g}"
                        extra = [] if eff is None else [f"failure.efficiency={eff!r}"]
                        fmode, more = MODES[mode]
                        for meth in self.methods:
                            out.append(dict(
                                case_id=f"t{t:g}-e{e}-{mode}{tag}-{meth}",
                                overrides=[*_method_overrides(e, fmode, meth), *more,
                                           f"failure.time_s={t!r}", *extra, *self.overrides],
                                meta=dict(engine=e, mode=mode, method=meth, failure_time_s=t,
                                          efficiency=np.nan if eff is None else eff)))
        load_scenario(self.config, out[0]["overrides"])
        return out

    def run_case(self, case: dict, config: str | None) -> dict:
        row = compare_case(case, config)
        row["failure_time_s"] = case["meta"]["failure_time_s"]
        row["efficiency"] = case["meta"].get("efficiency", np.nan)
        return row

    def summarise(self, df: pd.DataFrame, out: Path) -> StudyResult:
        df = df.copy()
        df["landed"] = df["landed"].fillna(False).astype(bool)
        gate = float(load_scenario(self.config, list(self.overrides)).guidance.gate_altitude_m)
        # A failure time at or after touchdown never flew: its own phase, not the descent's.
        after = df["flight_time_s"].astype(float) <= df.failure_time_s if \
            "flight_time_s" in df else pd.Series(False, index=df.index)
        df["phase"] = np.select(
            [after, df.vd_start_time_s.astype(float) <= df.failure_time_s],
            ["after touchdown", "vertical descent"], "gravity turn")
        keys = ["method", "phase", "mode"]
        if len(self.efficiencies) > 1 and "partial" in self.modes:
            df["efficiency"] = df["efficiency"].astype(float)
            keys.append("efficiency")
        table = (df.groupby(keys, dropna=False).landed.agg(["sum", "count"])
                 .rename(columns={"sum": "landed", "count": "cases"}).reset_index())
        table["landed_share"] = table.landed / table.cases
        overall = df.groupby("method").landed.agg(["sum", "count"]).reset_index()
        paths = {"results": out / "results.parquet", "summary": out / "summary.md"}
        df.to_parquet(paths["results"], index=False)
        when = (f"failures at {', '.join(f'{t:g}' for t in self.times_s)} s"
                if self.times_s else f"failures every {self.step_s:g} s to "
                f"{self.before_touchdown_s:g} s before touchdown")
        lines = [f"Failure-time sweep: {len(df)} runs; {when}; partial efficiencies "
                 f"{', '.join(f'{e:g}' for e in self.efficiencies)}; gate {gate:g} m", ""]
        feasible = no_text(df, "infeasible_reason")
        known = feasible & no_text(df, "infeasible_when_known_reason")
        for _, r in overall.iterrows():
            m = df.method == r["method"]
            n_inf = int((m & ~feasible).sum())
            extra = "" if not n_inf else (
                f"; {n_inf} with no landing (infeasible_reason): landed "
                f"{int((m & feasible & df.landed).sum())}/{int((m & feasible).sum())} of the "
                "rest")
            n_late = int((m & feasible & ~known).sum())
            if n_late:
                extra += (f"; {n_late} of those with none left when the flight software "
                          f"knew (infeasible_when_known_reason): landed "
                          f"{int((m & known & df.landed).sum())}/{int((m & known).sum())} "
                          "of the rest")
            n_after = int((m & after).sum())
            if n_after:
                extra += (f"; {n_after} with the failure at or after touchdown (never flown, "
                          "phase 'after touchdown')")
            lines.append(f"  {r['method']:<8s} landed {int(r['sum'])}/{int(r['count'])} "
                         f"({r['sum'] / r['count']:.1%}){extra}")
        missed = df[~df.landed]
        lines += ["", table.to_markdown(index=False, floatfmt=".3g"), ""]
        if len(missed):
            # The point-mass bound's share: how near the edge of the thrust left each miss
            # was (sim.landing_bound; rows flown before it have none).
            cols = ["method", "engine", "mode", "efficiency", "failure_time_s",
                    "touchdown_vertical_speed_mps", "touchdown_horizontal_speed_mps",
                    "touchdown_pitch_deg", "point_mass_thrust_share"]
            lines += ["Not landed:", "", missed[[c for c in cols if c in missed]].to_markdown(
                index=False, floatfmt=".3g"), ""]
        text = "\n".join(lines)
        paths["summary"].write_text(text)
        return StudyResult(df, paths, text)

    def plot(self, df: pd.DataFrame, out: Path) -> dict:
        from sim.plots import plot_failure_time, save_figure

        return {"plot": save_figure(plot_failure_time(df), out / "landed_vs_time.png")}

    @staticmethod
    def add_arguments(p) -> None:
        """The study's own CLI flags (``python -m sim study failure-time``)."""
        p.add_argument("--step-s", type=float, default=2.5,
                       help="spacing of the failure times [s] (default 2.5)")
        p.add_argument("--before-touchdown-s", type=float, default=1.0,
                       help="last failure this long before touchdown [s] (default 1)")
        p.add_argument("--modes", default="loss,stuck,partial",
                       help="comma list of loss, stuck, partial, stuck-noshut (stuck and "
                            "unable to shut down) (default loss,stuck,partial)")
        p.add_argument("--methods", default="ours,paper")
        from sim.cli_types import engines, floats

        p.add_argument("--engines", type=engines, default=None,
                       help="engines to fail, e.g. 1-8 or 1,4,5 (default: every engine of "
                            "the vehicle)")
        p.add_argument("--times-s", type=floats, default="",
                       help="comma list of failure times [s] instead of the --step-s grid")
        p.add_argument("--efficiencies", type=floats, default="0.5",
                       help="comma list of remaining efficiencies of the partial mode "
                            "(default 0.5)")
        p.add_argument("--out", default="out/study_failure_time", help="output directory")

    @classmethod
    def from_args(cls, a) -> FailureTimeStudy:
        from sim.cli_types import words

        return cls(a.step_s, a.before_touchdown_s, tuple(words(a.modes)),
                   tuple(words(a.methods)),
                   tuple(a.engines or ()), a.config,
                   tuple(a.set or ()), tuple(a.times_s), tuple(a.efficiencies))
