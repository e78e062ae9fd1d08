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
- ``lag`` is a first-order engine throttle lag: ``vehicle.engine_lag_s`` when the vehicle
  has one, else 0.05 s (ASSUMED; the paper's engines have none).

``python -m gnc.linear_analysis [CONFIG.toml] [--time-s 20 | --phase ...] [--failure ...]``.
This module reads the scenario TOML's flight-software sections only; it never imports
the simulation. Operating points come from a flown ``history.parquet`` if given, else from
a constant-throttle mass model (stated in the output).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import control
import numpy as np

from gnc.allocation import Allocator
from gnc.config import (
    AllocationConfig,
    ConfigError,
    ControlConfig,
    GuidanceConfig,
    VehicleConfig,
    build,
    read_toml,
)
from gnc.control import Gains
from gnc.flight_software import adopted_plant, vertical_engine_off
from gnc.vehicle import PlantModel, engine_geometry, reference_scales

ASSUMED_ENGINE_LAG_S = 0.05
MARS_G_MPS2 = 3.71
PHASES = ("gravity-turn", "vertical")
MODELS = ("nominal", "true", "estimated")
REQUIRED_GM_DB, REQUIRED_PM_DEG = 6.0, 45.0


@dataclass(frozen=True)
class Setup:
    """The flight-software config sections the analysis needs."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    allocation: AllocationConfig = field(default_factory=AllocationConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    imu_rate_hz: float = 100.0


def load_setup(path: str | Path | None = None) -> Setup:
    """The gnc sections of a scenario TOML (other sections are the simulation's)."""
    data = read_toml(path) if path else {}
    sections = {k: build(cls, data.get(k, {}), k) for k, cls in (
        ("vehicle", VehicleConfig), ("control", ControlConfig),
        ("allocation", AllocationConfig), ("guidance", GuidanceConfig))}
    rate = float(data.get("sim", {}).get("rate_hz", 100.0))
    return Setup(**sections, imu_rate_hz=rate)


@dataclass(frozen=True)
class OperatingPoint:
    """Where on the trajectory the loops are linearised."""

    time_s: float
    phase: str
    mass_kg: float
    thrust_n: float


def operating_points(setup: Setup, times_s, history=None, gt_throttle: float = 0.6,
                     gate_time_s: float = 51.5) -> list[OperatingPoint]:
    """Operating points at ``times_s``.

    From a flown history (``time_s``, ``mass_kg``, ``phase``, ``thrust_n`` columns), or
    else from a model: gravity turn at ``gt_throttle`` on all engines until
    ``gate_time_s``, then vertical descent at hover thrust (the nominal run's figures).
    """
    v = setup.vehicle
    geom = engine_geometry(v)
    pts = []
    if history is not None:
        t = np.asarray(history["time_s"])
        for ts in times_s:
            k = int(np.clip(np.searchsorted(t, ts), 0, len(t) - 1))
            phase = PHASES[int(np.asarray(history["phase"])[k])]
            pts.append(OperatingPoint(float(t[k]), phase, float(history["mass_kg"][k]),
                                      float(history["thrust_n"][k])))
        return pts
    thrust_gt = gt_throttle * float(geom.max_thrust_n.sum())
    mdot = thrust_gt / (v.isp_s * 9.80665)
    for ts in times_s:
        if ts < gate_time_s:
            pts.append(OperatingPoint(float(ts), "gravity-turn", v.mass_kg - mdot * ts,
                                      thrust_gt))
        else:
            m_gate = v.mass_kg - mdot * gate_time_s
            m = m_gate - m_gate * MARS_G_MPS2 / (v.isp_s * 9.80665) * (ts - gate_time_s)
            pts.append(OperatingPoint(float(ts), "vertical", m, m * MARS_G_MPS2))
    return pts


@dataclass(frozen=True)
class Failure:
    """One engine failure (1-based engine), as in the simulation's ``[failure]``."""

    engine: int = 0
    mode: str = "loss"
    efficiency: float = 0.5

    @classmethod
    def parse(cls, text: str | None) -> Failure:
        """``engine=3,mode=loss`` (``efficiency=0.5`` for partial)."""
        if not text:
            return cls()
        kv = dict(p.split("=", 1) for p in text.split(",") if "=" in p)
        f = cls(int(kv.get("engine", 0)), kv.get("mode", "loss"),
                float(kv.get("efficiency", 0.5)))
        if f.mode not in ("loss", "stuck", "partial"):
            raise ConfigError(f"--failure mode={f.mode}: must be loss, stuck or partial")
        return f


def true_plant(n: int, geom, scales, failure: Failure, locked_out) -> PlantModel:
    """The real vehicle: a stuck engine thrusts in full unless the software shut it."""
    eff, bias = np.ones(n), np.zeros(3)
    if failure.engine:
        i = failure.engine - 1
        if failure.mode == "partial":
            eff[i] = failure.efficiency
        else:
            eff[i] = 0.0
            if failure.mode == "stuck" and not locked_out[i]:
                bias = PlantModel.nominal(n).effectiveness(geom)[:, i] * \
                    geom.throttle_max[i] / scales
    return PlantModel(eff, bias)


def flown_model(setup: Setup, failure: Failure, model: str, theta_hat=None):
    """The plant model the software flies, and the engines it has locked out."""
    geom = engine_geometry(setup.vehicle)
    scales = reference_scales(setup.vehicle)
    n = geom.n
    if model == "nominal" or not failure.engine:
        return PlantModel.nominal(n), np.zeros(n, bool)
    if model == "true":
        truth = true_plant(n, geom, scales, failure, np.zeros(n, bool))
        theta = np.concatenate([truth.efficiency, truth.bias])
    elif model == "estimated":
        if theta_hat is None:
            raise ConfigError("--model estimated needs the estimate (--estimate FILE)")
        theta = np.asarray(theta_hat, float)
    else:
        raise ConfigError(f"--model {model}: must be one of {', '.join(MODELS)}")
    return adopted_plant(theta[:n], theta[n:], geom, scales,
                         setup.allocation.lockout_efficiency)


def allocation_gain(setup: Setup, op: OperatingPoint, failure: Failure, model: str,
                    theta_hat=None):
    """Trimmed allocation gain: d(true My, Mz) / d(commanded My, Mz), shape (2, 2).

    Returns (E, trimmed, lit): ``trimmed`` is False when no moment command holds the
    true vehicle's attitude within the throttle limits (a loss of control, not a margin).
    """
    v = setup.vehicle
    geom = engine_geometry(v)
    scales = reference_scales(v)
    plant, locked = flown_model(setup, failure, model, theta_hat)
    off = np.asarray(locked, bool).copy()
    if op.phase == "vertical":
        planned = np.zeros(geom.n, bool)
        planned[[e - 1 for e in v.engines_off_in_vertical]] = True
        off |= vertical_engine_off(plant, geom, scales, op.mass_kg, locked, planned) \
            if locked.any() else planned
    lit = ~off
    truth = true_plant(geom.n, geom, scales, failure, ~lit)
    lo = np.where(lit, geom.throttle_min, 0.0)
    hi = np.where(lit, geom.throttle_max, 0.0)
    q_model, b_model = plant.effectiveness(geom), plant.bias_vector(scales)
    q_true, b_true = truth.effectiveness(geom), truth.bias_vector(scales)
    a = setup.allocation

    def achieved(c):
        alloc = Allocator(backend=a.backend, scales=scales, weights=np.asarray(a.weights),
                          regularization=a.regularization)
        t = alloc.solve(q_model, c, lo, hi, bias=b_model).throttle
        t = np.clip(t, lo, hi)  # the engines clip what the allocator leaves out of range
        return q_true @ t + b_true

    # Trim: the moment command the integrators settle on to hold attitude.
    c = np.array([op.thrust_n, 0.0, 0.0])
    h = 1e-3 * scales[1]
    trimmed = False
    e = np.eye(2)
    for _ in range(30):
        m = achieved(c)[1:]
        e = np.column_stack([(achieved(c + d) - achieved(c - d))[1:] / (2 * h)
                             for d in (np.array([0, h, 0.0]), np.array([0, 0.0, h]))])
        if np.linalg.norm(m) < 1e-6 * scales[1]:
            trimmed = True
            break
        if abs(np.linalg.det(e)) < 1e-9:
            break
        c[1:] -= np.linalg.solve(e, m)
        if np.abs(c[1:]).max() > 100 * scales[1]:
            break
    return e, trimmed, lit


@dataclass(frozen=True)
class LoopSpec:
    """Dynamics around the gain: controller, sample-and-hold delay, engine lag."""

    gains: Gains
    delay_s: float
    engine_lag_s: float
    pade_order: int = 4

    @classmethod
    def from_setup(cls, setup: Setup, engine_lag_s: float | None = None) -> LoopSpec:
        lag = setup.vehicle.engine_lag_s if engine_lag_s is None else engine_lag_s
        if engine_lag_s is None and lag == 0.0:
            lag = ASSUMED_ENGINE_LAG_S
        delay = 0.5 / setup.control.fsw_hz + 0.5 / setup.imu_rate_hz
        return cls(Gains.from_config(setup.control), delay, lag)


def unit_loop(spec: LoopSpec) -> control.TransferFunction:
    """``A C P`` at unit gain [rad/rad]."""
    g = spec.gains
    c = control.tf([g.kd, g.kp, g.ki], [1.0, 0.0])
    p = control.tf([1.0], [1.0, 0.0, 0.0])
    num, den = control.pade(spec.delay_s, spec.pade_order)
    a = control.tf(num, den)
    if spec.engine_lag_s > 0:
        a = a * control.tf([1.0], [spec.engine_lag_s, 1.0])
    return a * c * p


def loops(spec: LoopSpec, gain_2x2, inertia_ratio: float = 1.0):
    """Pitch and yaw loops, each broken at its actuator input with the other closed.

    ``L_i = e_ii h - e_ij e_ji h^2 / (1 + e_jj h)``, built in state space (the transfer
    function algebra of the coupled form is numerically hopeless at this order). Their
    integrator modes cancel only to rounding, so judge stability by
    :func:`closed_loop`, not by the poles of ``feedback(L_i, 1)``.
    """
    h = control.ss(unit_loop(spec)) * inertia_ratio
    e = np.asarray(gain_2x2, float)
    out = []
    for i, j in ((0, 1), (1, 0)):
        li = h * e[i, i]
        if abs(e[i, j] * e[j, i]) > 1e-9:
            li = li - (e[i, j] * e[j, i]) * (h * control.feedback(h, e[j, j]))
        out.append(li)
    return tuple(out)


def closed_loop(spec: LoopSpec, gain_2x2, inertia_ratio: float = 1.0):
    """Both axes closed at once: attitude commands (2) to attitudes (2).

    The two axes have the same dynamics ``h`` (Iyy = Izz), so ``diag(h) E = E diag(h)``
    and the allocation gain may sit anywhere in the loop.
    """
    h = control.ss(unit_loop(spec)) * inertia_ratio
    g = control.append(h, h) * control.ss([], [], [], np.asarray(gain_2x2, float))
    return control.feedback(g, np.eye(2))


def margins(loop, stable: bool | None = None) -> dict:
    """Margins of a loop broken at the actuator input.

    The PID loop around a double integrator is conditionally stable (its phase starts at
    -270 deg), so it has two gain margins: ``gain_margin_db``, how much the gain may rise,
    and ``gain_reduction_margin_db``, how much it may fall (both positive when stable).
    Also: phase margin [deg], crossovers [rad/s], delay margin [s] (phase margin over
    gain crossover), and closed-loop stability
    (``stable``, if given, else from the poles of ``feedback(loop, 1)``).
    """
    if stable is None:
        stable = bool(np.all(np.real(control.poles(control.feedback(loop, 1))) < 0))
    if isinstance(loop, control.TransferFunction):
        gms, pms, _, wpcs, wgcs, _ = control.stability_margins(loop, returnall=True)
    else:
        # State-space loops (the coupled ones) go through their frequency response: the
        # polynomial route overflows at their order.
        gms, pms, wpcs, wgcs = _crossings(loop)
    up = [(g, w) for g, w in zip(gms, wpcs, strict=True) if g > 1.0]
    down = [(g, w) for g, w in zip(gms, wpcs, strict=True) if 0.0 < g < 1.0]
    gm_up, w_up = min(up) if up else (math.inf, math.nan)
    gm_down, w_down = max(down) if down else (0.0, math.nan)
    if len(pms):
        k = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[k]), float(wgcs[k])
    else:
        pm, wgc = math.inf, math.nan
    delay = math.radians(pm) / wgc if np.isfinite(pm) and wgc > 0 else math.inf
    return dict(gain_margin_db=20 * math.log10(gm_up) if np.isfinite(gm_up) else math.inf,
                gain_reduction_margin_db=-20 * math.log10(gm_down) if gm_down > 0
                else math.inf, phase_margin_deg=pm, phase_crossover_radps=float(w_up),
                low_phase_crossover_radps=float(w_down), gain_crossover_radps=wgc,
                delay_margin_s=float(delay), stable=stable)


def _refine(f, a: float, b: float, iters: int = 50) -> float:
    """Root of ``f`` between ``a`` and ``b`` (sign change), bisected in log frequency."""
    fa = f(a)
    for _ in range(iters):
        m = math.sqrt(a * b)
        fm = f(m)
        if (fm > 0) == (fa > 0):
            a, fa = m, fm
        else:
            b = m
    return math.sqrt(a * b)


def _crossings(loop, w_radps=None):
    """Gain margins, phase margins and their frequencies from the frequency response."""
    w = np.logspace(-3, 3, 3000) if w_radps is None else np.asarray(w_radps)
    resp = np.squeeze(loop.frequency_response(w).complex)

    def at(x):
        return complex(np.squeeze(loop(1j * x)))

    gms, wpcs, pms, wgcs = [], [], [], []
    im = resp.imag
    for k in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        if resp.real[k] < 0:  # crossing the negative real axis: a phase crossover
            wc = _refine(lambda x: at(x).imag, w[k], w[k + 1])
            gms.append(-1.0 / at(wc).real)
            wpcs.append(wc)
    mag = np.log(np.abs(resp))
    for k in np.nonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))[0]:
        wc = _refine(lambda x: math.log(abs(at(x))), w[k], w[k + 1])
        pms.append((math.degrees(np.angle(at(wc))) + 360.0) % 360.0 - 180.0)
        wgcs.append(wc)
    return np.array(gms), np.array(pms), np.array(wpcs), np.array(wgcs)


