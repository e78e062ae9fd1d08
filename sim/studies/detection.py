"""Failure-detection study: false alarms against delay, per IMU preset (the detector's ROC).

Every flight runs the residual detector as a monitor (``detection.monitor_only``: it
records, the flight software does not act), so that one flight gives the first time its
statistic crossed each of a grid of thresholds. Nominal flights (no failure) are dispersed
in initial state and engine lag; each of their crossings is a false alarm at that level.
Failure flights (each engine in each mode at a random time of the gravity turn) give the
delay of every level after the onset. The table and plot give, per preset and threshold,
the share of nominal flights with a false alarm and the median and worst delay per mode;
the default threshold (from ``detection.false_alarm_rate_per_s``) is marked, and its
isolation (engine and mode named at the alarm) is scored.

``python -m sim study detection [--nominal 500] [--presets perfect,hg9900,mimu,ln200]``
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from sim.config import load_scenario
from sim.studies import ExecutionOptions, StudyResult
from sim.studies.runner import StudyError, fly_case, refuse_owned_overrides

OWNED_KEYS = ("imu.", "failure.", "engine_dynamics.lag_s", "detection.method",
              "detection.monitor_only", "adaptation.enabled", "initial.")
# Failure kinds: (label, mode, efficiency)
KINDS = (("loss", "loss", 0.5), ("stuck", "stuck", 0.5), ("partial 50 %", "partial", 0.5),
         ("engine at 70 %", "partial", 0.7))
# Initial-state dispersions (uniform, +-): altitude [m], speed [m/s], flight-path angle [deg]
DISPERSION = {"altitude_m": 100.0, "speed_mps": 10.0, "flight_path_angle_deg": 1.0}


@dataclass(frozen=True)
class DetectionStudy:
    """The detector's false-alarm / delay study (a :class:`sim.studies.Study`).

    Attributes
    ----------
    presets : tuple of str
        IMU presets; the detector knows each preset's datasheet noise.
    nominal : int
        Nominal (no failure) flights per preset.
    failure_repeats : int
        Flights per engine and failure kind per preset.
    max_lag_s : float
        Engine lag drawn uniformly in [0, max_lag_s] per flight [s].
    seed : int
        Case i draws from child i of it.
    config, overrides
        Scenario TOML and ``--set`` values every case starts from.
    """

    name: ClassVar[str] = "detection"
    presets: tuple = ("perfect", "hg9900", "mimu", "ln200")
    nominal: int = 500
    failure_repeats: int = 1
    max_lag_s: float = 0.1
    seed: int = 0
    config: str | None = None
    overrides: tuple = ()

    def params(self) -> dict:
        return dict(presets=list(self.presets), nominal=self.nominal,
                    failure_repeats=self.failure_repeats, max_lag_s=self.max_lag_s,
                    seed=self.seed, overrides=list(self.overrides))

    def cases(self, options: ExecutionOptions) -> list[dict]:
        from sim.config import imu_presets

        bad = [p for p in self.presets if p not in imu_presets()]
        if bad or not self.presets:
            raise StudyError(f"--presets {','.join(bad) or '(none)'}: each must be one of "
                             f"{', '.join(imu_presets())}")
        if self.nominal < 0 or self.failure_repeats < 0:
            raise StudyError("--nominal and --failure-repeats must be >= 0")
        if not 0.0 <= self.max_lag_s <= 1.0:
            raise StudyError(f"--max-lag-s {self.max_lag_s:g}: must be in [0, 1] s")
        refuse_owned_overrides(self.overrides, OWNED_KEYS, "detection")
        base = load_scenario(self.config, list(self.overrides))
        n = base.vehicle.n_engines
        specs = []
        for preset in self.presets:
            specs += [(preset, "nominal", 0, "", 1.0, i) for i in range(self.nominal)]
            for r in range(self.failure_repeats):
                for label, mode, eff in KINDS:
                    specs += [(preset, label, e, mode, eff, r) for e in range(1, n + 1)]
        out = []
        children = np.random.SeedSequence(self.seed).spawn(len(specs))
        for (preset, kind, engine, mode, eff, rep), child in zip(specs, children, strict=True):
            rng = np.random.default_rng(child)
            lag = float(rng.uniform(0.0, self.max_lag_s))
            disp = {k: float(rng.uniform(-v, v)) for k, v in DISPERSION.items()}
            imu_seed = int(rng.integers(0, 2**31 - 1))
            t_fail = float(rng.uniform(10.0, 45.0))
            sets = [f"imu.preset={preset}", f"imu.seed={imu_seed}",
                    f"engine_dynamics.lag_s={lag!r}", "detection.method=residual",
                    "detection.monitor_only=true", "adaptation.enabled=false"]
            ini = base.initial
            sets += [f"initial.{k}={getattr(ini, k) + v!r}" for k, v in disp.items()]
            if engine:
                # 3 s after the onset is plenty for any delay of interest; stop there.
                sets += [f"failure.engine={engine}", f"failure.mode={mode}",
                         f"failure.efficiency={eff}", f"failure.time_s={t_fail!r}",
                         f"sim.max_time_s={t_fail + 3.0!r}"]
            cid = f"{preset}-{'nominal' if not engine else kind.replace(' ', '')}-" \
                  f"e{engine}-{rep:04d}"
            out.append(dict(case_id=cid, overrides=[*sets, *self.overrides], meta=dict(
                preset=preset, kind=kind, engine=engine, mode=mode, efficiency=eff,
                failure_time_s=t_fail if engine else math.nan, engine_lag_s=lag)))
        for c in out[:1] + out[-1:]:
            load_scenario(self.config, c["overrides"])  # a bad --set fails now
        return out

    def run_case(self, case: dict, config: str | None) -> dict:
        row = fly_case(case, config, extra=("detection_crossings", "detection_time_s",
                                            "detected_engine", "detected_mode",
                                            "detection_threshold", "detection_max_statistic"))
        crossings = row.pop("detection_crossings", None) or []
        row["crossings"] = ";".join(f"{lv:.6g}:{t:.6g}" for lv, t in crossings)
        return row

    def summarise(self, df: pd.DataFrame, out: Path) -> StudyResult:
        df = df.copy()
        df["error"] = df["error"].astype(object).fillna("") if "error" in df else ""
        table = roc_table(df)
        default = default_threshold_table(df)
        paths = {"results": out / "results.parquet", "roc": out / "roc.csv",
                 "summary": out / "summary.md"}
        df.to_parquet(paths["results"], index=False)
        table.to_csv(paths["roc"], index=False)
        thr = float(df["detection_threshold"].dropna().iloc[0]) if len(df) else math.nan
        text = (f"Detection study: {len(df)} flights ({self.nominal} nominal and "
                f"{self.failure_repeats} x {len(KINDS)} x engines failures per preset; lag "
                f"U(0, {self.max_lag_s:g}) s; seed {self.seed}); default threshold "
                f"{thr:.3g}\n\nAt the default threshold (delays in s after the onset; "
                "isolation: engine and mode named at the alarm)\n\n"
                + default.to_markdown(index=False, floatfmt=".3g") + "\n")
        paths["summary"].write_text(text)
        return StudyResult(df, paths, text)

    def plot(self, df: pd.DataFrame, out: Path) -> dict:
        from sim.plots import plot_detection_roc, save_figure

        thr = float(df["detection_threshold"].dropna().iloc[0]) if len(df) else math.nan
        return {"roc_plot": save_figure(plot_detection_roc(roc_table(df), thr),
                                        out / "roc.png")}

    @staticmethod
    def add_arguments(p) -> None:
        """The study's own CLI flags (``python -m sim study detection``)."""
        p.add_argument("--presets", default="perfect,hg9900,mimu,ln200",
                       help="IMU presets (default perfect,hg9900,mimu,ln200)")
        p.add_argument("--nominal", type=int, default=500,
                       help="nominal flights per preset (default 500)")
        p.add_argument("--failure-repeats", type=int, default=1,
                       help="flights per engine and failure kind per preset (default 1)")
        p.add_argument("--max-lag-s", type=float, default=0.1,
                       help="engine lag drawn in [0, this] s per flight (default 0.1)")
        p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
        p.add_argument("--out", default="out/study_detection", help="output directory")

    @classmethod
    def from_args(cls, a) -> DetectionStudy:
        from sim.cli_types import words

        return cls(tuple(words(a.presets)), a.nominal, a.failure_repeats, a.max_lag_s, a.seed,
                   a.config, tuple(a.set or ()))


