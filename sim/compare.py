"""Fly failure cases with no adaptation, the paper's method, ours, and the crossings.

``python -m sim compare [--failures all|paper] [--methods ...] [--out DIR]``
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from sim.config import load_scenario
from sim.run import Simulation

# method -> (allocation backend, adaptation enabled, multisine method)
METHODS = {
    "none": ("pinv", False, "simplex"),
    "paper": ("pinv", True, "simplex"),
    "ours": ("osqp", True, "casadi"),
    "qp+simplex": ("osqp", True, "simplex"),
    "pinv+casadi": ("pinv", True, "casadi"),
}
PAPER_CASES = [(3, "loss"), (6, "stuck"), (8, "partial")]
COLUMNS = ["engine", "mode", "method", "landed", "touchdown_speed_mps",
           "touchdown_vertical_speed_mps", "touchdown_horizontal_speed_mps",
           "touchdown_pitch_deg", "touchdown_fpa_deg", "vd_start_altitude_m",
           "vd_start_speed_mps", "vd_start_pitch_deg", "vd_start_fpa_deg", "fit_error",
           "identified_engine", "fuel_used_kg", "throttle_clip_fraction", "allocator_fallbacks",
           "theta_hat", "error"]


def cases(which: str, n_engines: int = 8) -> list[tuple[int, str]]:
    """The failure cases: the paper's three, or every engine in every mode."""
    if which == "paper":
        return list(PAPER_CASES)
    return [(e, m) for m in ("loss", "stuck", "partial") for e in range(1, n_engines + 1)]


def fly(engine: int, mode: str, method: str, base_overrides=(), maneuver_T_s=1.5,
        maneuver_amp=0.05):
    """One case flown with one method; returns (row, history)."""
    backend, enabled, ms = METHODS[method]
    sets = [f"failure.engine={engine}", f"failure.mode={mode}",
            f"allocation.backend={backend}", f"adaptation.enabled={str(enabled).lower()}",
            f"adaptation.method={ms}", f"adaptation.maneuver_T_s={maneuver_T_s}",
            f"adaptation.maneuver_amp={maneuver_amp}", *base_overrides]
    res = Simulation(load_scenario(None, sets)).run()
    row = dict(engine=engine, mode=mode, method=method, error="")
    row.update({k: res.summary.get(k) for k in COLUMNS if k not in row})
    # JSON text, so the table stays flat (gnc.linear_analysis --estimates reads it).
    row["theta_hat"] = json.dumps(res.summary["theta_hat"]) if "theta_hat" in res.summary else ""
    return row, res.history


def compare(which: str = "paper", methods=("none", "paper", "ours", "qp+simplex",
                                            "pinv+casadi"), out_dir="out/compare",
            plots: bool = True, overrides=()) -> pd.DataFrame:
    """Run the comparison and write ``results.{csv,parquet,md}`` and Figure-6 plots."""
    from sim.plots import plot_trajectory

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    todo = [(e, m, meth) for e, m in cases(which) for meth in methods]
    hist = {}
    for e, m, meth in tqdm(todo, desc="compare", unit="run"):
        try:
            row, h = fly(e, m, meth, base_overrides=tuple(overrides))
            hist[(e, m, meth)] = h
        except Exception as exc:  # a crashed case is recorded, the others go on
            row = dict(engine=e, mode=m, method=meth, landed=False,
                       error=f"{type(exc).__name__}: {exc}")
        rows.append(row)
    df = pd.DataFrame(rows, columns=COLUMNS)
    df.to_csv(out / "results.csv", index=False)
    df.to_parquet(out / "results.parquet", index=False)
    (out / "results.md").write_text(df.drop(columns=["error", "theta_hat"]).to_markdown(
        index=False, floatfmt=".3g") + "\n")
    if plots:
        import matplotlib.pyplot as plt

        for e, m in cases(which):
            pair = [k for k in ((e, m, "none"), (e, m, "ours")) if k in hist]
            if len(pair) < 2:
                continue
            fig, axes = plt.subplots(3, 4, figsize=(16, 9), sharex=True)
            for col, key in enumerate(pair):
                plot_trajectory(hist[key], axes=axes[:, 2 * col: 2 * col + 2],
                                label=f"engine {e} {m}: no adaptation (left) vs ours (right)")
            fig.savefig(out / f"engine{e}_{m}.png", dpi=90)
            plt.close(fig)
    return df