def bandwidth(closed, w_radps=None) -> float:
    """Lowest frequency [rad/s] where a closed loop's gain falls 3 dB below its DC gain."""
    w = np.logspace(-3, 3, 3000) if w_radps is None else np.asarray(w_radps)
    mag = np.abs(np.squeeze(closed.frequency_response(w).complex))
    below = np.nonzero(mag < mag[0] / math.sqrt(2.0))[0]
    if not below.size:
        return math.nan
    k = int(below[0])
    if k == 0:
        return float(w[0])
    # Interpolate the crossing in log-log.
    lm = np.log(mag[k - 1: k + 1])
    target = math.log(mag[0] / math.sqrt(2.0))
    f = (target - lm[0]) / (lm[1] - lm[0])
    return float(math.exp(math.log(w[k - 1]) + f * math.log(w[k] / w[k - 1])))


def step_metrics(closed, t_end_s: float = 15.0) -> dict:
    """Overshoot [%] and 2 % settling time [s] of a stable closed loop's step response."""
    if not np.all(np.real(control.poles(closed)) < 0):
        return dict(overshoot_pct=math.nan, settling_time_s=math.nan)
    info = control.step_info(closed, T=np.linspace(0, t_end_s, 3001),
                             SettlingTimeThreshold=0.02)
    return dict(overshoot_pct=float(info["Overshoot"]),
                settling_time_s=float(info["SettlingTime"]))


