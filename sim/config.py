"""The scenario: one validated, frozen config object per run, loaded from TOML.

``load_scenario()`` with no file gives the built-in defaults, which are the reference
vehicle and trajectory of ``configs/nominal.toml`` (a test keeps the two identical).
``--set section.key=value`` overrides any key; ``vehicle.engines.N.key`` addresses engine N
(1-based).
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gnc.adaptation import AdaptationConfig
from gnc.config import (
    AllocationConfig,
    ConfigError,
    ControlConfig,
    DetectionConfig,
    FailureConfig,
    GuidanceConfig,
    NavigationConfig,
    VehicleConfig,
    build,
    param,
    read_toml,
    to_dict,
)
from gnc.planet import (
    G0_MPS2,
    MARS_J2,
    MARS_MU_M3PS2,
    MARS_RADIUS_M,
    MARS_ROTATION_RADPS,
)


@dataclass(frozen=True)
class PlanetConfig:
    """Mars: gravity with J2, uniform rotation about the inertial +z axis."""

    mu_m3ps2: float = param(MARS_MU_M3PS2, lo=0.0, lo_open=True, unit="m^3/s^2")
    radius_m: float = param(MARS_RADIUS_M, lo=0.0, lo_open=True, unit="m",
                            doc="equatorial radius, also the reference sphere for altitude")
    j2: float = param(MARS_J2, lo=-0.1, hi=0.1)
    rotation_radps: float = param(MARS_ROTATION_RADPS, lo=-1e-2, hi=1e-2, unit="rad/s")
    g0_mps2: float = param(G0_MPS2, lo=0.0, lo_open=True, unit="m/s^2",
                           doc="standard gravity for Isp")


@dataclass(frozen=True)
class InitialConfig:
    """Initial state, planet-relative, thrust axis against the velocity."""

    altitude_m: float = param(3559.0, lo=0.0, hi=2e5, unit="m", doc="above the reference sphere")
    speed_mps: float = param(471.0, lo=0.0, lo_open=True, hi=1e4, unit="m/s")
    flight_path_angle_deg: float = param(-19.9, lo=-90.0, hi=0.0, unit="deg")
    latitude_deg: float = param(0.0, lo=-90.0, hi=90.0, unit="deg")
    longitude_deg: float = param(0.0, lo=-180.0, hi=360.0, unit="deg")
    azimuth_deg: float = param(90.0, lo=-360.0, hi=360.0, unit="deg",
                               doc="heading of the velocity, clockwise from north")


@dataclass(frozen=True)
class SiteConfig:
    """The landing site."""

    elevation_m: float = param(-2341.0, lo=-20000.0, hi=30000.0, unit="m",
                               doc="above the reference sphere")


@dataclass(frozen=True)
class ImuConfig:
    """IMU error model. ``None`` takes the preset's value; biases and scale factors are
    1-sigma values from which each axis's constant error is drawn with ``seed``."""

    preset: str = param("perfect", choices=("perfect", "hg9900", "mimu", "ln200"))
    accel_noise_mps2_rthz: float | None = param(None, lo=0.0, unit="m/s^2/sqrt(Hz)")
    accel_bias_mps2: float | None = param(None, lo=0.0, unit="m/s^2")
    accel_scale_factor_ppm: float | None = param(None, lo=0.0, hi=1e5, unit="ppm")
    gyro_noise_radps_rthz: float | None = param(None, lo=0.0, unit="rad/s/sqrt(Hz)")
    gyro_bias_radps: float | None = param(None, lo=0.0, unit="rad/s")
    gyro_scale_factor_ppm: float | None = param(None, lo=0.0, hi=1e5, unit="ppm")
    seed: int = param(0, lo=0)


RADAR_PRESET_KEYS = (
    "altimeter_noise_fraction", "altimeter_noise_floor_m", "altimeter_bias_m",
    "altimeter_rate_hz", "altimeter_max_range_m", "altimeter_max_off_nadir_deg",
    "velocimeter_noise_fraction", "velocimeter_noise_floor_mps", "velocimeter_bias_mps",
    "velocimeter_rate_hz", "velocimeter_max_range_m", "velocimeter_min_range_m",
    "velocimeter_max_off_nadir_deg")


