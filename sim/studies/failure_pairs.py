"""Two engines lost in one flight: every pair, and whether the engines left can hover.

``python -m sim study failure-pairs [--first-s 15] [--second-s 53] [--methods ours,paper]``:
for every pair of engines (i < j), engine i is lost at ``--first-s`` and engine j at
``--second-s``; each failure is detected (or announced), flown with its own maneuver and
re-identified from the model the flight software has then. Beside each pair, whether the
engines left (six of the paper's eight; the columns keep the name ``six_*`` on any layout)
can hover at all: whether some set of them holds the weight at the nominal touchdown with
zero pitch and yaw moment and can still add the steering margin
(:func:`gnc.feasibility.steering_margin_nm`) both ways about both axes there (linear
programs per set), so that a pair no method could land is told apart from a miss; and the
balanced range with all of them lit, which bounds what the gravity turn can ask of them.
A set that balances but cannot steer (two engines on a line: no moment about it) does not
count: on the six-engine layout two adjacent engines lost leave only such a set.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from sim.config import load_scenario
from sim.studies import ExecutionOptions, StudyResult
from sim.studies.compare import METHODS, _method_overrides, _row
from sim.studies.failure_time import OWNED_KEYS
from sim.studies.runner import StudyError, no_text, refuse_owned_overrides, study_engines

SECOND_MODES = ("loss", "stuck", "stuck-noshut")


@dataclass(frozen=True)
class FailurePairsStudy:
    """Every pair of engine losses in one flight (a :class:`sim.studies.Study`).

    Attributes
    ----------
    first_s, second_s : float
        Onset of the first and second loss [s].
    methods : tuple of str
        Keys of :data:`sim.studies.compare.METHODS`.
    engines : tuple of int
        Engines the pairs are drawn from.
    config, overrides
        Scenario TOML and ``--set`` values every case starts from.
    second_mode : str
        How the second engine fails: ``loss`` (every unordered pair, beside the hover
        table), or ``stuck`` / ``stuck-noshut`` (every ordered pair: which engine is out
        when the other sticks matters; beside each, whether a landing exists,
        ``infeasible_reason``).
    """

    name: ClassVar[str] = "failure-pairs"
    first_s: float = 15.0
    second_s: float = 53.0
    methods: tuple = ("ours", "paper")
    engines: tuple = ()  # () = every engine of the scenario's vehicle
    config: str | None = None
    overrides: tuple = ()
    second_mode: str = "loss"

    def params(self) -> dict:
        out = dict(first_s=self.first_s, second_s=self.second_s, methods=list(self.methods),
                   engines=list(self.engines), overrides=list(self.overrides))
        if self.second_mode != "loss":  # the manifests of loss pairs stay as they were
            out["second_mode"] = self.second_mode
        return out

    def cases(self, options: ExecutionOptions) -> list[dict]:
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise StudyError(f"--methods {','.join(bad)}: each must be one of "
                             f"{', '.join(METHODS)}")
        if not 0.0 <= self.first_s < self.second_s <= 1e4:
            raise StudyError(f"--first-s {self.first_s:g}, --second-s {self.second_s:g}: "
                             "need 0 <= first < second <= 10000 s")
        engines = study_engines(self.engines, self.config, self.overrides)
        if len(engines) < 2:
            raise StudyError("--engines: needs at least two engines to pair")
        if self.second_mode not in SECOND_MODES:
            raise StudyError(f"--second-mode {self.second_mode}: must be one of "
                             f"{', '.join(SECOND_MODES)}")
        refuse_owned_overrides(self.overrides, OWNED_KEYS, "failure-pairs")
        loss = self.second_mode == "loss"
        pairs = itertools.combinations(engines, 2) if loss else \
            itertools.permutations(engines, 2)
        tag = "" if loss else f"-{self.second_mode}"
        out = []
        for i, j in pairs:
            for meth in self.methods:
                out.append(dict(
                    case_id=f"e{i}-e{j}{tag}-{meth}",
                    overrides=[*_method_overrides(i, "loss", meth),
                               f"failure.time_s={self.first_s!r}", *self.overrides],
                    meta=dict(first=i, second=j, method=meth)))
        load_scenario(self.config, out[0]["overrides"])
        return out

    def run_case(self, case: dict, config: str | None) -> dict:
        from gnc.config import FailureConfig
        from sim.run import Simulation, point_mass_share_of

        m = case["meta"]
        scn = load_scenario(config, case["overrides"])
        mode = "stuck" if self.second_mode.startswith("stuck") else "loss"
        scn = replace(scn, failures=(FailureConfig(
            engine=m["second"], mode=mode, time_s=self.second_s,
            can_shut_down=self.second_mode != "stuck-noshut"),))
        s = Simulation(scn, history=False).run().summary
        row = _row(m["first"], "loss", m["method"], s)
        row.update(case_id=case["case_id"], first=m["first"], second=m["second"],
                   second_mode=self.second_mode,
                   detections=len(s.get("detection_times_s") or []),
                   maneuvers=s.get("maneuvers"),
                   locked_out=",".join(str(k) for k in s.get("locked_out_engines", [])))
        # For every pair, landed or not: how near the edge of what the thrust left can do
        # each one is (sim.landing_bound).
        share = s.get("point_mass_thrust_share", math.nan)  # worked out for a miss
        row["point_mass_thrust_share"] = share if math.isfinite(share) else \
            point_mass_share_of(scn, s)
        return row

    def _n_left(self) -> int:
        """Engines left after a pair is lost."""
        return load_scenario(self.config, list(self.overrides)).vehicle.n_engines - 2

    def hover_table(self) -> pd.DataFrame:
        """Per pair: the engines left's balanced thrust range with all of them lit, and
        whether some set of them (the vertical descent may shut some) balances the
        touchdown weight inside its throttle range and can steer there (see the module
        docstring)."""
        from gnc.feasibility import balanced_range, steering_margin_nm, steering_thrust_range
        from gnc.vehicle import engine_geometry
        from sim.run import Simulation, planet_model

        scn = load_scenario(self.config, list(self.overrides))
        geom = engine_geometry(scn.vehicle)
        q = geom.arms * geom.max_thrust_n
        nominal = Simulation(scn, history=False).run().summary
        mass = scn.vehicle.mass_kg - float(nominal["fuel_used_kg"])
        weight = mass * planet_model(scn).surface_gravity_mps2
        margin = steering_margin_nm(geom)
        rows = []
        for i, j in itertools.combinations(study_engines(self.engines, self.config,
                                                         self.overrides), 2):
            six = [k for k in range(geom.n) if k not in (i - 1, j - 1)]
            lo, hi = balanced_range(q, six, geom.throttle_min, geom.throttle_max)
            sets = []
            for r in range(2, len(six) + 1):
                for sub in itertools.combinations(six, r):
                    # The thrusts at which it steers hold zero moment too (convexity).
                    a, b = steering_thrust_range(q, sub, geom.throttle_min, geom.throttle_max,
                                                 margin)
                    if np.isfinite(a) and a <= weight <= b:
                        sets.append(sub)
            rows.append(dict(first=i, second=j, six_min_thrust_n=lo, six_max_thrust_n=hi,
                             touchdown_weight_n=weight, hover_sets=len(sets),
                             six_can_hover=bool(sets)))
        return pd.DataFrame(rows)

    def summarise(self, df: pd.DataFrame, out: Path) -> StudyResult:
        df = df.copy()
        df["landed"] = df["landed"].fillna(False).astype(bool)
        if self.second_mode != "loss":
            return self._summarise_ordered(df, out)
        hover = self.hover_table()
        df = df.merge(hover, on=["first", "second"], how="left")
        # Hovering at the touchdown weight is not enough: a loss late in the turn can
        # leave too little thrust to stop the fall from where it happens (sim.run._no_stop).
        df["landing_exists"] = no_text(df, "infeasible_reason")
        paths = {"results": out / "results.parquet", "summary": out / "summary.md"}
        df.to_parquet(paths["results"], index=False)
        n_left = self._n_left()
        left = {4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight"}.get(n_left,
                                                                              str(n_left))
        lines = [f"Engine-loss pairs: {len(hover)} pairs, first lost at {self.first_s:g} s, "
                 f"second at {self.second_s:g} s; the {left} engines left can hover "
                 f"(and steer) with {int(hover.six_can_hover.sum())} / {len(hover)} "
                 "(touchdown weight "
                 f"{hover.touchdown_weight_n.iloc[0] / 1e3:.1f} kN)", ""]
        for meth, g in df.groupby("method", sort=False):
            can = g.six_can_hover
            ok = can & g.landing_exists
            lines.append(f"  {meth:<8s} landed {int(g.landed.sum())}/{len(g)}; of the pairs "
                         f"the {left} can hover with {int((g.landed & can).sum())}/"
                         f"{int(can.sum())}; of those with a landing from the second loss "
                         f"(infeasible_reason empty) {int((g.landed & ok).sum())}/"
                         f"{int(ok.sum())}")
            lines += _share_line(g, ok)
        cols = ["first", "second", "six_min_thrust_n", "six_max_thrust_n", "hover_sets",
                "six_can_hover"]
        wide = hover[cols].merge(df[["first", "second", "landing_exists"]].drop_duplicates(
            ["first", "second"]), on=["first", "second"], how="left")
        for meth, g in df.groupby("method", sort=False):
            shares = ["point_mass_thrust_share"] if "point_mass_thrust_share" in g else []
            wide = wide.merge(g[["first", "second", "landed", "touchdown_vertical_speed_mps",
                                 "touchdown_horizontal_speed_mps", "touchdown_pitch_deg",
                                 *shares]]
                              .rename(columns=lambda c, m=meth: c if c in ("first", "second")
                                      else f"{m}_{c}"), on=["first", "second"], how="left")
        wide["six_min_thrust_n"] = wide["six_min_thrust_n"] / 1e3
        wide["six_max_thrust_n"] = wide["six_max_thrust_n"] / 1e3
        wide = wide.rename(columns={"six_min_thrust_n": "six_min_thrust_kN",
                                    "six_max_thrust_n": "six_max_thrust_kN"})
        lines += ["", wide.to_markdown(index=False, floatfmt=".3g"), ""]
        text = "\n".join(lines)
        paths["summary"].write_text(text)
        return StudyResult(df, paths, text)

    def _summarise_ordered(self, df: pd.DataFrame, out: Path) -> StudyResult:
        """The summary of ordered pairs whose second engine sticks: landed, and landed of
        the pairs a landing exists for (``infeasible_reason`` empty)."""
        paths = {"results": out / "results.parquet", "summary": out / "summary.md"}
        df["landing_exists"] = no_text(df, "infeasible_reason")
        # A stuck engine commanded at full when it stuck shows nothing until the command
        # drops (near the gate): the landing can be gone by the time it is known.
        df["landing_exists_when_known"] = df.landing_exists & no_text(
            df, "infeasible_when_known_reason")
        df.to_parquet(paths["results"], index=False)
        n_pairs = len(df[["first", "second"]].drop_duplicates())
        lines = [f"Engine pairs: {n_pairs} ordered pairs, first lost at {self.first_s:g} s, "
                 f"second {self.second_mode} at {self.second_s:g} s", ""]
        for meth, g in df.groupby("method", sort=False):
            ok, known = g.landing_exists, g.landing_exists_when_known
            lines.append(f"  {meth:<8s} landed {int(g.landed.sum())}/{len(g)}; "
                         f"{int((~ok).sum())} with no landing (infeasible_reason): landed "
                         f"{int((g.landed & ok).sum())}/{int(ok.sum())} of the rest; "
                         f"{int((ok & ~known).sum())} of those with none left when the "
                         "flight software knew (infeasible_when_known_reason): landed "
                         f"{int((g.landed & known).sum())}/{int(known.sum())} of the rest")
        keys = ["first", "second"]
        wide = df[keys + ["landing_exists", "landing_exists_when_known"]].drop_duplicates(keys)
        for meth, g in df.groupby("method", sort=False):
            wide = wide.merge(g[keys + ["landed", "touchdown_vertical_speed_mps",
                                        "touchdown_horizontal_speed_mps",
                                        "touchdown_pitch_deg"]]
                              .rename(columns=lambda c, m=meth: c if c in keys
                                      else f"{m}_{c}"), on=keys, how="left")
        lines += ["", wide.to_markdown(index=False, floatfmt=".3g"), ""]
        text = "\n".join(lines)
        paths["summary"].write_text(text)
        return StudyResult(df, paths, text)

    def plot(self, df: pd.DataFrame, out: Path) -> dict:
        from sim.plots import plot_failure_pairs, save_figure

        return {"plot": save_figure(plot_failure_pairs(df), out / "landed_pairs.png")}

    @staticmethod
    def add_arguments(p) -> None:
        """The study's own CLI flags (``python -m sim study failure-pairs``)."""
        p.add_argument("--first-s", type=float, default=15.0,
                       help="onset of the first loss [s] (default 15)")
        p.add_argument("--second-s", type=float, default=53.0,
                       help="onset of the second loss [s] (default 53, in the vertical descent)")
        p.add_argument("--methods", default="ours,paper")
        from sim.cli_types import engines

        p.add_argument("--engines", type=engines, default=None,
                       help="engines to fail, e.g. 1-8 or 1,4,5 (default: every engine of "
                            "the vehicle)")
        p.add_argument("--second-mode", choices=SECOND_MODES, default="loss",
                       help="how the second engine fails: loss (every pair, beside whether "
                            "the engines left can hover), stuck or stuck-noshut (every "
                            "ordered pair, beside whether a landing exists) (default loss)")
        p.add_argument("--out", default="out/study_failure_pairs", help="output directory")

    @classmethod
    def from_args(cls, a) -> FailurePairsStudy:
        from sim.cli_types import words

        return cls(a.first_s, a.second_s, tuple(words(a.methods)),
                   tuple(a.engines or ()),
                   a.config, tuple(a.set or ()), a.second_mode)


def _share_line(g: pd.DataFrame, exists: pd.Series) -> list[str]:
    """The point-mass bound's summary line of one method's pairs: the most of the thrust
    left a landed pair needed, the least a missed one with a landing did."""
    if "point_mass_thrust_share" not in g:
        return []
    share = pd.to_numeric(g["point_mass_thrust_share"], errors="coerce")
    landed, missed = share[g.landed], share[~g.landed & exists]
    text = "           a point mass that turns at once needs of the thrust left: "
    text += (f"at most {100.0 * landed.max():.0f} % on the pairs landed"
             if landed.notna().any() else "(no pair landed)")
    text += (f", {100.0 * missed.min():.0f}-{100.0 * missed.max():.0f} % on those missed "
             "with a landing" if missed.notna().any() else ", no pair with a landing missed")
    return [text]
