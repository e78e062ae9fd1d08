"""IMU-error Monte Carlo (paper Sec. V.B, Tables 2-5): one failure, one maneuver, many IMUs.

Each case draws the six IMU error magnitudes (accelerometer and gyro noise density, bias and
scale factor, 1-sigma) independently and log-uniformly between the smallest and largest
value of the chosen presets, and an IMU seed for that unit's constant errors and noise. The
draws of case i depend only on ``(seed, i)``, so any subset of a study, run anywhere,
gives the same rows.

``python -m sim study imu [--cases 2000] [--preset-range ln200,mimu,hg9900] ...``
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from gnc.config import FAILURE_MODES
from sim.config import DATASHEET_UNITS, imu_presets, load_scenario
from sim.studies import ExecutionOptions, StudyResult
from sim.studies.runner import StudyError, fly_case, refuse_owned_overrides

# Keys every case sets itself (a --set of them would relabel the cases).
OWNED_KEYS = ("imu.", "failure.engine", "failure.mode", "adaptation.maneuver_T_s",
              "adaptation.maneuver_amp", "adaptation.method", "allocation.backend",
              "navigation.filter", "navigation.draw_initial_error", "navigation.seed")
# ``--navigation`` -> the navigators flown on every case (aided: beside the unaided).
NAVIGATIONS = {"strapdown": ("strapdown",), "eskf": ("eskf", "strapdown")}

# Table columns: datasheet-unit names of the dispersed errors, in the paper's order.
ERROR_COLUMNS = [ds for ds, _ in DATASHEET_UNITS.values()]
ERROR_LABELS = {
    "accel_noise_ug_rthz": "accel noise [ug/rtHz]",
    "accel_bias_ug": "accel bias [ug]",
    "accel_scale_factor_ppm": "accel scale factor [ppm]",
    "gyro_arw_deg_rthr": "gyro noise [deg/rt-hr]",
    "gyro_bias_deg_hr": "gyro bias [deg/hr]",
    "gyro_scale_factor_ppm": "gyro scale factor [ppm]",
}
# Outcomes of Tables 2-5 (errors against the targets: 2.5 m/s, vertical attitude and path).
OUTCOMES = {
    "fit_error": "model fit error",
    "td_speed_error_mps": "TD speed error [m/s]",
    "touchdown_pitch_deg": "TD pitch off vertical [deg]",
    "td_fpa_error_deg": "TD flight-path angle error [deg]",
    "touchdown_horizontal_speed_mps": "TD horizontal speed [m/s]",
    "nav_position_error_m": "TD navigation position error [m]",
    "nav_velocity_error_mps": "TD navigation velocity error [m/s]",
}


def error_ranges(presets: list[str]) -> dict[str, tuple[float, float]]:
    """(min, max) of each error, datasheet units, over ``presets``."""
    table = imu_presets()
    unknown = [p for p in presets if p not in table]
    if unknown or not presets:
        raise StudyError(f"--preset-range {','.join(presets)}: presets must be among "
                         f"{', '.join(table)}")
    out = {}
    for si, (ds, f) in DATASHEET_UNITS.items():
        vals = [table[p][si] / f for p in presets]
        out[ds] = (min(vals), max(vals))
    return out


def draw_errors(seed: int, n_cases: int, ranges: dict[str, tuple[float, float]]):
    """Per case: the six error magnitudes (datasheet units) and an IMU seed."""
    draws = []
    for child in np.random.SeedSequence(seed).spawn(n_cases):
        rng = np.random.default_rng(child)
        u = rng.random(len(ERROR_COLUMNS))
        vals = {}
        for x, key in zip(u, ERROR_COLUMNS, strict=True):
            lo, hi = ranges[key]
            # Log-uniform spans decades evenly (LN-200 to HG9900 is 300x in gyro bias).
            vals[key] = float(np.exp(np.log(lo) + x * (np.log(hi) - np.log(lo)))
                              if lo > 0 else lo + x * (hi - lo))
        vals["imu_seed"] = int(rng.integers(0, 2**31 - 1))
        draws.append(vals)
    return draws


def imu_cases(n_cases: int, seed: int, presets: list[str], T_s: float, amp: float,
              engine: int, mode: str, method: str, backend: str, base_overrides=(),
              navigations=("strapdown",)):
    """The study's cases (see :func:`sim.studies.runner.fly_case`).

    With more than one navigator each draw is flown once per navigator (the same IMU, and
    for all of them the same initial estimate drawn from the navigation prior); with the
    strapdown navigator alone the initial state is known, as in the paper.
    """
    ranges = error_ranges(presets)
    common = [f"failure.engine={engine}", f"failure.mode={mode}",
              f"adaptation.maneuver_T_s={T_s}", f"adaptation.maneuver_amp={amp}",
              f"adaptation.method={method}", f"allocation.backend={backend}",
              "imu.preset=perfect", *base_overrides]
    cases = []
    for i, d in enumerate(draw_errors(seed, n_cases, ranges)):
        sets = [f"imu.{si}={d[ds] * f!r}" for si, (ds, f) in DATASHEET_UNITS.items()]
        sets.append(f"imu.seed={d['imu_seed']}")
        if navigations == ("strapdown",):
            cases.append(dict(case_id=f"imu-{i:05d}", overrides=common + sets,
                              meta=dict(case=i, navigation="strapdown", **d)))
            continue
        for nav in navigations:
            nav_sets = [f"navigation.filter={nav}", "navigation.draw_initial_error=true",
                        f"navigation.seed={d['imu_seed']}"]
            cases.append(dict(case_id=f"imu-{i:05d}-{nav}", overrides=common + sets + nav_sets,
                              meta=dict(case=i, navigation=nav, **d)))
    return cases


def add_errors(df: pd.DataFrame, target_speed_mps: float) -> pd.DataFrame:
    """Touchdown errors against the targets (speed, vertical flight path)."""
    df = df.copy()
    df["td_speed_error_mps"] = (df["touchdown_speed_mps"] - target_speed_mps).abs()
    df["td_fpa_error_deg"] = (df["touchdown_fpa_deg"] + 90.0).abs()
    return df


def correlation_table(df: pd.DataFrame) -> pd.DataFrame:
    """Tables 2/4: Pearson correlation of each IMU error with each outcome."""
    ok = df[df["error"] == ""]
    table = pd.DataFrame(index=list(OUTCOMES.values()),
                         columns=[ERROR_LABELS[c] for c in ERROR_COLUMNS], dtype=float)
    for out_key, out_label in OUTCOMES.items():
        for err in ERROR_COLUMNS:
            x, y = ok[err].astype(float), ok[out_key].astype(float)
            good = np.isfinite(x) & np.isfinite(y)
            table.loc[out_label, ERROR_LABELS[err]] = (
                float(np.corrcoef(x[good], y[good])[0, 1])
                if good.sum() > 2 and y[good].std() > 0 else np.nan)
    return table


def range_table(df: pd.DataFrame) -> pd.DataFrame:
    """Tables 3/5: min, mean and max of each outcome over the cases that flew; with more
    than one navigator, their columns side by side (``eskf min``, ..., ``strapdown max``)."""
    ok = df[df["error"] == ""]
    navs = list(dict.fromkeys(ok["navigation"])) if "navigation" in ok else []
    if len(navs) <= 1:
        rows = {label: [ok[k].min(), ok[k].mean(), ok[k].max()]
                for k, label in OUTCOMES.items()}
        return pd.DataFrame.from_dict(rows, orient="index", columns=["min", "mean", "max"])
    cols, rows = [], {label: [] for label in OUTCOMES.values()}
    for nav in navs:
        sub = ok[ok["navigation"] == nav]
        cols += [f"{nav} min", f"{nav} mean", f"{nav} max"]
        for k, label in OUTCOMES.items():
            rows[label] += [sub[k].min(), sub[k].mean(), sub[k].max()]
    return pd.DataFrame.from_dict(rows, orient="index", columns=cols)


@dataclass(frozen=True)
class ImuStudy:
    """The IMU Monte Carlo (a :class:`sim.studies.Study`).

    Attributes
    ----------
    n_cases : int
    presets : tuple of str
        Presets whose values span the dispersion.
    T_s, amp : float
        Maneuver length [s] and amplitude [-].
    engine : int
        Failed engine (1-based); ``mode`` its failure mode.
    seed : int
        Seed of the dispersion; case i draws from child i.
    method : str
        Multisine design; ``backend`` the allocation backend.
    config : str or None
        Scenario TOML every case starts from; ``overrides`` ``--set`` values for all.
    """

    name: ClassVar[str] = "imu"
    n_cases: int = 2000
    presets: tuple = ("ln200", "mimu", "hg9900")
    T_s: float = 1.5
    amp: float = 0.05
    engine: int = 3
    mode: str = "loss"
    seed: int = 0
    method: str = "casadi"
    backend: str = "osqp"
    config: str | None = None
    overrides: tuple = ()
    navigation: str = "strapdown"

    def params(self) -> dict:
        return dict(cases=self.n_cases, presets=list(self.presets), T_s=self.T_s, amp=self.amp,
                    engine=self.engine, mode=self.mode, seed=self.seed, method=self.method,
                    backend=self.backend, overrides=list(self.overrides),
                    navigation=self.navigation)

    def cases(self, options: ExecutionOptions) -> list[dict]:
        from sim.maneuvers import maneuver_for

        if self.n_cases < 1:
            raise StudyError(f"--cases = {self.n_cases}: must be >= 1")
        refuse_owned_overrides(self.overrides, OWNED_KEYS, "imu")
        if self.navigation not in NAVIGATIONS:
            raise StudyError(f"--navigation {self.navigation}: must be one of "
                             f"{', '.join(NAVIGATIONS)}")
        cases = imu_cases(self.n_cases, self.seed, list(self.presets), self.T_s, self.amp,
                          self.engine, self.mode, self.method, self.backend,
                          list(self.overrides), NAVIGATIONS[self.navigation])
        base = load_scenario(self.config, cases[0]["overrides"])  # validates up front
        d = maneuver_for(base)  # designed once here, handed to every worker
        for c in cases:
            c["maneuver"] = d
        return cases

    def run_case(self, case: dict, config: str | None) -> dict:
        return fly_case(case, config)

    def summarise(self, table: pd.DataFrame, out: Path) -> StudyResult:
        target = load_scenario(self.config, list(self.overrides)).guidance.descent_speed_mps
        df = add_errors(table, target)
        paths = {"results": out / "results.parquet", "correlation": out / "correlation.md",
                 "ranges": out / "ranges.md"}
        df.to_parquet(paths["results"], index=False)
        navs = list(dict.fromkeys(df["navigation"])) if "navigation" in df else []
        corr = (correlation_table(df) if len(navs) <= 1 else pd.concat(
            {nav: correlation_table(df[df["navigation"] == nav]) for nav in navs}))
        rng = range_table(df)
        corr.to_csv(out / "correlation.csv")
        rng.to_csv(out / "ranges.csv")
        head = (f"IMU Monte Carlo: {self.n_cases} cases, seed {self.seed}, presets "
                f"{','.join(self.presets)}, engine {self.engine} {self.mode}, maneuver "
                f"{self.T_s:g} s / {self.amp:g} ({self.method}), allocation {self.backend}; "
                + "; ".join(f"{nav}: landed {int(sub.landed.sum())}/{len(sub)}"
                            for nav, sub in (df.groupby("navigation", sort=False)
                                             if "navigation" in df else [("strapdown", df)]))
                + f"; crashed cases {int((df.error != '').sum())}\n\n")
        corr_text = head + "Correlation (Tables 2/4 form)\n\n" + corr.to_markdown(
            floatfmt=".3f") + "\n"
        range_text = head + "Min / mean / max (Tables 3/5 form)\n\n" + rng.to_markdown(
            floatfmt=".3g") + "\n"
        paths["correlation"].write_text(corr_text)
        paths["ranges"].write_text(range_text)
        return StudyResult(df, paths, corr_text + "\n" + range_text)

    def plot(self, table: pd.DataFrame, out: Path) -> dict:
        from sim.plots import plot_imu_histograms, save_figure

        return {"histograms": save_figure(plot_imu_histograms(table, OUTCOMES),
                                          out / "histograms.png")}

    @staticmethod
    def add_arguments(p) -> None:
        """The study's own CLI flags (``python -m sim study imu``)."""
        p.add_argument("--cases", type=int, default=2000, help="number of cases (default 2000)")
        p.add_argument("--preset-range", default="ln200,mimu,hg9900",
                       help="presets whose values span the dispersion "
                            "(default ln200,mimu,hg9900)")
        p.add_argument("--T", type=float, default=1.5, help="maneuver length [s] (default 1.5)")
        p.add_argument("--amp", type=float, default=0.05,
                       help="maneuver amplitude (default 0.05)")
        p.add_argument("--engine", type=int, default=3, help="failed engine (default 3)")
        p.add_argument("--mode", choices=FAILURE_MODES, default="loss")
        p.add_argument("--seed", type=int, default=0,
                       help="seed of the dispersion (default 0)")
        p.add_argument("--method", choices=("casadi", "simplex", "schroeder"),
                       default="casadi", help="multisine design (default casadi)")
        p.add_argument("--backend", default="osqp", help="allocation backend (default osqp)")
        p.add_argument("--navigation", choices=tuple(NAVIGATIONS), default="strapdown",
                       help="strapdown: the paper's IMU-only navigator from the known initial "
                            "state; eskf: the radar-aided filter, each case also flown "
                            "unaided from the same drawn initial estimate, side by side "
                            "(twice the flights)")
        p.add_argument("--out", default="out/study_imu", help="output directory")

    @classmethod
    def from_args(cls, a) -> ImuStudy:
        return cls(a.cases, tuple(x.strip() for x in a.preset_range.split(",") if x.strip()),
                   a.T, a.amp, a.engine, a.mode, a.seed, a.method, a.backend, a.config,
                   tuple(a.set or ()), a.navigation)


def run_imu_study(n_cases: int = 2000, *, out_dir="out/study_imu", workers=None,
                  dask_address=None, plots: bool = True, progress: bool = True, **params):
    """The IMU study with default execution, for scripts and tests: returns
    ``(table, paths)``. ``params`` are :class:`ImuStudy` fields."""
    from sim.studies import run

    res = run(ImuStudy(n_cases, **params), ExecutionOptions(
        out_dir, workers, dask_address, plots=plots, progress=progress))
    return res.table, res.paths