@dataclass(frozen=True)
class RadarConfig:
    """The landing radar (truth, ``sim.radar``): an altimeter and a Doppler velocimeter.

    Each beam is a body-axis direction; the altimeter measures the slant range along its
    beams to the ground (the sphere through the site), the velocimeter the sensor's
    ground-relative velocity along its beams. A beam is valid below its maximum range and
    off-nadir angle (and, for the velocimeter, beyond a minimum range). ``None`` takes the
    preset's value (``sim/data/radar_presets.toml``, with sources); the constant errors of
    a unit are drawn with ``seed``. The flight software knows the same figures as a
    datasheet (not the draw). The radar is simulated only for a navigator that uses it.
    """

    enabled: bool = param(True, doc="the reference vehicle carries it")
    preset: str = param("msl_tds", choices=("msl_tds", "fine"))
    seed: int = param(0, lo=0)
    position_m: tuple[float, ...] = param((-3.0, 0.0, 0.0), length=3, lo=-100.0, hi=100.0,
                                          unit="m", doc="antenna from the CoM, body axes")
    altimeter_beams: tuple[tuple[float, ...], ...] = param(
        ((-1.0, 0.0, 0.0), (-0.866, 0.0, 0.5), (-0.866, 0.0, -0.5)), lo=-1.0, hi=1.0,
        doc="body-axis beam directions (normalised on load)")
    velocimeter_beams: tuple[tuple[float, ...], ...] = param(
        ((-0.940, 0.342, 0.0), (-0.940, -0.342, 0.0), (-0.766, 0.0, 0.643),
         (-0.766, 0.0, -0.643)), lo=-1.0, hi=1.0,
        doc="body-axis beam directions (normalised on load)")
    altimeter_noise_fraction: float | None = param(None, lo=0.0, hi=0.5)
    altimeter_noise_floor_m: float | None = param(None, lo=0.0, hi=100.0, unit="m")
    altimeter_bias_m: float | None = param(None, lo=0.0, hi=100.0, unit="m")
    altimeter_rate_hz: float | None = param(None, lo=0.1, hi=100.0, unit="Hz")
    altimeter_max_range_m: float | None = param(None, lo=1.0, hi=1e5, unit="m")
    altimeter_max_off_nadir_deg: float | None = param(None, lo=0.0, hi=89.0, unit="deg")
    velocimeter_noise_fraction: float | None = param(None, lo=0.0, hi=0.5)
    velocimeter_noise_floor_mps: float | None = param(None, lo=0.0, hi=100.0, unit="m/s")
    velocimeter_bias_mps: float | None = param(None, lo=0.0, hi=10.0, unit="m/s")
    velocimeter_rate_hz: float | None = param(None, lo=0.1, hi=100.0, unit="Hz")
    velocimeter_max_range_m: float | None = param(None, lo=1.0, hi=1e5, unit="m")
    velocimeter_min_range_m: float | None = param(None, lo=0.0, hi=1e3, unit="m")
    velocimeter_max_off_nadir_deg: float | None = param(None, lo=0.0, hi=89.0, unit="deg")

    def validate(self, section: str) -> None:
        for key in ("altimeter_beams", "velocimeter_beams"):
            beams = getattr(self, key)
            if not beams:
                raise ConfigError(f"{section}.{key}: give at least one beam")
            for i, b in enumerate(beams):
                if len(b) != 3 or math.hypot(*b) < 1e-6:
                    raise ConfigError(f"{section}.{key}[{i}] = {list(b)}: expected a non-zero "
                                      "body-axis 3-vector")

    def figures(self) -> dict:
        """The preset's figures with explicit overrides (SI; angles in degrees)."""
        values = dict(radar_presets()[self.preset])
        for key in RADAR_PRESET_KEYS:
            v = getattr(self, key)
            if v is not None:
                values[key] = v
        return values


@functools.cache
def radar_presets() -> dict[str, dict[str, float]]:
    """Radar presets (``sim/data/radar_presets.toml``), checked to carry every figure."""
    raw = tomllib.loads((Path(__file__).parent / "data" / "radar_presets.toml").read_text())
    for name, p in raw.items():
        missing = set(RADAR_PRESET_KEYS) - set(p)
        if missing:
            raise ConfigError(f"radar preset {name!r} lacks {', '.join(sorted(missing))}")
    return {name: {k: float(v) for k, v in p.items()} for name, p in raw.items()}


@dataclass(frozen=True)
class EngineDynamicsConfig:
    """The real engines between command and thrust (truth): dead time, slew limit and a
    first-order lag, in that order, for every engine, failed or not. All 0 is the paper."""

    lag_s: float = param(0.0, lo=0.0, hi=2.0, unit="s", doc="first-order time constant")
    delay_s: float = param(0.0, lo=0.0, hi=1.0, unit="s",
                           doc="dead time, a multiple of 1 / sim.rate_hz")
    rate_limit_per_s: float = param(0.0, lo=0.0, hi=1e3, unit="1/s",
                                    doc="throttle slew limit; 0 = none")
    lag_spread: float = param(0.0, lo=0.0, hi=0.5,
                              doc="fractional per-engine dispersion of lag_s (1-sigma)")
    seed: int = param(0, lo=0, doc="seed of the per-engine lag draw")


