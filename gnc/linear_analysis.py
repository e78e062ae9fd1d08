"""Linear margins of the pitch and yaw attitude loops (python-control).

Each loop, broken at the actuator input, is

    L(s) = g * A(s) * C(s) * P(s),   P = 1/s^2,   C = (kd s^2 + kp s + ki) / s,
    A(s) = e^{-s tau} / (lag s + 1)

- ``C`` is the flying controller: the same :class:`gnc.control.Gains` object built from the
  same config. The controller commands angular acceleration and multiplies by the
  estimated inertia; the body divides by the true one, so their ratio is a loop gain.
- ``g`` is the allocation seen as a gain: the flying allocator (any backend) is
  differentiated about the trimmed operating point, and the achieved moments are those of
  the *true* plant, so a failed or mis-identified engine, or an engine at its throttle
  limit, shows up as a gain change or as pitch-yaw coupling. With coupling, each loop is
  analysed with the other one closed (loop at a time).
- ``tau`` is the sample-and-hold of the flight-software rate (half a period) plus half an
  IMU interval (the rate is the mean over the last interval), by a Pade approximant.
- ``lag`` is a first-order engine throttle lag and the engines' dead time adds to ``tau``:
  the scenario's ``engine_dynamics.lag_s`` and ``delay_s`` (0 for the paper's engines), or
  ``--engine-lag-s`` to ask "what if".

``python -m gnc.linear_analysis [CONFIG.toml] [--time-s 20 | --phase ...] [--failure ...]``.
This module reads the scenario TOML's flight-software sections only; it never imports
the simulation. Operating points come from a flown ``history.parquet`` if given, else from
a constant-throttle mass model (stated in the output).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import control
import numpy as np

from gnc.cli import OneLineParser
from gnc.config import FAILURE_MODES, ConfigError, FailureConfig
from gnc.guidance import PHASE_LABELS, Phase
from gnc.linear.loops import LoopSpec, closed_loop, loops, unit_loop
from gnc.linear.margins import bandwidth, margins, step_metrics
from gnc.linear.operating_point import (
    MODELS,
    OperatingPoint,
    Setup,
    allocation_gain,
    flight_end_s,
    load_setup,
    operating_points,
)
from gnc.linear.plots import bode_figure, step_figure

__all__ = ["FailureConfig", "LoopSpec", "OperatingPoint", "Setup",
           "allocation_gain", "analyse", "bandwidth", "closed_loop", "load_setup", "loops",
           "main", "margins", "meets_requirement", "operating_points", "step_metrics",
           "sweep", "unit_loop"]

REQUIRED_GM_DB, REQUIRED_PM_DEG = 6.0, 45.0


NO_FAILURE = FailureConfig()


def analyse(setup: Setup, op: OperatingPoint, failure: FailureConfig = NO_FAILURE,
            model: str = "nominal", theta_hat=None, engine_lag_s: float | None = None,
            mass_estimate_ratio: float = 1.0) -> dict:
    """Margins of both loops at one operating point (a JSON-able dict)."""
    spec = LoopSpec.from_setup(setup, engine_lag_s, phase=op.phase)
    e, trimmed, lit = allocation_gain(setup, op, failure, model, theta_hat)
    out = dict(time_s=op.time_s, phase=op.phase.label, mass_kg=op.mass_kg, model=model,
               failure_engine=failure.engine, failure_mode=failure.mode if failure.engine else "",
               trimmed=trimmed, lit_engines=[int(i) + 1 for i in np.nonzero(lit)[0]],
               allocation_gain=e.tolist(), delay_s=spec.delay_s,
               engine_lag_s=spec.engine_lag_s,
               compensated_lag_s=spec.compensated_lag_s if spec.lead_ratio < 1.0 else 0.0,
               gains=dict(kp=spec.gains.kp, ki=spec.gains.ki,
                                                          kd=spec.gains.kd))
    if not trimmed:
        out["pitch"] = out["yaw"] = dict(stable=False)
        return out
    cl = closed_loop(spec, e, mass_estimate_ratio)
    stable = bool(np.all(np.real(control.poles(cl)) < 0))
    for k, (name, loop) in enumerate(zip(("pitch", "yaw"), loops(spec, e, mass_estimate_ratio),
                                         strict=True)):
        out[name] = margins(loop, stable).as_dict() | step_metrics(cl[k, k]) | dict(
            bandwidth_radps=bandwidth(cl[k, k]))
    return out


def meets_requirement(result: dict) -> bool:
    """Both loops trimmed, stable, and at least 6 dB / 45 deg."""
    if not result["trimmed"]:
        return False
    return all(result[ax]["stable"] and result[ax]["gain_margin_db"] >= REQUIRED_GM_DB
               and result[ax]["gain_reduction_margin_db"] >= REQUIRED_GM_DB
               and result[ax]["phase_margin_deg"] >= REQUIRED_PM_DEG for ax in ("pitch", "yaw"))


def sweep(setup: Setup, times_s, history=None, estimates=None, engine_lag_s=None,
          failure_time_s: float = 20.0):
    """Margins over the trajectory (no failure) and over every single-engine failure
    with each model (nominal, true, and estimated where ``estimates`` has one).

    ``estimates`` maps (engine, mode) to the 11 estimated parameters.
    """
    import pandas as pd

    pts = operating_points(setup, times_s, history)
    rows = []

    def add(op, f, model, theta=None):
        r = analyse(setup, op, f, model, theta, engine_lag_s)
        row = dict(time_s=op.time_s, phase=op.phase.label, engine=f.engine,
                   mode=f.mode if f.engine else "", model=model, trimmed=r["trimmed"],
                   meets_6db_45deg=meets_requirement(r))
        for ax in ("pitch", "yaw"):
            for k in ("gain_margin_db", "gain_reduction_margin_db", "phase_margin_deg",
                      "gain_crossover_radps", "delay_margin_s"):
                row[f"{ax}_{k}"] = r[ax].get(k, math.nan)
        rows.append(row)

    from tqdm import tqdm

    todo = [(op, NO_FAILURE, "nominal") for op in pts]
    n = setup.vehicle.n_engines
    after = [op for op in pts if op.time_s >= failure_time_s]
    for mode in FAILURE_MODES:
        for e in range(1, n + 1):
            f = FailureConfig(engine=e, mode=mode)
            for op in after:
                todo += [(op, f, "nominal"), (op, f, "true")]
                if estimates and (e, mode) in estimates:
                    todo.append((op, f, "estimated"))
    for op, f, model in tqdm(todo, desc="margins", unit="point"):
        add(op, f, model, estimates[(f.engine, f.mode)] if model == "estimated" else None)
    return pd.DataFrame(rows)


def _read_theta(path: Path, n: int) -> list:
    """``theta_hat`` (n + 3 finite numbers) of a run's summary.json, or a ConfigError."""
    try:
        theta = json.loads(path.read_text()).get("theta_hat")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError) as exc:
        raise ConfigError(f"--estimate {path}: cannot be read as a summary.json "
                          f"({type(exc).__name__})") from None
    if theta is None:
        raise ConfigError(f"--estimate {path}: has no theta_hat (was the run adapted?)")
    if not (isinstance(theta, list) and len(theta) == n + 3 and all(
            isinstance(x, (int, float)) and math.isfinite(x) for x in theta)):
        raise ConfigError(f"--estimate {path}: theta_hat must be {n + 3} finite numbers")
    return theta