def analyse(setup: Setup, op: OperatingPoint, failure: Failure = Failure(),
            model: str = "nominal", theta_hat=None, engine_lag_s: float | None = None,
            mass_estimate_ratio: float = 1.0) -> dict:
    """Margins of both loops at one operating point (a JSON-able dict)."""
    spec = LoopSpec.from_setup(setup, engine_lag_s)
    e, trimmed, lit = allocation_gain(setup, op, failure, model, theta_hat)
    out = dict(time_s=op.time_s, phase=op.phase, mass_kg=op.mass_kg, model=model,
               failure_engine=failure.engine, failure_mode=failure.mode if failure.engine else "",
               trimmed=trimmed, lit_engines=[int(i) + 1 for i in np.nonzero(lit)[0]],
               allocation_gain=e.tolist(), delay_s=spec.delay_s,
               engine_lag_s=spec.engine_lag_s, gains=dict(kp=spec.gains.kp, ki=spec.gains.ki,
                                                          kd=spec.gains.kd))
    if not trimmed:
        out["pitch"] = out["yaw"] = dict(stable=False)
        return out
    cl = closed_loop(spec, e, mass_estimate_ratio)
    stable = bool(np.all(np.real(control.poles(cl)) < 0))
    for k, (name, loop) in enumerate(zip(("pitch", "yaw"), loops(spec, e, mass_estimate_ratio),
                                         strict=True)):
        out[name] = margins(loop, stable) | step_metrics(cl[k, k]) | dict(
            bandwidth_radps=bandwidth(cl[k, k]))
    return out


