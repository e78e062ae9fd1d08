"""Maneuver design-space study (paper Sec. V.A, Table 1, Figures 4-5).

Every combination of throttle amplitude, maneuver length, design version (the multisine of
one seed: a local minimum of the peak-factor search), failed engine and mode is flown with
adaptation; each failure is also flown once with no adaptation and the vehicle once with no
failure, the references of Figure 5. Designs are made once, in parallel, before the runs,
and kept in ``designs/`` so that a resumed study does not redo them.

``python -m sim study maneuver [--amps 0.3,0.2,0.1,0.05] [--lengths 4.0,...,1.5] ...``
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from gnc.config import FAILURE_MODES
from sim.config import load_scenario
from sim.maneuvers import DesignStore, ManeuverSpec, StoreError
from sim.studies import ExecutionOptions, StudyResult
from sim.studies.runner import StudyError, fly_case, map_parallel, refuse_owned_overrides

OWNED_KEYS = ("failure.engine", "failure.mode", "adaptation.enabled", "adaptation.method",
              "adaptation.maneuver_amp", "adaptation.maneuver_T_s", "adaptation.seed",
              "adaptation.starts", "allocation.backend")

BACKEND_OF_METHOD = {"casadi": "osqp", "simplex": "pinv"}  # ours / the paper's


def _design(spec: ManeuverSpec):
    return spec.design()


def designs_for(specs: list[ManeuverSpec], out: Path, workers=None, dask_address=None,
                progress: bool = True) -> dict:
    """The maneuver of every spec, from the study's :class:`DesignStore` (``designs/``) or
    designed (in parallel) and kept as each arrives, so an interrupted study keeps its
    designs. A kept file that is not the design of its spec is refused."""
    store = DesignStore(Path(out) / "designs")
    found, missing = {}, []
    for spec in specs:
        try:
            d = store.get(spec)
        except StoreError as exc:
            raise StudyError(str(exc)) from None
        if d is None:
            missing.append(spec)
        else:
            found[spec] = d
    if missing:
        def keep(spec, d):
            store.put(spec, d)
            found[spec] = d

        map_parallel(_design, missing, workers, dask_address, desc="designs",
                     progress=progress, on_result=keep)
    return found


def maneuver_cases(amps, lengths, versions: int, engines, modes, methods, n_engines: int,
                   starts: int = 10, base_overrides=()):
    """Cases of the study and the design keys they need."""
    cases, keys = [], []
    for engine in engines:
        for mode in modes:
            fail = [f"failure.engine={engine}", f"failure.mode={mode}"]
            cases.append(dict(case_id=f"none-e{engine}-{mode}", overrides=[
                *fail, "adaptation.enabled=false", *base_overrides], meta=dict(
                    method="none", amp=np.nan, T_s=np.nan, version=-1, engine=engine,
                    mode=mode, design_worst_rpf=np.nan)))
    cases.append(dict(case_id="nominal", overrides=list(base_overrides), meta=dict(
        method="nominal", amp=np.nan, T_s=np.nan, version=-1, engine=0, mode="",
        design_worst_rpf=np.nan)))
    for method in methods:
        for amp in amps:
            for T in lengths:
                for v in range(versions):
                    key = ManeuverSpec(float(T), float(amp), n_engines, method, "rpf",
                                       starts, v)
                    keys.append(key)
                    for engine in engines:
                        for mode in modes:
                            cases.append(dict(
                                case_id=f"{method}-a{amp:g}-T{T:g}-v{v}-e{engine}-{mode}",
                                overrides=[f"failure.engine={engine}", f"failure.mode={mode}",
                                           f"adaptation.method={method}",
                                           f"adaptation.maneuver_amp={amp}",
                                           f"adaptation.maneuver_T_s={T}",
                                           f"adaptation.seed={v}",
                                           f"adaptation.starts={starts}",
                                           f"allocation.backend={BACKEND_OF_METHOD[method]}",
                                           *base_overrides],
                                meta=dict(method=method, amp=float(amp), T_s=float(T),
                                          version=v, engine=engine, mode=mode),
                                design_key=key))
    return cases, keys


def summary_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per method, amplitude and length: landed share, fit error, and the version spread.

    ``fit_spread`` is the standard deviation of the fit error across design versions of
    the same failure, averaged over the failures: how much the choice of local minimum
    matters. ``rpf_spread`` is the same for the designs' worst relative peak factor.
    """
    runs = df[~df.method.isin(["none", "nominal"])]
    rows = []
    for (method, amp, T), g in runs.groupby(["method", "amp", "T_s"], sort=True):
        spread = g.groupby(["engine", "mode"])["fit_error"].std(ddof=0).mean()
        rpf = g.groupby("version")["design_worst_rpf"].first()
        rows.append(dict(method=method, amp=amp, T_s=T, runs=len(g),
                         landed=int(g.landed.sum()), crashed=int((g.error != "").sum()),
                         fit_error_median=g.fit_error.median(),
                         fit_error_max=g.fit_error.max(), fit_spread=spread,
                         worst_rpf_median=rpf.median(), rpf_spread=rpf.std(ddof=0),
                         td_pitch_max_deg=g.touchdown_pitch_deg.max(),
                         vd_pitch_median_deg=g.vd_start_pitch_deg.median(),
                         energy=amp ** 2 * T))
    return pd.DataFrame(rows)


