"""Validated configuration: frozen dataclasses built from TOML tables.

Every field carries its allowed range and unit in ``dataclasses.field`` metadata, so one
validator (:func:`build`) serves every section and every error names the field, the bad
value and the allowed range. This module holds the machinery and the flight-software
sections (vehicle, engines, guidance, control, allocation, adaptation); ``sim.config``
adds the world's sections and assembles a whole scenario.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """An invalid configuration value. The message names the field and the allowed range."""


def param(default: Any = dataclasses.MISSING, *, lo: float | None = None,
          hi: float | None = None, lo_open: bool = False, unit: str = "",
          choices: tuple | None = None, length: int | None = None, doc: str = "") -> Any:
    """Declare a config field with its allowed range.

    Parameters
    ----------
    default
        Default value (tuples for sequences, so that dataclasses stay frozen and hashable).
    lo, hi
        Inclusive bounds on the value (or on every element of a sequence).
    lo_open
        If true the lower bound is exclusive (``value > lo``).
    unit
        Unit shown in error messages.
    choices
        Allowed values for a string field.
    length
        Required length of a sequence field.
    doc
        One-line description.
    """
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, unit=unit, choices=choices, length=length,
                doc=doc)
    return field(default=default, metadata=meta)


def _range_text(meta: dict) -> str:
    lo, hi, unit = meta["lo"], meta["hi"], meta["unit"]
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        left = "(" if meta["lo_open"] else "["
        return f"must be in {left}{lo:g}, {hi:g}]{u}"
    if lo is not None:
        return f"must be {'>' if meta['lo_open'] else '>='} {lo:g}{u}"
    if hi is not None:
        return f"must be <= {hi:g}{u}"
    return ""


def _check_number(name: str, value: Any, meta: dict, want_int: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} = {value!r}: expected a number")
    if want_int and not float(value).is_integer():
        raise ConfigError(f"{name} = {value!r}: expected a whole number")
    if not math.isfinite(value):
        raise ConfigError(f"{name} = {value!r}: must be finite")
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (value <= lo if meta.get("lo_open") else value < lo)) or (
        hi is not None and value > hi)
    if bad:
        raise ConfigError(f"{name} = {value!r} is out of range: {_range_text(meta)}")
    return int(value) if want_int else float(value)


def _convert(name: str, value: Any, tp: Any, meta: dict) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        if str in args and len(args) > 1:
            # A number or a keyword (``engine_model_lag_s = "estimate"``).
            if isinstance(value, str):
                return _convert(name, value, str, meta)
            return _convert(name, value, next(a for a in args if a is not str),
                            dict(meta, choices=None))
        return _convert(name, value, args[0], meta)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a table")
        return build(tp, value, name)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} = {value!r}: expected a list")
        if meta.get("length") is not None and len(value) != meta["length"]:
            raise ConfigError(f"{name}: expected {meta['length']} values, got {len(value)}")
        inner = args[0]
        return tuple(_convert(f"{name}[{i}]", v, inner, meta) for i, v in enumerate(value))
    if tp is float:
        return _check_number(name, value, meta, want_int=False)
    if tp is int:
        return _check_number(name, value, meta, want_int=True)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r}: expected true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r}: expected a string")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{name} = {value!r}: must be one of {', '.join(choices)}")
        return value
    return value


# Keys that moved, so that an old scenario file gets a pointer rather than "unknown key".
MOVED_KEYS = {"vehicle.engine_lag_s": "engine_dynamics.lag_s (engine dynamics are the "
                                      "world's; the flight software's belief is "
                                      "adaptation.engine_model_lag_s)"}


def build(cls: type, data: dict | None, section: str) -> Any:
    """Build and validate a config dataclass from a TOML table.

    Parameters
    ----------
    cls
        A frozen dataclass whose fields were declared with :func:`param`.
    data
        The table (unknown keys are an error).
    section
        Dotted name of the table, used in error messages.

    Raises
    ------
    ConfigError
        On an unknown key, a wrong type or a value outside its range.
    """
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    prefix = f"{section}." if section else ""
    unknown = sorted(set(data) - set(fields))
    if unknown:
        moved = MOVED_KEYS.get(f"{prefix}{unknown[0]}")
        if moved:
            raise ConfigError(f"{prefix}{unknown[0]}: moved to {moved}")
        what = "section" if not section else "key"
        raise ConfigError(f"{prefix}{unknown[0]}: unknown {what} (allowed: "
                          f"{', '.join(sorted(fields))})")
    kwargs = {}
    for key, value in data.items():
        kwargs[key] = _convert(f"{prefix}{key}", value, hints[key], dict(fields[key].metadata))
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(section)
    return obj


def to_dict(obj: Any) -> Any:
    """Turn a config dataclass tree back into TOML-able plain data (``None`` dropped)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if getattr(obj, f.name) is not None}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def read_toml(path: str | Path) -> dict:
    """Read a TOML file, turning syntax errors into a one-line :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}); TOML files must be "
                          "UTF-8") from None
    except OSError as exc:
        raise ConfigError(f"config file {path}: cannot be read ({exc.strerror or exc})") from None


# ----------------------------------------------------------------------------------------
# Flight-software sections. Values are the reference vehicle of the issue tracker; the
# paper gives no geometry or inertia, so those are assumptions (see configs/nominal.toml).


def _ring(n: int = 8, radius_m: float = 2.5, x_m: float = -3.0,
          start_deg: float = 22.5) -> tuple:
    """Engine positions on a ring, engine i at start + 360/n (i-1) from body +y to +z."""
    out = []
    for i in range(n):
        a = math.radians(start_deg + 360.0 / n * i)
        out.append(EngineConfig(position_m=(x_m, round(radius_m * math.cos(a), 6),
                                             round(radius_m * math.sin(a), 6))))
    return tuple(out)


@dataclass(frozen=True)
class EngineConfig:
    """One fixed engine. Unset values fall back to the ``[vehicle]`` ones."""

    position_m: tuple[float, ...] = param((-3.0, 0.0, 0.0), length=3, lo=-100.0, hi=100.0,
                                          unit="m", doc="nozzle position from the CoM, body axes")
    direction: tuple[float, ...] = param((1.0, 0.0, 0.0), length=3, lo=-1.0, hi=1.0,
                                         doc="thrust direction on the vehicle, body axes")
    max_thrust_n: float | None = param(None, lo=0.0, lo_open=True, hi=1e8, unit="N")
    isp_s: float | None = param(None, lo=0.0, lo_open=True, hi=1e4, unit="s")
    throttle_min: float | None = param(None, lo=0.0, hi=1.0)
    throttle_max: float | None = param(None, lo=0.0, hi=1.0, lo_open=True)

    def validate(self, section: str) -> None:
        norm = math.sqrt(sum(c * c for c in self.direction))
        if abs(norm - 1.0) > 1e-6:
            raise ConfigError(f"{section}.direction = {list(self.direction)}: must be a unit "
                              f"vector (norm is {norm:.6g})")
        if (self.throttle_min is not None and self.throttle_max is not None
                and self.throttle_min > self.throttle_max):
            raise ConfigError(f"{section}.throttle_min = {self.throttle_min} is above "
                              f"throttle_max = {self.throttle_max}")


@dataclass(frozen=True)
class VehicleConfig:
    """The lander: mass properties, engines, IMU placement."""

    mass_kg: float = param(46400.0, lo=0.0, lo_open=True, hi=1e7, unit="kg")
    propellant_kg: float = param(9500.0, lo=0.0, unit="kg")
    isp_s: float = param(360.0, lo=0.0, lo_open=True, hi=1e4, unit="s")
    engine_max_thrust_n: float = param(100e3, lo=0.0, lo_open=True, hi=1e8, unit="N")
    throttle_min: float = param(0.2, lo=0.0, hi=1.0, doc="lowest throttle of a lit engine")
    throttle_max: float = param(1.0, lo=0.0, hi=1.0, lo_open=True)
    nozzle_diameter_m: float = param(1.0, lo=0.0, lo_open=True, hi=50.0, unit="m")
    inertia_full_kgm2: tuple[float, ...] = param((2.9e5, 3.6e5, 3.6e5), length=3, lo=0.0,
                                                 lo_open=True, hi=1e12, unit="kg m^2")
    imu_position_m: tuple[float, ...] = param((0.5, 0.2, -0.1), length=3, lo=-50, hi=50,
                                              unit="m")
    engines_off_in_vertical: tuple[int, ...] = param((2, 3, 6, 7), lo=1, hi=64,
                                                     doc="engines shut at the VD gate")
    engines: tuple[EngineConfig, ...] = field(default_factory=_ring)

    def validate(self, section: str) -> None:
        if self.propellant_kg >= self.mass_kg:
            raise ConfigError(f"{section}.propellant_kg = {self.propellant_kg:g} must be "
                              f"below mass_kg = {self.mass_kg:g}")
        if self.throttle_min > self.throttle_max:
            raise ConfigError(f"{section}.throttle_min = {self.throttle_min} is above "
                              f"throttle_max = {self.throttle_max}")
        n = len(self.engines)
        if n < 3:
            raise ConfigError(f"{section}.engines: {n} engines given, at least 3 are needed "
                              "to control force, pitch and yaw")
        for e in self.engines_off_in_vertical:
            if e > n:
                raise ConfigError(f"{section}.engines_off_in_vertical: engine {e} does not "
                                  f"exist (engines are numbered 1..{n})")
        if len(self.engines_off_in_vertical) >= n - 2:
            raise ConfigError(f"{section}.engines_off_in_vertical: leaves fewer than 3 lit "
                              "engines")
        self._check_controllable(section)

    def _check_controllable(self, section: str) -> None:
        """Thrust, pitch and yaw must each be reachable: the rows [d_x, (r x d)_y,
        (r x d)_z] of the engines must span three dimensions (engines all at one point,
        or all on the thrust axis, leave pitch or yaw uncontrollable)."""
        import numpy as np

        pos = np.array([e.position_m for e in self.engines], float)
        d = np.array([e.direction for e in self.engines], float)
        mom = np.cross(pos, d)
        arms = np.vstack([d[:, 0], mom[:, 1], mom[:, 2]])
        sv = np.linalg.svd(arms, compute_uv=False)
        if sv[-1] <= 1e-6 * max(sv[0], 1e-12):
            lost = "force" if np.allclose(arms[0], 0) else (
                "pitch" if np.allclose(arms[1], 0) else "yaw" if np.allclose(arms[2], 0)
                else "pitch and yaw together")
            raise ConfigError(f"{section}.engines: the positions and directions leave "
                              f"{lost} uncontrollable (the engines' [Fx, My, Mz] per unit "
                              "thrust span fewer than 3 dimensions)")

    @property
    def n_engines(self) -> int:
        return len(self.engines)

    def engine_value(self, i: int, key: str) -> float:
        """Value of ``key`` for engine index ``i`` (0-based), with the vehicle default."""
        v = getattr(self.engines[i], key)
        if v is not None:
            return v
        return getattr(self, {"max_thrust_n": "engine_max_thrust_n"}.get(key, key))


@dataclass(frozen=True)
class GuidanceConfig:
    """Gravity turn to the vertical-descent gate, then constant-rate vertical descent."""

    gate_altitude_m: float = param(12.5, lo=0.0, lo_open=True, unit="m")
    gate_speed_mps: float = param(2.5, lo=0.0, lo_open=True, unit="m/s")
    descent_speed_mps: float = param(2.5, lo=0.0, lo_open=True, unit="m/s")
    gt_throttle_min: float = param(0.2, lo=0.0, hi=1.0,
                                   doc="lowest mean throttle guidance may ask for")
    gt_throttle_max: float = param(0.8, lo=0.0, hi=1.0,
                                   doc="highest mean throttle (room left for control)")
    gt_throttle_short_max: float = param(
        1.0, lo=0.0, hi=1.0,
        doc="highest mean throttle of a turn short of thrust: when even gt_throttle_max "
            "reaches the gate fast (two engines lost in the turn), the turn spends control "
            "room to brake, up to this and never above its lit set's balanced share "
            "(0 = off: the ceiling stays gt_throttle_max)")
    gt_short_plan: bool = param(
        True, doc="a turn short of thrust even at gt_throttle_short_max (and at its "
                  "ceiling, with that off) flies the braking planned to the gate velocity as "
                  "a second-order cone program (gnc.braking_plan), planned again at each "
                  "update, instead of thrust against the velocity (false = off)")
    gt_turn_set: bool = param(
        True, doc="the turn flies the healthy engines less up to two of them when those "
                  "steer at least 10 % more thrust (two engines lost side by side: four of "
                  "the six, 391 kN against 335; gnc.feasibility.most_thrust_set), chosen "
                  "from the model at every change (false = every healthy engine lit)")
    update_hz: float = param(2.0, lo=0.1, hi=100.0, unit="Hz",
                             doc="rate of the gravity-turn throttle prediction")
    crossrange_pos_gain: float = param(0.01, lo=0.0, unit="1/s^2")
    crossrange_vel_gain: float = param(0.2, lo=0.0, unit="1/s")
    crossrange_tilt_max_deg: float = param(5.0, lo=0.0, hi=30.0, unit="deg")
    vd_high_decel_mps2: float = param(
        1.0, lo=0.0, hi=5.0, unit="m/s^2",
        doc="a vertical descent begun above the gate altitude (a hover that braked the "
            "speed across, a stall, a climb out of either) sinks at the speed from which "
            "this deceleration ends at descent_speed_mps at the gate altitude, at most "
            "vd_high_speed_max_mps, instead of descent_speed_mps all the way: four engines "
            "left after two neighbours are lost climbed to 93 m with 1.3 t of propellant, "
            "which lasted 35 s, and 2.5 m/s from there needs 37 (0 = off: "
            "descent_speed_mps from any height)")
    vd_high_speed_max_mps: float = param(10.0, lo=0.0, hi=50.0, lo_open=True, unit="m/s",
                                         doc="fastest sink of that descent")
    vd_set_at_gate: bool = param(
        True,
        doc="entering the vertical descent, a lit set that cannot hover at the mass then "
            "(chosen at a failure for a guess of the gate mass) is chosen again at that "
            "mass, a smaller set too (down to three engines) when no set of its size "
            "hovers: six engines less two, after a braking of 50 s, reached the gate "
            "lighter than guessed, on four whose least balanced thrust was above the "
            "weight, climbed 35 m and ran out of propellant (false = off)")
    vd_velocity_gain: float = param(1.0, lo=0.0, lo_open=True, unit="1/s")
    vd_tilt_max_deg: float = param(4.0, lo=0.0, hi=30.0, unit="deg")
    vd_accel_trim_time_s: float = param(
        0.7, lo=0.0, hi=10.0, unit="s",
        doc="time constant of the vertical descent's acceleration trim: the gap between "
            "the vertical acceleration asked and the one navigated (a thrust-model or mass "
            "error) is filtered and added to the command, so the proportional velocity "
            "loop does not carry it as a steady speed error (0 = off)")
    vd_floor_ratio: float = param(
        1.1, lo=0.0, hi=2.0,
        doc="the vertical descent asks for no less thrust than this multiple of its lit "
            "set's least balanced thrust (and never more than halfway from that to the "
            "weight): below it every engine sits at its floor and no pitch or yaw moment "
            "is left to steer with (0 = off)")
    gt_ceiling_trim_time_s: float = param(
        1.0, lo=0.0, hi=30.0, unit="s",
        doc="time constant of the gravity turn's ceiling trim: near its ceiling the turn's "
            "balanced thrust is worked out with the pitch and yaw moment the attitude loop "
            "holds (filtered over this time) instead of zero, the model's error as the "
            "loop finds it (gnc.held_moment; 0 = off)")
    gt_thrust_trim_time_s: float = param(
        1.0, lo=0.0, hi=30.0, unit="s",
        doc="time constant of the gravity turn's thrust trim: the axial acceleration the "
            "accelerometer reads over the one the model gives for the throttles flown, "
            "filtered, scales the model's thrust in the turn's predictor (gnc.thrust_trim; "
            "0 = off)")

    def validate(self, section: str) -> None:
        if self.gt_throttle_min > self.gt_throttle_max:
            raise ConfigError(f"{section}.gt_throttle_min = {self.gt_throttle_min} is above "
                              f"gt_throttle_max = {self.gt_throttle_max}")
        if 0.0 < self.gt_throttle_short_max < self.gt_throttle_max:
            raise ConfigError(f"{section}.gt_throttle_short_max = "
                              f"{self.gt_throttle_short_max} is below gt_throttle_max = "
                              f"{self.gt_throttle_max}: must be 0 (off) or in "
                              f"[{self.gt_throttle_max}, 1]")


@dataclass(frozen=True)
class ControlConfig:
    """Pitch and yaw attitude control (PID on the thrust-axis pointing error)."""

    natural_frequency_radps: float = param(2.0, lo=0.0, lo_open=True, hi=50.0, unit="rad/s")
    damping: float = param(0.8, lo=0.0, lo_open=True, hi=5.0)
    integral_ratio: float = param(0.2, lo=0.0, hi=2.0,
                                  doc="integral zero as a fraction of the natural frequency")
    reset_integrator_at_gate: bool = param(True)
    fsw_hz: float = param(50.0, lo=1.0, hi=1000.0, unit="Hz",
                          doc="rate of navigation-to-allocation flight software")
    lead_ratio: float = param(0.25, lo=0.05, hi=1.0,
                              doc="lag compensation (tau s + 1) / (ratio tau s + 1) on the "
                                  "attitude command for the engine lag tau the flight "
                                  "software knows (1 = none)")
    vd_natural_frequency_radps: float = param(
        1.75, lo=0.0, lo_open=True, hi=50.0, unit="rad/s",
        doc="the loop's natural frequency from the vertical-descent gate on, where four "
            "engines near the bottom of their range fly it: the bandwidth they can follow "
            "(damping and integral ratio as above)")


FAILURE_MODES = ("loss", "stuck", "partial")


@dataclass(frozen=True)
class FailureConfig:
    """One engine failure, the scenario's ``[failure]``: the one description of a failure.

    The simulation applies it in time (the truth, ``sim.engines``); the flight software's
    design knowledge of what each mode does to the plant is
    :meth:`gnc.vehicle.PlantModel.after_failure`. ``engine = 0`` is no failure.
    Modes: ``loss`` (no thrust), ``stuck`` (full thrust whatever the command), ``partial``
    (``efficiency`` of the commanded thrust).
    """

    engine: int = param(0, lo=0, hi=64, doc="1-based engine number, 0 = none")
    mode: str = param("loss", choices=FAILURE_MODES)
    efficiency: float = param(0.5, lo=0.0, hi=1.0, doc="thrust fraction for 'partial'")
    time_s: float = param(20.0, lo=0.0, hi=1e5, unit="s", doc="onset time")
    can_shut_down: bool = param(True, doc="a stuck engine can still be closed by lockout")

    @classmethod
    def parse(cls, text: str | None) -> FailureConfig:
        """``engine=3,mode=loss`` (``efficiency=0.5`` for partial)."""
        if not text:
            return cls()
        kv = {}
        for part in text.split(","):
            key, sep, value = part.partition("=")
            key = key.strip()
            if not sep or key not in ("engine", "mode", "efficiency"):
                raise ConfigError(f"--failure {part!r}: expected key=value with key engine, "
                                  "mode or efficiency (e.g. engine=3,mode=loss)")
            kv[key] = value.strip()
        try:
            engine = int(kv.get("engine", "0"))
        except ValueError:
            raise ConfigError(f"--failure engine={kv['engine']}: expected a whole number "
                              ">= 1") from None
        if engine < 1:
            raise ConfigError(f"--failure engine={engine}: must be >= 1 (engines are "
                              "numbered from 1)")
        try:
            eff = float(kv.get("efficiency", "0.5"))
        except ValueError:
            eff = math.nan
        if not 0.0 <= eff <= 1.0:
            raise ConfigError(f"--failure efficiency={kv.get('efficiency')}: must be in "
                              "[0, 1]")
        mode = kv.get("mode", "loss")
        if mode not in FAILURE_MODES:
            raise ConfigError(f"--failure mode={mode}: must be one of {', '.join(FAILURE_MODES)}")
        return cls(engine=engine, mode=mode, efficiency=eff)




@dataclass(frozen=True)
class DetectionConfig:
    """On-board failure detection (``gnc.detection``).

    ``residual``: a CUSUM per engine and direction on the IMU residual against the plant
    model, its threshold from ``false_alarm_rate_per_s`` and the IMU's datasheet noise
    (``*_noise_*``; unset: the scenario's IMU figures, which the harness hands over).
    ``oracle``: the paper's assumption, the failure announced at its onset.
    """

    method: str = param("residual", choices=("residual", "oracle"))
    false_alarm_rate_per_s: float = param(1e-6, lo=0.0, lo_open=True, hi=1.0, unit="1/s",
                                          doc="design false-alarm rate of the whole test")
    min_thrust_change: float = param(0.3, lo=0.05, hi=1.0,
                                     doc="loss the test is tuned for, fraction of the "
                                         "engine's throttle (the stuck side: the room to "
                                         "full thrust, at least this)")
    model_sigma_moment: float = param(0.02, lo=0.0, hi=1.0,
                                      doc="model-form error allowance of the non-dimensional "
                                          "moments (1-sigma, per sample)")
    model_sigma_force: float = param(0.02, lo=0.0, hi=1.0,
                                     doc="the same for the force (used to isolate)")
    accel_noise_mps2_rthz: float | None = param(None, lo=0.0, unit="m/s^2/sqrt(Hz)",
                                                doc="datasheet noise density; unset: the IMU's")
    gyro_noise_radps_rthz: float | None = param(None, lo=0.0, unit="rad/s/sqrt(Hz)",
                                                doc="datasheet noise density; unset: the IMU's")
    lag_allowance_s: float = param(0.15, lo=0.0, hi=1.0, unit="s",
                                   doc="engine lags up to this are not failures: the part of "
                                       "the residual such a lag explains is not tested")
    baseline_time_s: float = param(
        3.0, lo=0.0, hi=1000.0, unit="s",
        doc="the moment residual's slowly varying mean (an adapted model's own error) is "
            "tracked with this time constant and left out of the test; a failure, a step, "
            "is found long before it moves (0: none)")
    isolation_samples: int = param(3, lo=1, hi=100,
                                   doc="IMU samples averaged after an alarm to name the "
                                       "engine and mode")
    monitor_only: bool = param(False, doc="record detections but do not act on them (the "
                                          "detection study's false-alarm and delay runs)")
    holdoff_s: float = param(0.5, lo=0.0, hi=10.0, unit="s",
                             doc="no test for this long after start, a phase change or a "
                                 "model update (transients the model does not hold)")


@dataclass(frozen=True)
class AllocationConfig:
    """Control allocation: which backend, and the QP's weights."""

    backend: str = param("pinv", doc="registered backend name (see gnc.allocation)")
    weights: tuple[float, ...] = param((1.0, 10.0, 10.0), length=3, lo=0.0, lo_open=True,
                                       doc="row weights on scaled [Fx, My, Mz]")
    vd_weights: tuple[float, ...] = param(
        (10.0, 10.0, 10.0), length=3, lo=0.0, lo_open=True,
        doc="the same in vertical descent, where the thrust is the descent-rate control: "
            "attitude-first weights there turn a saturated pitch transient into surplus "
            "thrust and the vehicle climbs")
    braking_weights: tuple[float, ...] = param(
        (10.0, 10.0, 10.0), length=3, lo=0.0, lo_open=True,
        doc="the same while a planned braking flies (guidance.gt_short_plan): thrust "
            "weighted as the moments, as in the descent; the turn's attitude-first weights "
            "gave the moment to turn upright at the end of a hover that braked across with "
            "thrust the plan had not asked for, 240 kN where 156 kN held the weight, and "
            "the vehicle climbed 80 m into its descent (the turn's weights: off)")
    leg_weights: tuple[float, ...] = param(
        (20.0, 10.0, 10.0), length=3, lo=0.0, lo_open=True,
        doc="the same in a terminal burn's last leg (an engine stuck that cannot shut): "
            "thrust first, since its engines steer at their thrust floor and the speed "
            "they lose to steering cannot be made up (below the floor-thrust braking "
            "curve the vehicle stops above the ground)")
    regularization: float = param(1e-6, lo=0.0, hi=1.0, doc="eps on ||t - t_pref||^2")
    rate_limit_per_s: float = param(0.0, lo=0.0, unit="1/s",
                                    doc="throttle rate limit; 0 switches it off")
    lockout_efficiency: float = param(0.3, lo=0.0, hi=1.0,
                                      doc="engines estimated below this are locked out")

    def validate(self, section: str) -> None:
        from gnc.allocation import BACKEND_NAMES

        if self.backend not in BACKEND_NAMES:
            raise ConfigError(f"{section}.backend = {self.backend!r}: must be one of "
                              f"{', '.join(sorted(BACKEND_NAMES))}")



@dataclass(frozen=True)
class NavigationConfig:
    """The navigator (``gnc.navigation``, ``gnc.eskf``).

    ``strapdown``: the paper's IMU-only propagator from the known initial state (it ignores
    the radar). ``eskf``: an error-state Kalman filter on position, velocity, attitude,
    accelerometer and gyro biases (and the altimeter's bias), propagated by the same
    strapdown mechanisation and updated by the radar altimeter and Doppler velocimeter of
    ``[radar]`` when their beams are valid. The initial uncertainty is the filter's prior;
    with ``draw_initial_error`` the initial estimate is drawn from it (with ``seed``)
    instead of being the truth.
    """

    filter: str = param("strapdown", choices=("strapdown", "eskf"))
    initial_position_sigma_m: float = param(1.0, lo=0.0, lo_open=True, hi=1e5, unit="m",
                                            doc="1-sigma per axis")
    initial_velocity_sigma_mps: float = param(0.1, lo=0.0, lo_open=True, hi=1e3,
                                              unit="m/s", doc="1-sigma per axis")
    initial_attitude_sigma_deg: float = param(0.05, lo=0.0, lo_open=True, hi=30.0,
                                              unit="deg", doc="1-sigma per axis")
    draw_initial_error: bool = param(False, doc="start from an estimate drawn from the "
                                                "initial uncertainty (studies), not the truth")
    seed: int = param(0, lo=0, doc="seed of the initial-error draw")
    accel_bias_walk_mps2_rts: float | None = param(
        None, lo=0.0, hi=1.0, unit="m/s^2/sqrt(s)",
        doc="accelerometer bias random walk of the filter model; unset: the scale-factor "
            "error at 10 m/s^2 spread over a minute")
    gyro_bias_walk_radps_rts: float | None = param(
        None, lo=0.0, hi=1.0, unit="rad/s/sqrt(s)",
        doc="the same for the gyro (scale factor at 0.1 rad/s)")
    innovation_gate: float = param(25.0, lo=1.0, hi=1e6,
                                   doc="a beam whose normalised innovation squared exceeds "
                                       "this is refused (an outlier)")