def meets_requirement(result: dict) -> bool:
    """Both loops trimmed, stable, and at least 6 dB / 45 deg."""
    if not result["trimmed"]:
        return False
    return all(result[ax]["stable"] and result[ax]["gain_margin_db"] >= REQUIRED_GM_DB
               and result[ax]["gain_reduction_margin_db"] >= REQUIRED_GM_DB
               and result[ax]["phase_margin_deg"] >= REQUIRED_PM_DEG for ax in ("pitch", "yaw"))


def plot(setup: Setup, result: dict, out_dir: Path, engine_lag_s=None) -> list[Path]:
    """Bode (with margins) and step-response PNGs of both loops."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = LoopSpec.from_setup(setup, engine_lag_s)
    lp, ly = loops(spec, np.asarray(result["allocation_gain"]))
    paths = []
    w = np.logspace(-2, 2.5, 600)
    plt.figure(figsize=(8, 6))
    control.bode_plot([lp, ly], w, label=["pitch", "yaw"], title="")
    text = "; ".join(f"{ax}: GM +{result[ax]['gain_margin_db']:.1f}/-"
                     f"{result[ax]['gain_reduction_margin_db']:.1f} dB, PM "
                     f"{result[ax]['phase_margin_deg']:.1f} deg at "
                     f"{result[ax]['gain_crossover_radps']:.2f} rad/s"
                     for ax in ("pitch", "yaw") if "phase_margin_deg" in result[ax])
    plt.suptitle(f"Loop at actuator input, t = {result['time_s']:g} s ({result['phase']}, "
                 f"model {result['model']})\n{text}", fontsize=8)
    paths.append(out_dir / "bode.png")
    plt.savefig(paths[-1], dpi=100)
    plt.close("all")
    fig, ax = plt.subplots(figsize=(7, 4))
    t = np.linspace(0, 10, 2001)
    cl = closed_loop(spec, np.asarray(result["allocation_gain"]))
    for k, name in enumerate(("pitch", "yaw")):
        resp = control.step_response(cl[k, k], t)
        ax.plot(resp.time, np.squeeze(resp.outputs), label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("attitude / command [-]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Closed-loop step response (linear)")
    paths.append(out_dir / "step.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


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
        row = dict(time_s=op.time_s, phase=op.phase, engine=f.engine,
                   mode=f.mode if f.engine else "", model=model, trimmed=r["trimmed"],
                   meets_6db_45deg=meets_requirement(r))
        for ax in ("pitch", "yaw"):
            for k in ("gain_margin_db", "gain_reduction_margin_db", "phase_margin_deg",
                      "gain_crossover_radps", "delay_margin_s"):
                row[f"{ax}_{k}"] = r[ax].get(k, math.nan)
        rows.append(row)

    from tqdm import tqdm

    todo = [(op, Failure(), "nominal") for op in pts]
    n = setup.vehicle.n_engines
    after = [op for op in pts if op.time_s >= failure_time_s]
    for mode in ("loss", "stuck", "partial"):
        for e in range(1, n + 1):
            f = Failure(e, mode)
            for op in after:
                todo += [(op, f, "nominal"), (op, f, "true")]
                if estimates and (e, mode) in estimates:
                    todo.append((op, f, "estimated"))
    for op, f, model in tqdm(todo, desc="margins", unit="point"):
        add(op, f, model, estimates[(f.engine, f.mode)] if model == "estimated" else None)
    return pd.DataFrame(rows)


def _read_estimates(path: Path) -> dict:
    """(engine, mode) -> theta_hat from a ``sim compare`` table (method 'ours')."""
    import pandas as pd

    df = pd.read_parquet(path)
    if "method" in df:
        df = df[df.method == "ours"]
    out = {}
    for _, r in df.iterrows():
        th = r.get("theta_hat")
        if isinstance(th, str) and th:
            out[(int(r.engine), str(r["mode"]))] = json.loads(th)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gnc.linear_analysis", description=(
        "Linear margins of the pitch and yaw attitude loops (gain, phase and delay margins, "
        "crossovers, bandwidth), nominal or after an engine failure."))
    p.add_argument("config", nargs="?", default=None, help="scenario TOML (default: built-in)")
    at = p.add_mutually_exclusive_group()
    at.add_argument("--time-s", type=float, default=None, help="trajectory time [s] (default 20)")
    at.add_argument("--phase", choices=PHASES, default=None,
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
                   help=f"engine lag [s] (default: the vehicle's, or {ASSUMED_ENGINE_LAG_S} "
                        "assumed if it has none)")
    p.add_argument("--sweep", action="store_true",
                   help="tabulate margins over the trajectory and the 24 failure cases")
    p.add_argument("--estimates", type=Path, default=None,
                   help="with --sweep: results.parquet of 'sim compare' for estimated models")
    p.add_argument("--out", type=Path, default=Path("out/linear"), help="output directory")
    a = p.parse_args(argv)
    try:
        setup = load_setup(a.config)
        failure = Failure.parse(a.failure)
        if failure.engine > setup.vehicle.n_engines:
            raise ConfigError(f"--failure engine={failure.engine}: must be in "
                              f"[1, {setup.vehicle.n_engines}]")
        history = None
        if a.history:
            import pandas as pd

            history = pd.read_parquet(a.history)
        a.out.mkdir(parents=True, exist_ok=True)
        if a.sweep:
            return _main_sweep(a, setup, history)
        t = a.time_s if a.time_s is not None else {"gravity-turn": 30.0, "vertical": 53.0,
                                                   None: 20.0}[a.phase]
        op = operating_points(setup, [t], history)[0]
        theta = None
        if a.model == "estimated":
            if not a.estimate:
                raise ConfigError("--model estimated needs --estimate summary.json")
            theta = json.loads(a.estimate.read_text()).get("theta_hat")
        result = analyse(setup, op, failure, a.model, theta, a.engine_lag_s)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"operating point: t = {op.time_s:g} s, {op.phase}, mass {op.mass_kg:.0f} kg "
          f"({'flown history' if history is not None else 'constant-throttle model'}); "
          f"model {a.model}; lit engines {result['lit_engines']}")
    print(f"delay {result['delay_s'] * 1e3:.1f} ms, engine lag {result['engine_lag_s']:g} s, "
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
        paths = plot(setup, result, a.out, a.engine_lag_s)
        for pth in paths:
            print(f"  plot    -> {pth}")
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