def _read_estimates(path: Path) -> dict:
    """(engine, mode) -> theta_hat from a ``sim compare`` table (method 'ours')."""
    import pandas as pd

    try:
        df = pd.read_parquet(path)
    except Exception as exc:
        raise ConfigError(f"--estimates {path}: cannot be read as a compare results.parquet "
                          f"({type(exc).__name__})") from None
    if not {"engine", "mode", "theta_hat"} <= set(df.columns):
        raise ConfigError(f"--estimates {path}: lacks engine, mode or theta_hat columns")
    if "method" in df:
        df = df[df.method == "ours"]
    out = {}
    for _, r in df.iterrows():
        th = r.get("theta_hat")
        if isinstance(th, str) and th:
            out[(int(r.engine), str(r["mode"]))] = json.loads(th)
    return out


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m gnc.linear_analysis", description=(
        "Linear margins of the pitch and yaw attitude loops (gain, phase and delay margins, "
        "crossovers, bandwidth), nominal or after an engine failure."))
    p.add_argument("config", nargs="?", default=None, help="scenario TOML (default: built-in)")
    at = p.add_mutually_exclusive_group()
    at.add_argument("--time-s", type=float, default=None, help="trajectory time [s] (default 20)")
    at.add_argument("--phase", choices=PHASE_LABELS, default=None,
                    help="a point in the middle of this phase")
    p.add_argument("--failure", default=None, metavar="engine=3,mode=loss",
                   help="engine failure (modes loss, stuck, partial; efficiency=0.5)")
    p.add_argument("--model", choices=MODELS, default="nominal",
                   help="plant model the allocator flies on (default nominal)")
    p.add_argument("--estimate", type=Path, default=None,
                   help="summary.json of a run (its theta_hat) for --model estimated")
    p.add_argument("--history", type=Path, default=None,
                   help="history.parquet of a flown run for the operating points")
    p.add_argument("--engine-lag-s", type=float, default=None,
                   help="engine lag [s] (default: the scenario's engine_dynamics.lag_s, "
                        "0 for the paper's engines)")
    p.add_argument("--sweep", action="store_true",
                   help="tabulate margins over the trajectory and the 24 failure cases")
    p.add_argument("--estimates", type=Path, default=None,
                   help="with --sweep: results.parquet of 'sim compare' for estimated models")
    p.add_argument("--out", type=Path, default=Path("out/linear"), help="output directory")
    a = p.parse_args(argv)
    try:
        setup = load_setup(a.config)
        failure = FailureConfig.parse(a.failure)
        if a.engine_lag_s is not None and not (math.isfinite(a.engine_lag_s)
                                               and 0.0 <= a.engine_lag_s <= 1.0):
            raise ConfigError(f"--engine-lag-s {a.engine_lag_s:g}: must be in [0, 1] s "
                              "(0 = engines without lag)")
        if a.time_s is not None and not math.isfinite(a.time_s):
            raise ConfigError(f"--time-s {a.time_s}: must be a finite time [s]")
        if failure.engine > setup.vehicle.n_engines:
            raise ConfigError(f"--failure engine={failure.engine}: must be in "
                              f"[1, {setup.vehicle.n_engines}]")
        history = None
        if a.history:
            import pandas as pd

            try:
                history = pd.read_parquet(a.history)
            except Exception as exc:  # missing, or not a Parquet history
                raise ConfigError(f"--history {a.history}: cannot be read as a history "
                                  f"({type(exc).__name__})") from None
            missing = {"time_s", "mass_kg", "phase", "thrust_n"} - set(history.columns)
            if missing:
                raise ConfigError(f"--history {a.history}: lacks the columns "
                                  f"{', '.join(sorted(missing))}")
        if a.out.exists() and not a.out.is_dir():
            raise ConfigError(f"--out {a.out}: is a file, not a directory")
        a.out.mkdir(parents=True, exist_ok=True)
        if a.sweep:
            return _main_sweep(a, setup, history)
        t = a.time_s if a.time_s is not None else {
            None: 20.0, Phase.GRAVITY_TURN.label: 30.0,
            Phase.VERTICAL_DESCENT.label: 53.0}[a.phase]
        t_end = (float(history["time_s"].max()) if history is not None
                 else flight_end_s(setup))
        if not 0.0 <= t <= t_end:
            raise ConfigError(f"--time-s {t:g}: must be in [0, {t_end:.4g}] s (the flight "
                              f"{'of --history' if history is not None else 'of the model'})")
        op = operating_points(setup, [t], history)[0]
        theta = None
        if a.model == "estimated":
            if not a.estimate:
                raise ConfigError("--model estimated needs --estimate summary.json")
            theta = _read_theta(a.estimate, setup.vehicle.n_engines)
        result = analyse(setup, op, failure, a.model, theta, a.engine_lag_s)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"operating point: t = {op.time_s:g} s, {op.phase.label}, mass {op.mass_kg:.0f} kg "
          f"({'flown history' if history is not None else 'constant-throttle model'}); "
          f"model {a.model}; lit engines {result['lit_engines']}")
    print(f"delay {result['delay_s'] * 1e3:.1f} ms, engine lag {result['engine_lag_s']:g} s "
          f"(compensated: {result['compensated_lag_s']:g} s), "
          f"allocation gain [[My/My, My/Mz], [Mz/My, Mz/Mz]] = "
          f"{np.round(np.asarray(result['allocation_gain']), 3).tolist()}")
    if not result["trimmed"]:
        print("  cannot trim: no moment command holds attitude within the throttle limits")
    else:
        print(f"  {'loop':<6s} {'GM up [dB]':>10s} {'GM down [dB]':>12s} {'PM [deg]':>9s} "
              f"{'w_gc [rad/s]':>13s} {'w_pc [rad/s]':>13s} {'BW [rad/s]':>11s} "
              f"{'delay margin [s]':>17s} {'stable':>7s}")
        for ax in ("pitch", "yaw"):
            m = result[ax]
            print(f"  {ax:<6s} {m['gain_margin_db']:10.2f} {m['gain_reduction_margin_db']:12.2f} "
                  f"{m['phase_margin_deg']:9.2f} {m['gain_crossover_radps']:13.3f} "
                  f"{m['phase_crossover_radps']:13.3f} {m['bandwidth_radps']:11.3f} "
                  f"{m['delay_margin_s']:17.3f} {str(m['stable']):>7s}")
        import matplotlib

        matplotlib.use("Agg")  # the CLI's choice; the library never picks a backend
        import matplotlib.pyplot as plt

        for name, fig in (("bode.png", bode_figure(setup, result, a.engine_lag_s)),
                          ("step.png", step_figure(setup, result, a.engine_lag_s))):
            fig.savefig(a.out / name, dpi=100)
            plt.close(fig)
            print(f"  plot    -> {a.out / name}")
    (a.out / "margins.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"  margins -> {a.out / 'margins.json'}")
    return 0


def _main_sweep(a, setup: Setup, history) -> int:
    times = list(np.arange(0.0, 51.0, 5.0)) + [52.0, 54.0]
    estimates = _read_estimates(a.estimates) if a.estimates else None
    df = sweep(setup, times, history, estimates, a.engine_lag_s)
    df.to_csv(a.out / "sweep.csv", index=False)
    nominal = df[(df.engine == 0)]
    thin = df[~df.meets_6db_45deg]
    gm_up = nominal[["pitch_gain_margin_db", "yaw_gain_margin_db"]].min().min()
    gm_down = nominal[["pitch_gain_reduction_margin_db",
                       "yaw_gain_reduction_margin_db"]].min().min()
    lines = [f"Nominal loops over {len(nominal)} trajectory points: min GM {gm_up:.2f} dB up, "
             f"{gm_down:.2f} dB down, "
             f"min PM {nominal[['pitch_phase_margin_deg', 'yaw_phase_margin_deg']].min().min():.2f}"
             f" deg; all meet 6 dB / 45 deg: {bool(nominal.meets_6db_45deg.all())}",
             f"Failure cases x models x points: {len(df) - len(nominal)}; below 6 dB / 45 deg "
             f"or untrimmable: {len(thin)}"]
    if len(thin):
        summary = thin.groupby(["engine", "mode", "model"]).agg(
            points=("time_s", "size"), trimmed=("trimmed", "all"),
            pitch_gm_db=("pitch_gain_margin_db", "min"),
            pitch_pm_deg=("pitch_phase_margin_deg", "min"),
            yaw_gm_db=("yaw_gain_margin_db", "min"),
            yaw_pm_deg=("yaw_phase_margin_deg", "min")).reset_index()
        lines += ["", "Below requirement (worst over the points listed):", "",
                  summary.to_markdown(index=False, floatfmt=".3g")]
    text = "\n".join(lines) + "\n"
    (a.out / "sweep.md").write_text(text)
    print(text)
    print(f"  sweep table -> {a.out / 'sweep.csv'}, {a.out / 'sweep.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
