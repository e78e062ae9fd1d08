"""Fly failure cases with no adaptation, the paper's method, ours, and the crossings.

``python -m sim compare [--failures all|paper] [--methods ...] [--out DIR] [--workers N]``
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from sim.config import load_scenario
from sim.run import Simulation
from sim.studies import ExecutionOptions, StudyResult
from sim.studies.runner import StudyError, refuse_owned_overrides

# method -> (allocation backend, adaptation enabled, multisine method, detection, engine
# model, regressors matched to the rate stencil). The paper's method keeps the paper's
# assumptions: the oracle (the failure announced at its onset), thrust = command (engine
# model lag 0) and the paper's regressors, so that the table shows what it does on real
# engines; ours detects the failure on board, identifies the lag and sees the throttles
# through the stencil the angular acceleration is measured with ("ours+oracle" is ours told
# by the oracle, to show what detection costs); the crossings keep the paper's assumptions,
# so that they isolate allocation and maneuver. The methods with the paper's regressors
# also fly the paper's one window: no repeat for an imprecise estimate, and an implausible
# one repeated over one period (as before ours flew longer ones); and the paper's guidance,
# on the model alone: no ceiling or thrust trim and no descent floor (with the thrust trim a
# vehicle that never adapts carries engine 8 at 50 % to the ground, which is not the
# paper's finding).
METHODS = {
    "none": ("pinv", False, "simplex", "oracle", "0.0", False),
    "paper": ("pinv", True, "simplex", "oracle", "0.0", False),
    "ours": ("osqp", True, "casadi", "residual", '"estimate"', True),
    "ours+oracle": ("osqp", True, "casadi", "oracle", '"estimate"', True),
    "qp+simplex": ("osqp", True, "simplex", "oracle", "0.0", False),
    "pinv+casadi": ("pinv", True, "casadi", "oracle", "0.0", False),
}
# What the methods with the paper's regressors fly besides (see METHODS).
PAPER_ASSUMPTIONS = ("adaptation.repeat_std_err=0", "adaptation.repeat_periods=1",
                     "guidance.gt_ceiling_trim_time_s=0", "guidance.gt_thrust_trim_time_s=0",
                     "guidance.vd_floor_ratio=0", "guidance.gt_throttle_short_max=0",
                     "guidance.gt_short_plan=false", "guidance.gt_turn_set=false",
                     "guidance.vd_high_decel_mps2=0", "guidance.vd_set_at_gate=false")
PAPER_CASES = [(3, "loss"), (6, "stuck"), (8, "partial")]
COLUMNS = ["engine", "mode", "method", "landed", "touchdown_speed_mps",
           "touchdown_vertical_speed_mps", "touchdown_horizontal_speed_mps",
           "touchdown_pitch_deg", "touchdown_fpa_deg", "vd_start_time_s", "vd_start_altitude_m",
           "vd_start_speed_mps", "vd_start_pitch_deg", "vd_start_fpa_deg", "fit_error",
           "identified_engine", "detection_time_s", "detection_delay_s", "detected_engine",
           "detected_mode", "false_alarm", "detections", "repeated_maneuvers", "ceiling_trims",
           "bounded_refits", "gate_set_changes", "relit_engines", "restored_engines",
           "unconfirmed_lockouts",
           "vd_overspeed_braking", "braking_plans", "engine_lag_estimate_s",
           "engine_delay_estimate_s",
           "closed_loop_lag_windows", "flight_time_s", "fuel_used_kg", "throttle_clip_fraction",
           "allocator_fallbacks", "point_mass_thrust_share", "infeasible_reason",
           "infeasible_when_known_reason",
           "imu_seed", "theta_hat", "theta_std_err", "theta_true", "error"]


def cases(which: str, n_engines: int = 8) -> list[tuple[int, str]]:
    """The failure cases: the paper's three, or every engine in every mode."""
    if which == "paper":
        return list(PAPER_CASES)
    return [(e, m) for m in ("loss", "stuck", "partial") for e in range(1, n_engines + 1)]


OWNED_KEYS = ("failure.engine", "failure.mode", "allocation.backend", "adaptation.enabled",
              "detection.method", "adaptation.engine_model_lag_s", "adaptation.stencil_matched",
              "adaptation.method", "adaptation.maneuver_T_s", "adaptation.maneuver_amp")


