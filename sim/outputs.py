"""Writing a run to disk and printing it: summary JSON, a Parquet history, a table."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd


def history_frame(history: dict) -> pd.DataFrame:
    """Time histories as one flat table; per-engine arrays become ``name_1..name_n``."""
    cols = {}
    for key, arr in history.items():
        arr = np.asarray(arr)
        if arr.ndim == 1:
            cols[key] = arr
        else:
            suffix = ("y", "z") if key in ("moment_cmd_nm", "moment_nm",
                                           "pointing_error_rad") else None
            for j in range(arr.shape[1]):
                name = f"{key}_{suffix[j]}" if suffix else f"{key}_{j + 1}"
                if key == "pointing_error_rad":
                    name = f"pointing_error_{suffix[j]}_rad"
                if key == "omega_radps":
                    name = f"omega_{'xyz'[j]}_radps"
                cols[name] = arr[:, j]
    return pd.DataFrame(cols)


def _jsonable(v):
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return None if math.isnan(v) else v
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    return v


class OutputError(ValueError):
    """An output place that cannot be written (the message names it)."""


RUN_OUTPUTS = ("summary.json", "history.parquet", "trajectory.png")


def prepare_out_dir(out_dir: str | Path, outputs=RUN_OUTPUTS) -> Path:
    """Check that ``out_dir`` can take a run's outputs *before* the run, and clear the
    outputs of an earlier run there, so that a failed run never leaves a stale success.

    Raises
    ------
    OutputError
        If ``out_dir`` is a file, or cannot be created or written.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".probe-"):
            pass
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    for name in outputs:
        p = out / name
        if p.is_file():
            p.unlink()
    return out


def atomic_write(path: Path, write) -> None:
    """``write(tmp_path)`` then rename onto ``path``: a reader sees the old file or the
    whole new one, never a torn one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_summary(summary: dict, path: Path) -> None:
    """Write ``summary.json`` atomically (NaN, for events that did not happen, becomes
    null)."""
    text = json.dumps({k: _jsonable(v) for k, v in summary.items()}, indent=2) + "\n"
    atomic_write(Path(path), lambda p: p.write_text(text))


def write_run(result, out_dir: str | Path, plots: bool = True) -> dict[str, Path]:
    """Write history, plots and (last) the summary of a run, each atomically; return the
    paths written. A summary on disk therefore means the whole run was written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"summary": out / "summary.json", "history": out / "history.parquet"}
    frame = history_frame(result.history)
    atomic_write(paths["history"], lambda p: frame.to_parquet(p, index=False))
    if plots:
        from sim.plots import plot_trajectory, save_figure

        paths["trajectory_plot"] = out / "trajectory.png"
        atomic_write(paths["trajectory_plot"],
                     lambda p: save_figure(plot_trajectory(
                         result.history, detection_threshold=result.summary.get(
                             "detection_threshold")), p, dpi=110))
    write_summary(result.summary, paths["summary"])
    return paths


SUMMARY_ROWS = [
    ("landed", "landed", ""),
    ("vd_start_time_s", "VD gate time", "s"),
    ("vd_start_altitude_m", "VD gate altitude", "m"),
    ("vd_start_speed_mps", "VD gate speed", "m/s"),
    ("vd_start_pitch_deg", "VD gate pitch off vertical", "deg"),
    ("vd_start_fpa_deg", "VD gate flight-path angle", "deg"),
    ("touchdown_speed_mps", "touchdown speed", "m/s"),
    ("touchdown_vertical_speed_mps", "touchdown vertical speed", "m/s"),
    ("touchdown_horizontal_speed_mps", "touchdown horizontal speed", "m/s"),
    ("touchdown_pitch_deg", "touchdown pitch off vertical", "deg"),
    ("touchdown_fpa_deg", "touchdown flight-path angle", "deg"),
    ("fuel_used_kg", "fuel used", "kg"),
    ("flight_time_s", "flight time", "s"),
    ("throttle_clip_fraction", "throttle clip fraction", ""),
    ("allocator_fallbacks", "allocator fallbacks", ""),
    ("fit_error", "plant-model fit error (Eq. 23)", ""),
    ("engine_lag_estimate_s", "engine lag identified", "s"),
    ("engine_lag_std_err_s", "  its standard error", "s"),
    ("engine_delay_estimate_s", "engine dead time identified", "s"),
    ("closed_loop_lag_windows", "  closed-loop lag windows fitted", ""),
    ("detection_time_s", "failure detected at", "s"),
    ("detected_engine", "  engine named", ""),
    ("detected_mode", "  mode named", ""),
    ("navigation_filter", "navigation", ""),
    ("nav_position_error_m", "  position error at the end", "m"),
    ("nav_altitude_error_m", "  altitude error at the end", "m"),
    ("nav_velocity_error_mps", "  velocity error at the end", "m/s"),
    ("radar_altimeter_updates", "  radar altimeter updates", ""),
    ("radar_velocimeter_updates", "  radar velocimeter updates", ""),
    ("radar_refused_beams", "  radar beams refused", ""),
    ("control_compensated_lag_s", "engine lag compensated", "s"),
    ("unshuttable_engines", "stuck, not shutting (terminal burn)", ""),
    ("turn_engines_off", "healthy, shut in the turn for thrust", ""),
    ("leg_set_changes", "  terminal-leg set changes", ""),
    ("gate_set_changes", "descent set chosen again at the gate", ""),
    ("vd_overspeed_braking", "descent met fast, braked to ground", ""),
    ("bounded_refits", "estimates solved on their bounds", ""),
    ("relit_engines", "engines lit again (named wrong)", ""),
    ("restored_engines", "engines named wrong, restored by the estimate", ""),
    ("unconfirmed_lockouts", "repeat lockouts held (no alarm)", ""),
    ("point_mass_thrust_share", "point mass lands on (of thrust left)", "-"),
    ("infeasible_reason", "no landing exists", ""),
    ("infeasible_when_known_reason", "no landing exists once known", ""),
]

# Worked out only for some flights (the point-mass bound: those that did not land).
ONLY_WHEN_WORKED_OUT = frozenset({"point_mass_thrust_share"})

# Counts (and flags) of events most flights never see: printed only when they happened.
EVENT_COUNTS = {"closed_loop_lag_windows", "leg_set_changes", "gate_set_changes",
                "bounded_refits",
                "relit_engines", "restored_engines", "unconfirmed_lockouts",
                "vd_overspeed_braking"}


def summary_table(summary: dict) -> str:
    """The summary as an aligned two-column text table."""
    lines = []
    for key, label, unit in SUMMARY_ROWS:
        if key not in summary:
            continue
        v = summary[key]
        if v is None or (isinstance(v, list) and not v) or (key in EVENT_COUNTS and v == 0) \
                or (key in ONLY_WHEN_WORKED_OUT and isinstance(v, float) and math.isnan(v)):
            continue  # an event that did not happen (no failure detected, no lag fit)
        if isinstance(v, bool):
            text = "yes" if v else "NO"
        elif isinstance(v, float):
            text = "-" if math.isnan(v) else f"{v:.4g}"
        else:
            text = str(v)
        lines.append(f"  {label:<34s} {text:>10s} {unit}")
    return "\n".join(lines)
