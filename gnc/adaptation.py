"""On-board adaptation: maneuver at failure onset, SLSFD, plant-model update, lockout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnc.config import param
from sysid import SLSFD, NoEstimate, harmonic_frequencies
from sysid.regressors import ImuAligner, measurement, regressor


@dataclass(frozen=True)
class AdaptationConfig:
    """Adaptive control allocation (paper Sec. IV-V)."""

    enabled: bool = param(True, doc="run the maneuver and re-identify at failure onset")
    maneuver_T_s: float = param(1.5, lo=0.1, hi=10.0, unit="s",
                                doc="maneuver length; the smallest that works is (n + 1) / 12 "
                                    "s for n engines, checked at load")
    maneuver_amp: float = param(0.05, lo=0.0, lo_open=True, hi=0.4,
                                doc="peak throttle deviation, fraction of full thrust")
    method: str = param("casadi", choices=("casadi", "simplex", "schroeder"))
    objective: str = param("rpf", choices=("rpf", "vehicle"),
                           doc="vehicle: also minimise the net pitch/yaw moment peak (the "
                               "joint NLP takes seconds at T = 1.5 s, minutes at T = 4 s)")
    starts: int = param(10, lo=1, hi=100, doc="CasADi starts (each ~0.1 s at T = 1.5 s)")
    seed: int = param(0, lo=0)
    engine_model_lag_s: float = param(0.0, lo=0.0, hi=1.0, unit="s",
                                      doc="known first-order engine lag the regressors pass "
                                          "the commands through (0 = off, the paper's model)")


# Designs handed over ready-made (a study designs each maneuver once, not once per worker).
_PRELOADED: dict[tuple, object] = {}


def design_key(cfg: AdaptationConfig, n_inputs: int) -> tuple:
    """The key under which the maneuver of ``cfg`` is designed and cached."""
    return (float(cfg.maneuver_T_s), float(cfg.maneuver_amp), int(n_inputs), cfg.method,
            cfg.objective, int(cfg.starts), int(cfg.seed))


def preload_design(key: tuple, design) -> None:
    """Make ``design`` the maneuver for ``key`` (see :func:`design_key`) in this process."""
    _PRELOADED[tuple(key)] = design


def maneuver_design(T_s: float, amp: float, n_inputs: int, method: str, objective: str,
                    starts: int, seed: int, moment_arms=None):
    """The multisine the lander carries (designed offline; cached across runs).

    ``moment_arms`` ((2, n) pitch and yaw moment per unit throttle [N m]) is what the
    ``vehicle`` objective minimises the net moment through; it is part of the cache key.
    """
    key = (float(T_s), float(amp), int(n_inputs), method, objective, int(starts), int(seed))
    arms = None if moment_arms is None or objective != "vehicle" else \
        tuple(tuple(float(x) for x in row) for row in np.asarray(moment_arms))
    full = key if arms is None else key + (arms,)
    if full not in _PRELOADED:
        _PRELOADED[full] = _design(*key, moment_arms=arms)
    return _PRELOADED[full]


def _design(T_s, amp, n_inputs, method, objective, starts, seed, moment_arms=None):
    from design.multisine import design

    return design(T_s, amp, n_inputs=n_inputs, method=method, objective=objective,
                  starts=starts, seed=seed,
                  moment_arms=None if moment_arms is None else np.asarray(moment_arms))


class Adaptation:
    """Maneuver, on-board SLSFD and plant-model update after a failure is detected.

    Parameters
    ----------
    cfg : AdaptationConfig
    nominal_effectiveness : (3, n) nominal Q [N, N m per unit throttle]
    scales : (3,) row scales of the non-dimensional model
    imu_position_m, inertia_full_kgm2, mass_full_kg : vehicle knowledge for Eqs. 15-17
    imu_dt_s : IMU sample interval
    lockout_efficiency : engines estimated below this are locked out
    """

    def __init__(self, cfg: AdaptationConfig, nominal_effectiveness, scales, imu_position_m,
                 inertia_full_kgm2, mass_full_kg: float, imu_dt_s: float,
                 lockout_efficiency: float, throttle_min, throttle_max):
        self.cfg = cfg
        self.q0 = np.asarray(nominal_effectiveness, float)
        self.scales = np.asarray(scales, float)
        self.rho = np.asarray(imu_position_m, float)
        self.inertia_per_kg = np.asarray(inertia_full_kgm2, float) / mass_full_kg
        self.dt = imu_dt_s
        self.lockout = lockout_efficiency
        self.tmin, self.tmax = np.asarray(throttle_min), np.asarray(throttle_max)
        self.n = self.q0.shape[1]
        self.design = None  # loaded at the first failure (cached across runs)
        self.start_s: float | None = None
        self.done = False
        self.result = None
        self.status = "idle"
        self._est = None
        self._aligner = None
        self._n_samples = int(round(cfg.maneuver_T_s / imu_dt_s))

    @property
    def active(self) -> bool:
        return self.start_s is not None and not self.done

    def start(self, time_s: float) -> None:
        """Failure detected: begin the maneuver and the estimator (once)."""
        if not self.cfg.enabled or self.start_s is not None:
            return
        cfg = self.cfg
        self.design = maneuver_design(*design_key(cfg, self.n), moment_arms=self.q0[1:3])
        self.start_s = time_s
        freqs = harmonic_frequencies(self.cfg.maneuver_T_s, 12.0, 2.0 / self.cfg.maneuver_T_s)
        self._est = SLSFD(freqs, self.dt)
        self._aligner = ImuAligner(self.dt)
        self._seen = 0
        self._lagged = None
        self.status = "maneuver"

    def excitation(self, time_s: float) -> np.ndarray:
        """Throttle deviations to add now (zeros outside the maneuver)."""
        if not self.active:
            return np.zeros(self.n)
        return self.design.value(time_s - self.start_s)

    def on_imu(self, dv, dtheta, throttle_flown, mass_kg: float):
        """Feed one IMU interval; returns a new PlantModel-like tuple when the fit is done."""
        if not self.active:
            return None
        s = self._aligner.push(dv, dtheta, throttle_flown)
        if s is None:
            return None
        inertia = self.inertia_per_kg * mass_kg
        z = measurement(s, mass_kg, inertia, self.rho, self.scales)
        throttle = s.throttle
        if self.cfg.engine_model_lag_s > 0.0:
            # The known engine model, run in the time domain on the commands: exact from
            # the first sample (the engines start the window settled on the pre-maneuver
            # throttle), where a per-frequency gain holds only in periodic steady state.
            # What the IMU sees over an interval is the lagged thrust's mean over it.
            u = np.asarray(throttle, float)
            if self._lagged is None:
                self._lagged = u.copy()
            decay = np.exp(-self.dt / self.cfg.engine_model_lag_s)
            x0 = self._lagged
            self._lagged = u + (x0 - u) * decay
            throttle = u + (x0 - u) * self.cfg.engine_model_lag_s / self.dt * (1.0 - decay)
        self._est.update(regressor(throttle, self.q0, self.scales), z)
        self._seen += 1
        if self._seen < self._n_samples:
            return None
        self.done = True
        try:
            self.result = self._est.solve()
        except NoEstimate as exc:
            self.status = f"no estimate: {exc}"
            return None
        self.status = "identified"
        return self.result