@dataclass(frozen=True)
class TouchdownConfig:
    """Landing envelope (defaults: InSight's, as quoted in the paper)."""

    vertical_speed_min_mps: float = param(1.4, lo=0.0, unit="m/s")
    vertical_speed_max_mps: float = param(3.4, lo=0.0, unit="m/s")
    horizontal_speed_max_mps: float = param(1.4, lo=0.0, unit="m/s")
    tilt_max_deg: float = param(5.0, lo=0.0, hi=180.0, unit="deg")


@dataclass(frozen=True)
class SimConfig:
    """Integration and run control."""

    rate_hz: float = param(100.0, lo=10.0, hi=10000.0, unit="Hz",
                           doc="RK4 step rate, also the IMU sample rate")
    max_time_s: float = param(150.0, lo=0.0, lo_open=True, hi=1e5, unit="s")
    roll_rcs_gain_radps: float = param(1.0, lo=0.0, unit="1/s",
                                       doc="assumed RCS roll-rate damper (throttles have no "
                                           "roll authority)")
    compiled: bool = param(True, doc="fly the compiled (numba) twins of the per-step hot "
                                     "paths; false: the plain reference code (sim.compiled)")


# The joint vehicle-objective NLP took ~530 s for 10 starts at T = 4 s; longer ones are
# refused rather than left to run for an unknown time at a failure.
VEHICLE_OBJECTIVE_MAX_T_S = 4.0


