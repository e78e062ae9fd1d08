"""Where the loops are linearised, and the allocation there seen as a gain.

Operating points come from a flown history or a constant-throttle model; the allocation
gain differentiates the flying allocator about the trim of the *true* plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gnc.allocation import Allocator
from gnc.config import (
    AllocationConfig,
    ConfigError,
    ControlConfig,
    FailureConfig,
    GuidanceConfig,
    VehicleConfig,
    build,
    read_toml,
)
from gnc.flight_software import adopted_plant, vertical_engine_off
from gnc.guidance import Phase
from gnc.planet import G0_MPS2, PlanetModel
from gnc.vehicle import PlantModel, engine_geometry, reference_scales

# The reference planet's site gravity and standard gravity (this analysis reads only the
# flight software's sections; the planet is the reference one, stated).
MARS_G_MPS2 = PlanetModel.mars().surface_gravity_mps2
MODELS = ("nominal", "true", "estimated")


@dataclass(frozen=True)
class Setup:
    """The flight-software config sections the analysis needs."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    allocation: AllocationConfig = field(default_factory=AllocationConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    imu_rate_hz: float = 100.0
    engine_lag_s: float = 0.0  # the scenario's [engine_dynamics] lag_s
    engine_delay_s: float = 0.0  # and its dead time delay_s
    # The lag the flight software compensates: adaptation.engine_model_lag_s if a number;
    # None for "estimate": the engines' lag, as identified at a failure.
    compensated_lag_s: float | None = None


def load_setup(path: str | Path | None = None) -> Setup:
    """The gnc sections of a scenario TOML (other sections are the simulation's)."""
    data = read_toml(path) if path else {}
    sections = {k: build(cls, data.get(k, {}), k) for k, cls in (
        ("vehicle", VehicleConfig), ("control", ControlConfig),
        ("allocation", AllocationConfig), ("guidance", GuidanceConfig))}
    sim = data.get("sim", {})
    if not isinstance(sim, dict):
        raise ConfigError("sim: expected a table")
    rate = sim.get("rate_hz", 100.0)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (
            100.0 <= rate <= 10000.0):
        # The simulation's own bounds (sim.config.SimConfig), restated: gnc cannot import
        # sim, and only the IMU rate matters here.
        raise ConfigError(f"sim.rate_hz = {rate!r} is out of range: must be in [100, 10000] Hz")
    ed = data.get("engine_dynamics", {})
    lag = ed.get("lag_s", 0.0) if isinstance(ed, dict) else None
    if isinstance(lag, bool) or not isinstance(lag, (int, float)) or not 0.0 <= lag <= 2.0:
        raise ConfigError(f"engine_dynamics.lag_s = {lag!r} is out of range: must be in "
                          "[0, 2] s")
    delay = ed.get("delay_s", 0.0)
    if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not 0.0 <= delay <= 1.0:
        raise ConfigError(f"engine_dynamics.delay_s = {delay!r} is out of range: must be in "
                          "[0, 1] s")
    ad = data.get("adaptation", {})
    model_lag = ad.get("engine_model_lag_s", "estimate") if isinstance(ad, dict) else None
    if model_lag == "estimate":
        compensated = None
    elif isinstance(model_lag, (int, float)) and not isinstance(model_lag, bool) and \
            0.0 <= model_lag <= 2.0:
        compensated = float(model_lag)
    else:
        raise ConfigError(f"adaptation.engine_model_lag_s = {model_lag!r}: must be "
                          "'estimate' or a number in [0, 2] s")
    return Setup(**sections, imu_rate_hz=float(rate), engine_lag_s=float(lag),
                 engine_delay_s=float(delay), compensated_lag_s=compensated)


@dataclass(frozen=True)
class OperatingPoint:
    """Where on the trajectory the loops are linearised."""

    time_s: float
    phase: Phase
    mass_kg: float
    thrust_n: float


def flight_end_s(setup: Setup, gt_throttle: float = 0.6, gate_time_s: float = 51.5) -> float:
    """End of the modelled flight [s]: the gate, then the vertical descent from the gate
    altitude at the descent speed (the model of :func:`operating_points`)."""
    g = setup.guidance
    return gate_time_s + g.gate_altitude_m / g.descent_speed_mps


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
            phase = Phase(int(np.asarray(history["phase"])[k]))
            pts.append(OperatingPoint(float(t[k]), phase, float(history["mass_kg"][k]),
                                      float(history["thrust_n"][k])))
        return pts
    thrust_gt = gt_throttle * float(geom.max_thrust_n.sum())
    mdot = thrust_gt / (v.isp_s * G0_MPS2)
    for ts in times_s:
        if ts < gate_time_s:
            pts.append(OperatingPoint(float(ts), Phase.GRAVITY_TURN, v.mass_kg - mdot * ts,
                                      thrust_gt))
        else:
            m_gate = v.mass_kg - mdot * gate_time_s
            m = m_gate - m_gate * MARS_G_MPS2 / (v.isp_s * G0_MPS2) * (ts - gate_time_s)
            pts.append(OperatingPoint(float(ts), Phase.VERTICAL_DESCENT, m, m * MARS_G_MPS2))
    return pts


def flown_model(setup: Setup, failure: FailureConfig, model: str, theta_hat=None):
    """The plant model the software flies, and the engines it has locked out."""
    geom = engine_geometry(setup.vehicle)
    scales = reference_scales(setup.vehicle)
    n = geom.n
    if model == "nominal" or not failure.engine:
        return PlantModel.nominal(n), np.zeros(n, bool)
    if model == "true":
        truth = PlantModel.after_failure(failure, geom, scales)
        theta = np.concatenate([truth.efficiency, truth.bias])
    elif model == "estimated":
        if theta_hat is None:
            raise ConfigError("--model estimated needs the estimate (--estimate FILE)")
        theta = np.asarray(theta_hat, float)
    else:
        raise ConfigError(f"--model {model}: must be one of {', '.join(MODELS)}")
    return adopted_plant(theta[:n], theta[n:], geom, scales,
                         setup.allocation.lockout_efficiency)


def allocation_gain(setup: Setup, op: OperatingPoint, failure: FailureConfig, model: str,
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
    if op.phase == Phase.VERTICAL_DESCENT:
        planned = np.zeros(geom.n, bool)
        planned[[e - 1 for e in v.engines_off_in_vertical]] = True
        off |= vertical_engine_off(plant, geom, scales, op.mass_kg, locked, planned,
                                   MARS_G_MPS2) if locked.any() else planned
    lit = ~off
    truth = PlantModel.after_failure(failure, geom, scales, ~lit)
    lo = np.where(lit, geom.throttle_min, 0.0)
    hi = np.where(lit, geom.throttle_max, 0.0)
    q_model, b_model = plant.effectiveness(geom), plant.bias_vector(scales)
    q_true, b_true = truth.effectiveness(geom), truth.bias_vector(scales)
    a = setup.allocation

    alloc = Allocator(backend=a.backend, scales=scales, weights=np.asarray(a.weights),
                      regularization=a.regularization)  # no rate limit: stateless here

    def achieved(c):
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