def _crossings(text) -> dict[float, float]:
    if not isinstance(text, str) or not text:
        return {}
    return {float(a): float(b) for a, b in (x.split(":") for x in text.split(";"))}


def roc_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per preset and threshold: the share of nominal flights with a false alarm, and the
    median and worst delay [s] of each failure kind (a crossing before the onset counts as
    a false alarm of that flight)."""
    ok = df[df["error"] == ""]
    levels = sorted({lv for t in ok["crossings"] for lv in _crossings(t)} | {2.0})
    rows = []
    for preset, g in ok.groupby("preset", sort=False):
        nom = g[g.kind == "nominal"]
        fails = g[g.kind != "nominal"]
        for lv in levels:
            row = dict(preset=preset, threshold=lv)
            fa = [lv in _crossings(c) for c in nom.crossings]
            row["nominal_flights"] = len(nom)
            row["false_alarm_share"] = float(np.mean(fa)) if fa else math.nan
            early = 0
            for label, _, _ in KINDS:
                sub = fails[fails.kind == label]
                delays = []
                for c, t0 in zip(sub.crossings, sub.failure_time_s, strict=True):
                    t = _crossings(c).get(lv)
                    if t is not None and t < t0:
                        early += 1
                    delays.append(math.inf if t is None or t < t0 else t - t0)
                key = label.replace(" ", "_").replace("%", "pct")
                row[f"{key}_delay_median_s"] = float(np.median(delays)) if delays else math.nan
                row[f"{key}_delay_max_s"] = float(np.max(delays)) if delays else math.nan
            row["failure_flights_alarmed_early"] = early
            rows.append(row)
    return pd.DataFrame(rows)


def default_threshold_table(df: pd.DataFrame) -> pd.DataFrame:
    """At the flown (default) threshold: false alarms, delays, isolation, per preset and
    kind."""
    ok = df[df["error"] == ""]
    rows = []
    for preset, g in ok.groupby("preset", sort=False):
        nom = g[g.kind == "nominal"]
        rows.append(dict(preset=preset, kind="nominal", flights=len(nom),
                         false_alarms=int(nom.detection_time_s.notna().sum())))
        for label, mode, _ in KINDS:
            sub = g[g.kind == label]
            if not len(sub):
                continue
            t = sub.detection_time_s.astype(float)
            early = int((t < sub.failure_time_s).sum())
            delay = (t - sub.failure_time_s).where(t >= sub.failure_time_s)
            named = sub.detected_engine == sub.engine
            right = named & (sub.detected_mode == mode) if mode in ("loss", "stuck") else named
            rows.append(dict(preset=preset, kind=label, flights=len(sub), false_alarms=early,
                             detected=int(delay.notna().sum()),
                             delay_median_s=float(delay.median()),
                             delay_max_s=float(delay.max()),
                             isolated_share=float(right.mean())))
    return pd.DataFrame(rows)