@dataclass(frozen=True)
class Scenario:
    """Everything one run needs."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    planet: PlanetConfig = field(default_factory=PlanetConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    site: SiteConfig = field(default_factory=SiteConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    allocation: AllocationConfig = field(default_factory=AllocationConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    failure: FailureConfig = field(default_factory=FailureConfig)
    failures: tuple[FailureConfig, ...] = param((), doc="more failures ([[failures]] tables), "
                                                       "each at its own time")
    engine_dynamics: EngineDynamicsConfig = field(default_factory=EngineDynamicsConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    radar: RadarConfig = field(default_factory=RadarConfig)
    adaptation: AdaptationConfig = field(default_factory=AdaptationConfig)
    touchdown: TouchdownConfig = field(default_factory=TouchdownConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    @property
    def all_failures(self) -> tuple:
        """``[failure]`` (if any) and ``[[failures]]``, in time order."""
        fs = ((self.failure,) if self.failure.engine else ()) + tuple(
            f for f in self.failures if f.engine)
        return tuple(sorted(fs, key=lambda f: f.time_s))

    def validate(self, section: str = "") -> None:
        n = self.vehicle.n_engines
        if self.failure.engine > n:
            raise ConfigError(f"failure.engine = {self.failure.engine} is out of range: "
                              f"must be in [0, {n}] (0 = no failure)")
        for k, f in enumerate(self.failures):
            if f.engine > n:
                raise ConfigError(f"failures[{k}].engine = {f.engine} is out of range: must be "
                                  f"in [1, {n}]")
        engines = [f.engine for f in self.all_failures]
        if len(set(engines)) != len(engines):
            raise ConfigError(f"failures: engine {max(engines, key=engines.count)} fails "
                              "twice; give each engine one failure")
        if self.sim.rate_hz < self.control.fsw_hz or not math.isclose(
                self.sim.rate_hz / self.control.fsw_hz,
                round(self.sim.rate_hz / self.control.fsw_hz)):
            raise ConfigError(f"control.fsw_hz = {self.control.fsw_hz:g} must divide "
                              f"sim.rate_hz = {self.sim.rate_hz:g}")
        if self.control.fsw_hz < 50.0:
            raise ConfigError(f"control.fsw_hz = {self.control.fsw_hz:g} is out of range: "
                              "must be >= 50 Hz")
        if self.sim.rate_hz < 100.0:
            raise ConfigError(f"sim.rate_hz = {self.sim.rate_hz:g} is out of range: must be "
                              ">= 100 Hz (IMU rate)")
        steps = self.engine_dynamics.delay_s * self.sim.rate_hz
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError(f"engine_dynamics.delay_s = {self.engine_dynamics.delay_s:g} "
                              f"must be a multiple of 1 / sim.rate_hz = "
                              f"{1.0 / self.sim.rate_hz:g} s")
        self._check_maneuver()

    def _check_maneuver(self) -> None:
        """The maneuver must be designable for this vehicle, said at load time rather than
        at the failure 20 s into the flight: each engine needs its own harmonic of 1/T in
        [2/T, 12] Hz, so T >= (n + 1) / 12 s."""
        from design.multisine import DesignError, assign_frequencies

        ad, n = self.adaptation, self.vehicle.n_engines
        if not ad.enabled:
            return
        try:
            assign_frequencies(ad.maneuver_T_s, n)
        except DesignError:
            raise ConfigError(f"adaptation.maneuver_T_s = {ad.maneuver_T_s:g} is out of range: "
                              f"must be >= {(n + 1) / 12.0:.3g} s for {n} engines (each needs "
                              "its own harmonic of 1/T in [2/T, 12] Hz)") from None
        if ad.objective == "vehicle" and ad.maneuver_T_s > VEHICLE_OBJECTIVE_MAX_T_S:
            raise ConfigError(f"adaptation.maneuver_T_s = {ad.maneuver_T_s:g} is out of range "
                              f"for objective = 'vehicle': must be <= "
                              f"{VEHICLE_OBJECTIVE_MAX_T_S:g} s (the joint NLP takes minutes "
                              "beyond)")


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(data: dict, assignment: str) -> None:
    """Apply one ``section.key=value`` (value in TOML syntax; bare words are strings).

    ``vehicle.engines.N.key=value`` sets a key of engine N (1-based); the engine list is
    first copied from the defaults if the file gave none.
    """
    path, sep, text = assignment.partition("=")
    parts = path.strip().split(".")
    if not sep or len(parts) < 2 or not all(parts):
        raise ConfigError(f"--set {assignment!r}: expected section.key=value")
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            node = node[_engine_index(part, len(node), where)]
        elif part == "engines" and part not in node:
            node = node.setdefault(part, [to_dict(e) for e in VehicleConfig().engines])
        else:
            node = node.setdefault(part, {})
        if not isinstance(node, (dict, list)):
            raise ConfigError(f"--set {assignment!r}: {where} is not a table")
    if isinstance(node, list):
        raise ConfigError(f"--set {assignment!r}: name a key of engine {parts[-1]}")
    node[parts[-1]] = _parse_value(text.strip())


def _engine_index(part: str, n: int, where: str) -> int:
    if not part.isdigit() or not 1 <= int(part) <= n:
        raise ConfigError(f"{where}: engine index must be in [1, {n}]")
    return int(part) - 1


def scenario_from_dict(data: dict) -> Scenario:
    """Build and validate a scenario from plain data (as read from TOML)."""
    return build(Scenario, data, "")


def load_scenario(path: str | Path | None = None, overrides: list[str] | tuple = ()
                  ) -> Scenario:
    """Load a scenario from TOML (or the built-in defaults) and apply overrides.

    Parameters
    ----------
    path
        TOML file; ``None`` uses the built-in defaults.
    overrides
        ``section.key=value`` strings, applied in order.

    Raises
    ------
    ConfigError
        With a one-line message naming the field and its allowed range.
    """
    data = read_toml(path) if path is not None else {}
    for item in overrides:
        apply_override(data, item)
    return scenario_from_dict(data)


def scenario_to_dict(scn: Scenario) -> dict:
    """Plain-data form of a scenario (round-trips through :func:`scenario_from_dict`)."""
    return to_dict(scn)


_DEG = math.pi / 180.0
_G = G0_MPS2
# SI key of ImuConfig -> (datasheet key of imu_presets.toml, SI per datasheet unit).
DATASHEET_UNITS = {
    "accel_noise_mps2_rthz": ("accel_noise_ug_rthz", 1e-6 * _G),
    "accel_bias_mps2": ("accel_bias_ug", 1e-6 * _G),
    "accel_scale_factor_ppm": ("accel_scale_factor_ppm", 1.0),
    "gyro_noise_radps_rthz": ("gyro_arw_deg_rthr", _DEG / 60.0),
    "gyro_bias_radps": ("gyro_bias_deg_hr", _DEG / 3600.0),
    "gyro_scale_factor_ppm": ("gyro_scale_factor_ppm", 1.0),
}


@functools.cache
def imu_presets() -> dict[str, dict[str, float]]:
    """IMU presets in SI units (see ``sim/data/imu_presets.toml`` for sources)."""
    raw = tomllib.loads((Path(__file__).parent / "data" / "imu_presets.toml").read_text())
    return {name: {si: p[ds] * f for si, (ds, f) in DATASHEET_UNITS.items()}
            for name, p in raw.items()}


def imu_errors(cfg: ImuConfig) -> dict[str, float]:
    """The IMU's 1-sigma error magnitudes (SI): preset values with explicit overrides."""
    values = dict(imu_presets()[cfg.preset])
    for key in values:
        v = getattr(cfg, key)
        if v is not None:
            values[key] = v
    return values
