"""Maneuver design-space study (paper Sec. V.A, Table 1, Figures 4-5).

Every combination of throttle amplitude, maneuver length, design version (the multisine of
one seed: a local minimum of the peak-factor search), failed engine and mode is flown with
adaptation; each failure is also flown once with no adaptation and the vehicle once with no
failure, the references of Figure 5. Designs are made once, in parallel, before the runs,
and kept in ``designs/`` so that a resumed study does not redo them.

``python -m sim study maneuver [--amps 0.3,0.2,0.1,0.05] [--lengths 4.0,...,1.5] ...``
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sim.config import load_scenario
from sim.maneuvers import DesignStore, ManeuverSpec, StoreError
from sim.study_runner import StudyError, map_parallel, refuse_owned_overrides, run_study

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


def run_maneuver_study(amps=(0.3, 0.2, 0.1, 0.05), lengths=(4.0, 3.5, 3.0, 2.5, 2.0, 1.7, 1.5),
                       versions: int = 10, engines=tuple(range(1, 9)), modes=("loss",),
                       methods=("casadi",), starts: int = 10, out_dir="out/study_maneuver",
                       config: str | None = None, overrides=(), workers: int | None = None,
                       dask_address: str | None = None, resume: bool = False,
                       retry_errors: bool = False, plots: bool = True,
                       progress: bool = True):
    """Run the maneuver study and write its table, plots and summary; returns (table, paths)."""
    bad = [m for m in methods if m not in BACKEND_OF_METHOD]
    if bad:
        raise StudyError(f"--method {','.join(bad)}: must be casadi or simplex")
    refuse_owned_overrides(overrides, OWNED_KEYS, "maneuver")
    if versions < 1:
        raise StudyError(f"--versions = {versions}: must be >= 1")
    base = load_scenario(config, list(overrides))
    n = base.vehicle.n_engines
    bad_e = [e for e in engines if not 1 <= e <= n]
    if bad_e:
        raise StudyError(f"--engines {bad_e}: must be in [1, {n}]")
    for amp in amps:  # the same bounds the config enforces, said before any work starts
        if not 0.0 < amp <= 0.4:
            raise StudyError(f"--amps {amp:g}: each must be in (0, 0.4]")
    out = Path(out_dir)
    cases, keys = maneuver_cases(amps, lengths, versions, engines, modes, methods, n, starts,
                                 list(overrides))
    for c in cases[:1] + [c for c in cases if "design_key" in c][:1]:
        load_scenario(config, c["overrides"])  # a bad --set fails now, not 2000 times
    out.mkdir(parents=True, exist_ok=True)
    params = dict(amps=list(amps), lengths=list(lengths), versions=versions,
                  engines=list(engines), modes=list(modes), methods=list(methods),
                  starts=starts, overrides=list(overrides))
    designs = designs_for(keys, out, workers, dask_address, progress)
    for c in cases:
        key = c.pop("design_key", None)
        if key is not None:
            c["maneuver"] = designs[key]
            c["meta"]["design_worst_rpf"] = max(i.rpf for i in designs[key].inputs)
    df = run_study("maneuver", cases, out, params, config=config, workers=workers,
                   dask_address=dask_address, resume=resume, retry_errors=retry_errors,
                   progress=progress)
    paths = {"results": out / "results.parquet", "summary": out / "summary.md"}
    df.to_parquet(paths["results"], index=False)
    table = summary_table(df)
    table.to_csv(out / "summary.csv", index=False)
    best = least_disruptive(table)
    refs = df[df.method.isin(["none", "nominal"])]
    lines = [f"Maneuver study: {len(df)} runs ({', '.join(methods)}; amps "
             f"{','.join(f'{a:g}' for a in amps)}; lengths {','.join(f'{t:g}' for t in lengths)}"
             f" s; {versions} versions; engines {','.join(map(str, engines))}; modes "
             f"{','.join(modes)})", ""]
    if best is None:
        lines.append("No maneuver landed every case.")
    else:
        lines.append(f"Least disruptive maneuver that lands every case (least amp^2 T): "
                     f"{best.method}, amplitude {best.amp:g}, {best.T_s:g} s "
                     f"(fit error median {best.fit_error_median:.3f}, max "
                     f"{best.fit_error_max:.3f}; {int(best.landed)}/{int(best.runs)} landed).")
    none = refs[refs.method == "none"]
    lines += ["", f"References: no adaptation landed {int(none.landed.sum())}"
              f"/{len(none)}; nominal landed "
              f"{bool(refs[refs.method == 'nominal'].landed.all())}.", "",
              table.drop(columns=["energy"]).to_markdown(index=False, floatfmt=".3g"), ""]
    paths["summary"].write_text("\n".join(lines))
    if plots:
        from sim.plots import plot_conditions, plot_fit_error, save_figure

        paths["fit_error_plot"] = save_figure(plot_fit_error(df),
                                              out / "fit_error_vs_length.png")
        for m in methods:
            paths[f"conditions_plot_{m}"] = save_figure(plot_conditions(df, m),
                                                        out / f"conditions_{m}.png")
    return df, paths