def _method_overrides(engine: int, mode: str, method: str, maneuver_T_s=1.5,
                      maneuver_amp=0.05) -> list[str]:
    backend, enabled, ms, detection, lag_model, matched = METHODS[method]
    return [f"failure.engine={engine}", f"failure.mode={mode}",
            f"allocation.backend={backend}", f"adaptation.enabled={str(enabled).lower()}",
            f"detection.method={detection}", f"adaptation.engine_model_lag_s={lag_model}",
            f"adaptation.stencil_matched={str(matched).lower()}",
            f"adaptation.method={ms}", f"adaptation.maneuver_T_s={maneuver_T_s}",
            f"adaptation.maneuver_amp={maneuver_amp}",
            *(() if matched else PAPER_ASSUMPTIONS)]


def _row(engine, mode, method, summary) -> dict:
    row = dict(engine=engine, mode=mode, method=method, error="")
    row.update({k: summary.get(k) for k in COLUMNS if k not in row})
    # JSON text, so the table stays flat (gnc.linear_analysis --estimates reads it).
    for key in ("theta_hat", "theta_std_err", "theta_true"):
        row[key] = json.dumps(summary[key]) if key in summary else ""
    return row


def standard_error_calibration(df: pd.DataFrame) -> pd.DataFrame | None:
    """Closed-loop check of SLSFD's standard errors: per parameter, the RMS of
    ``(theta_hat - theta_true) / std_err`` over the cases that identified (1 if the reported
    errors hold; above 1 they are too small). ``None`` without identified cases."""
    rows = df[(df.get("theta_std_err", pd.Series(dtype=str)).fillna("") != "")
              & (df.error == "")]
    if not len(rows):
        return None
    est = np.array([json.loads(x) for x in rows.theta_hat])
    se = np.array([json.loads(x) for x in rows.theta_std_err])
    true = np.array([json.loads(x) for x in rows.theta_true])
    z = (est - true) / np.where(se > 0, se, np.nan)
    n = est.shape[1] - 3
    names = [f"eff {i + 1}" for i in range(n)] + ["bias Fx", "bias My", "bias Mz"]
    return pd.DataFrame({"cases": np.isfinite(z).sum(axis=0),
                         "rms_normalised_error": np.sqrt(np.nanmean(z * z, axis=0)),
                         "median_abs_normalised_error": np.nanmedian(np.abs(z), axis=0)},
                        index=names)


def fly(engine: int, mode: str, method: str, base_overrides=(), maneuver_T_s=1.5,
        maneuver_amp=0.05, config=None):
    """One case flown with one method; returns (row, history)."""
    sets = [*_method_overrides(engine, mode, method, maneuver_T_s, maneuver_amp),
            *base_overrides]
    res = Simulation(load_scenario(config, sets)).run()
    return _row(engine, mode, method, res.summary), res.history


def compare_case(case: dict, config=None) -> dict:
    """Study-runner case function: fly one (engine, mode, method), return its row, and keep
    the history as Parquet when the case asks for it (the plots read it back)."""
    m = case["meta"]
    keep = case.get("history_path")
    res = Simulation(load_scenario(config, case["overrides"]), history=bool(keep)).run()
    if keep:
        from sim.outputs import atomic_write, history_frame

        frame = history_frame(res.history)
        Path(keep).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(Path(keep), lambda p: frame.to_parquet(p, index=False))
    row = _row(m["engine"], m["mode"], m["method"], res.summary)
    return {"case_id": case["case_id"], **row, "imu_seed": m.get("imu_seed")}


def case_seeds(base_seed: int, n: int) -> list[int]:
    """IMU seeds of ``n`` failure cases: children of ``base_seed`` (``imu.seed``), so that
    the cases see independent noise (before, every case replayed the same stream: with all
    failures at 20 s, "24/24 with LN-200" was one draw)."""
    return [int(np.random.default_rng(c).integers(0, 2**31 - 1))
            for c in np.random.SeedSequence(int(base_seed)).spawn(n)]


def compare_cases(which: str, methods, overrides=(), out_dir=None, plots: bool = False,
                  n_engines: int = 8, base_seed: int = 0) -> list[dict]:
    """The compare study's cases (see :func:`sim.studies.runner.run_study`)."""
    out = []
    failures = cases(which, n_engines)
    for (e, m), seed in zip(failures, case_seeds(base_seed, len(failures)), strict=True):
        for meth in methods:
            # Each failure case flies its own IMU noise (a child of the seed); the methods
            # of one case share it, so that they are compared on the same draw.
            case = dict(case_id=f"e{e}-{m}-{meth}",
                        overrides=[*_method_overrides(e, m, meth), *overrides,
                                   f"imu.seed={seed}"],
                        meta=dict(engine=e, mode=m, method=meth, imu_seed=seed))
            if plots and out_dir is not None and meth in ("none", "ours"):
                case["history_path"] = str(Path(out_dir) / "histories" / f"e{e}-{m}-{meth}"
                                           ".parquet")
            out.append(case)
    return out


ALL_METHODS = ("none", "paper", "ours", "qp+simplex", "pinv+casadi")  # the default set