def least_disruptive(table: pd.DataFrame):
    """The maneuver with the least input energy (amp^2 T) that landed every run."""
    ok = table[(table.landed == table.runs) & (table.crashed == 0)]
    if ok.empty:
        return None
    return ok.sort_values(["energy", "vd_pitch_median_deg"]).iloc[0]


@dataclass(frozen=True)
class ManeuverStudy:
    """The maneuver design-space study (a :class:`sim.studies.Study`).

    Attributes
    ----------
    amps : tuple of float
        Throttle amplitudes [-].
    lengths : tuple of float
        Maneuver lengths [s].
    versions : int
        Designs per combination (seeds 0..versions-1).
    engines : tuple of int
        Failed engines (1-based); ``modes`` their failure modes.
    methods : tuple of str
        ``casadi`` (flown with OSQP) and/or ``simplex`` (with pinv).
    starts : int
        CasADi starts per design.
    config : str or None
        Scenario TOML every case starts from; ``overrides`` ``--set`` values for all.
    """

    name: ClassVar[str] = "maneuver"
    amps: tuple = (0.3, 0.2, 0.1, 0.05)
    lengths: tuple = (4.0, 3.5, 3.0, 2.5, 2.0, 1.7, 1.5)
    versions: int = 10
    engines: tuple = tuple(range(1, 9))
    modes: tuple = ("loss",)
    methods: tuple = ("casadi",)
    starts: int = 10
    config: str | None = None
    overrides: tuple = ()

    def params(self) -> dict:
        return dict(amps=list(self.amps), lengths=list(self.lengths), versions=self.versions,
                    engines=list(self.engines), modes=list(self.modes),
                    methods=list(self.methods), starts=self.starts,
                    overrides=list(self.overrides))

    def cases(self, options: ExecutionOptions) -> list[dict]:
        bad = [m for m in self.methods if m not in BACKEND_OF_METHOD]
        if bad:
            raise StudyError(f"--method {','.join(bad)}: must be casadi or simplex")
        bad = [m for m in self.modes if m not in FAILURE_MODES]
        if bad:
            raise StudyError(f"--modes {','.join(bad)}: each must be one of "
                             f"{', '.join(FAILURE_MODES)}")
        refuse_owned_overrides(self.overrides, OWNED_KEYS, "maneuver")
        if self.versions < 1:
            raise StudyError(f"--versions = {self.versions}: must be >= 1")
        base = load_scenario(self.config, list(self.overrides))
        n = base.vehicle.n_engines
        bad_e = [e for e in self.engines if not 1 <= e <= n]
        if bad_e:
            raise StudyError(f"--engines {bad_e}: must be in [1, {n}]")
        for amp in self.amps:  # the bounds the config enforces, said before any work starts
            if not 0.0 < amp <= 0.4:
                raise StudyError(f"--amps {amp:g}: each must be in (0, 0.4]")
        cases, specs = maneuver_cases(self.amps, self.lengths, self.versions, self.engines,
                                      self.modes, self.methods, n, self.starts,
                                      list(self.overrides))
        for c in cases[:1] + [c for c in cases if "design_key" in c][:1]:
            load_scenario(self.config, c["overrides"])  # a bad --set fails now, not 2000x
        designs = designs_for(specs, options.out_dir, options.workers, options.dask_address,
                              options.progress)
        for c in cases:
            spec = c.pop("design_key", None)
            if spec is not None:
                c["maneuver"] = designs[spec]
                c["meta"]["design_worst_rpf"] = max(i.rpf for i in designs[spec].inputs)
        return cases

    def run_case(self, case: dict, config: str | None) -> dict:
        return fly_case(case, config)

    def summarise(self, df: pd.DataFrame, out: Path) -> StudyResult:
        paths = {"results": out / "results.parquet", "summary": out / "summary.md"}
        df.to_parquet(paths["results"], index=False)
        table = summary_table(df)
        table.to_csv(out / "summary.csv", index=False)
        best = least_disruptive(table)
        refs = df[df.method.isin(["none", "nominal"])]
        lines = [f"Maneuver study: {len(df)} runs ({', '.join(self.methods)}; amps "
                 f"{','.join(f'{a:g}' for a in self.amps)}; lengths "
                 f"{','.join(f'{t:g}' for t in self.lengths)} s; {self.versions} versions; "
                 f"engines {','.join(map(str, self.engines))}; modes "
                 f"{','.join(self.modes)})", ""]
        if best is None:
            lines.append("No maneuver landed every case.")
        else:
            lines.append(f"Least disruptive maneuver that lands every case (least amp^2 T): "
                         f"{best.method}, amplitude {best.amp:g}, {best.T_s:g} s "
                         f"(fit error median {best.fit_error_median:.3f}, max "
                         f"{best.fit_error_max:.3f}; {int(best.landed)}/{int(best.runs)} "
                         "landed).")
        none = refs[refs.method == "none"]
        lines += ["", f"References: no adaptation landed {int(none.landed.sum())}"
                  f"/{len(none)}; nominal landed "
                  f"{bool(refs[refs.method == 'nominal'].landed.all())}.", "",
                  table.drop(columns=["energy"]).to_markdown(index=False, floatfmt=".3g"), ""]
        text = "\n".join(lines)
        paths["summary"].write_text(text)
        return StudyResult(df, paths, text)

    def plot(self, df: pd.DataFrame, out: Path) -> dict:
        from sim.plots import plot_conditions, plot_fit_error, save_figure

        paths = {"fit_error_plot": save_figure(plot_fit_error(df),
                                               out / "fit_error_vs_length.png")}
        for m in self.methods:
            paths[f"conditions_plot_{m}"] = save_figure(plot_conditions(df, m),
                                                        out / f"conditions_{m}.png")
        return paths

    @staticmethod
    def add_arguments(m) -> None:
        """The study's own CLI flags (``python -m sim study maneuver``)."""
        from sim.cli_types import engines, floats

        m.add_argument("--amps", type=floats, default=[0.3, 0.2, 0.1, 0.05],
                       help="throttle amplitudes, fractions of full thrust "
                            "(default 0.3,0.2,0.1,0.05)")
        m.add_argument("--lengths", type=floats, default=[4.0, 3.5, 3.0, 2.5, 2.0, 1.7, 1.5],
                       help="maneuver lengths [s] (default 4.0,3.5,3.0,2.5,2.0,1.7,1.5)")
        m.add_argument("--versions", type=int, default=10,
                       help="multisine designs per combination, seeds 0..N-1 (default 10)")
        m.add_argument("--engines", type=engines, default=list(range(1, 9)),
                       help="failed engines, e.g. 1-8 or 3,6 (default 1-8)")
        m.add_argument("--modes", default="loss",
                       help="failure modes, comma list (default loss)")
        m.add_argument("--method", default="casadi",
                       help="casadi (with OSQP allocation) or simplex (with pinv); a comma "
                            "list runs both (default casadi)")
        m.add_argument("--starts", type=int, default=10, help="CasADi starts per design")
        m.add_argument("--out", default="out/study_maneuver", help="output directory")

    @classmethod
    def from_args(cls, a) -> ManeuverStudy:
        from sim.cli_types import words

        return cls(tuple(a.amps), tuple(a.lengths), a.versions, tuple(a.engines),
                   tuple(words(a.modes)), tuple(words(a.method)), a.starts, a.config,
                   tuple(a.set or ()))