@dataclass(frozen=True)
class CompareStudy:
    """Failure cases flown with each method: no adaptation, the paper's, ours, and the
    crossings (a :class:`sim.studies.Study`; ``python -m sim compare``).

    Attributes
    ----------
    failures : {"paper", "all"}
        The paper's three cases, or every engine in every mode.
    methods : tuple of str
        Keys of :data:`METHODS`.
    config : str or None
        Scenario TOML every case starts from; ``overrides`` ``--set`` values for all
        (``imu.seed`` is the seed each case's IMU noise is a child of).
    """

    name: ClassVar[str] = "compare"
    failures: str = "paper"
    methods: tuple = ALL_METHODS
    config: str | None = None
    overrides: tuple = ()
    seeds: tuple = ()

    def params(self) -> dict:
        out = dict(failures=self.failures, methods=list(self.methods),
                   overrides=list(self.overrides))
        if self.seeds:
            out["seeds"] = list(self.seeds)
        return out

    def cases(self, options: ExecutionOptions) -> list[dict]:
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise StudyError(f"--methods {','.join(bad)}: each must be one of "
                             f"{', '.join(METHODS)}")
        refuse_owned_overrides(self.overrides, OWNED_KEYS, "compare")
        base = load_scenario(self.config, list(self.overrides))  # a bad --set fails now
        if not self.seeds:
            todo = compare_cases(self.failures, self.methods, self.overrides,
                                 options.out_dir, options.plots, base.vehicle.n_engines,
                                 base.imu.seed)
        else:
            if any(s < 0 for s in self.seeds):
                raise StudyError(f"--seeds {list(self.seeds)}: must be >= 0")
            todo = []
            for seed in self.seeds:  # the whole set of cases once per seed
                for c in compare_cases(self.failures, self.methods, self.overrides,
                                       options.out_dir, False, base.vehicle.n_engines, seed):
                    c["case_id"] += f"-s{seed}"
                    c["meta"]["seed"] = seed
                    todo.append(c)
        load_scenario(self.config, todo[0]["overrides"])
        return todo

    def run_case(self, case: dict, config: str | None) -> dict:
        row = compare_case(case, config)
        if "seed" in case["meta"]:
            row["seed"] = case["meta"]["seed"]
        return row

    def summarise(self, df: pd.DataFrame, out: Path) -> StudyResult:
        from sim.outputs import atomic_write

        df = df.reindex(columns=(["seed"] if self.seeds else []) + COLUMNS)
        # Text columns: a column the reindex made (all missing) is float; cast it first (a
        # text fill value on floats is refused by newer pandas).
        for key in ("error", "theta_hat", "theta_std_err", "theta_true"):
            df[key] = df[key].astype(object).fillna("")
        df["landed"] = df["landed"].fillna(False).astype(bool)
        paths = {"results_csv": out / "results.csv", "results": out / "results.parquet",
                 "results_md": out / "results.md"}
        atomic_write(paths["results_csv"], lambda p: df.to_csv(p, index=False))
        atomic_write(paths["results"], lambda p: df.to_parquet(p, index=False))
        md = df.drop(columns=["error", "theta_hat", "theta_std_err", "theta_true"]).to_markdown(
            index=False, floatfmt=".3g")
        atomic_write(paths["results_md"], lambda p: p.write_text(md + "\n"))
        cols = ["engine", "mode", "method", "landed", "touchdown_vertical_speed_mps",
                "touchdown_horizontal_speed_mps", "touchdown_pitch_deg", "fit_error"]
        lines = [df[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}")]
        for m in self.methods:
            sub = df[df.method == m]
            fit = pd.to_numeric(sub.fit_error, errors="coerce")
            found = int((pd.to_numeric(sub.identified_engine, errors="coerce")
                         == sub.engine).sum())
            line = f"  {m:<12s} landed {int(sub.landed.sum())}/{len(sub)}"
            if fit.notna().any():
                line += (f"; fit error mean {fit.mean():.3f} max {fit.max():.3f}; failed "
                         f"engine identified {found}/{len(sub)}")
            delay = pd.to_numeric(sub.detection_delay_s, errors="coerce")
            if METHODS[m][3] == "residual" and len(sub):
                named = int((pd.to_numeric(sub.detected_engine, errors="coerce")
                             == sub.engine).sum())
                line += (f"; detection delay median {delay.median():.3f} s max "
                         f"{delay.max():.3f} s, engine named {named}/{len(sub)}, false "
                         f"alarms {int(sub.false_alarm.fillna(False).astype(bool).sum())}")
            lines.append(line)
        if self.seeds:
            per = df.groupby(["method", "seed"]).landed.sum().unstack("seed")
            per = per.reindex(list(self.methods))
            n = len(df) // (len(self.methods) * len(self.seeds))
            spread = pd.DataFrame({"landed_mean": per.mean(axis=1), "landed_std": per.std(
                axis=1, ddof=1), "landed_min": per.min(axis=1), "landed_max": per.max(axis=1),
                "cases_per_seed": n})
            text = (f"Landed per seed ({len(self.seeds)} seeds: "
                    f"{','.join(map(str, self.seeds))}; each seed's cases draw their IMU "
                    "noise from children of it)\n\n"
                    + per.to_markdown(floatfmt=".0f") + "\n\n"
                    + spread.to_markdown(floatfmt=".3g") + "\n")
            paths["seeds_md"] = out / "seeds.md"
            atomic_write(paths["seeds_md"], lambda p: p.write_text(text))
            lines += ["", text]
        for m in self.methods:
            cal = standard_error_calibration(df[df.method == m])
            if cal is None or len(df[df.method == m]) < 20:
                continue
            text = (f"SLSFD standard errors in closed loop, {m} (RMS of (estimate - truth) "
                    "/ reported standard error; 1 if they hold, median |z| 0.67)\n\n"
                    + cal.to_markdown(floatfmt=".3g") + "\n")
            paths[f"calibration_{m}"] = out / f"calibration_{m}.md"
            atomic_write(paths[f"calibration_{m}"], lambda p, t=text: p.write_text(t))
            lines += ["", text]
        return StudyResult(df, paths, "\n".join(lines))

    def plot(self, df: pd.DataFrame, out: Path) -> dict:
        if self.seeds:
            return {}
        return _plots(self.failures, out, load_scenario(self.config, list(
            self.overrides)).vehicle.n_engines)

    @staticmethod
    def add_arguments(c) -> None:
        """The study's own CLI flags (``python -m sim compare``)."""
        c.add_argument("--failures", choices=("paper", "all"), default="paper",
                       help="paper: engine 3 loss, 6 stuck, 8 at 50 %%; all: 8 engines x 3 "
                            "modes")
        c.add_argument("--methods", default=None,
                       help="comma list of none,paper,ours,ours+oracle,qp+simplex,pinv+casadi "
                            "(default all)")
        from sim.cli_types import engines as int_range

        c.add_argument("--seeds", type=int_range, default=None, metavar="0-9",
                       help="fly every case once per IMU seed (e.g. 0-9) and tabulate the "
                            "landed counts per seed with their spread")
        c.add_argument("--out", default="out/compare", help="output directory")

    @classmethod
    def from_args(cls, a) -> CompareStudy:
        from sim.cli_types import words

        methods = tuple(words(a.methods)) if a.methods else ALL_METHODS
        seeds = tuple(a.seeds or ())
        return cls(a.failures, methods, a.config, tuple(a.set or ()), seeds)


def compare(which: str = "paper", methods=ALL_METHODS, out_dir="out/compare",
            plots: bool = True, overrides=(), workers: int | None = 1,
            progress: bool = True) -> pd.DataFrame:
    """The comparison with default execution, for scripts and tests: returns the table."""
    from sim.studies import run

    return run(CompareStudy(which, tuple(methods), None, tuple(overrides)),
               ExecutionOptions(out_dir, workers, plots=plots, progress=progress)).table


def _plots(which: str, out: Path, n_engines: int) -> dict:
    from sim.plots import plot_failure_pair, save_figure

    paths = {}
    for e, m in cases(which, n_engines):
        pair = [out / "histories" / f"e{e}-{m}-{meth}.parquet" for meth in ("none", "ours")]
        if not all(p.exists() for p in pair):
            continue
        none, ours = (history_arrays(pd.read_parquet(p)) for p in pair)
        paths[f"plot_engine{e}_{m}"] = save_figure(
            plot_failure_pair(none, ours, f"engine {e} {m}: no adaptation (left) vs ours "
                                          "(right)"), out / f"engine{e}_{m}.png", dpi=90)
    return paths


def history_arrays(frame: pd.DataFrame) -> dict:
    """A history table (``history.parquet``) back into the run's dict of arrays: the
    per-engine columns ``name_1..name_n`` become one (steps, n) array."""
    out: dict = {}
    groups: dict[str, list[tuple[int, str]]] = {}
    for col in frame.columns:
        stem, _, idx = col.rpartition("_")
        if idx.isdigit() and stem:
            groups.setdefault(stem, []).append((int(idx), col))
        else:
            out[col] = frame[col].to_numpy()
    for stem, cols in groups.items():
        out[stem] = np.column_stack([frame[c].to_numpy() for _, c in sorted(cols)])
    return out
