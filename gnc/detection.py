"""Failure detection: the slot the flight software asks "has an engine failed?".

A :class:`Detector` sees every aligned IMU sample (the same Eqs. 15-17 samples the
adaptation uses) with the plant model the software flies on, and is polled once per
flight-software step; a :class:`Detection` starts the maneuver and the re-identification.
After a model update the software calls :meth:`Detector.rearm`, so that a later failure is
seen against the new model. PX4's allocator works the same way: it reacts to a failure
detector's status published by a separate module.

:class:`OracleDetector` is the paper's assumption: the failure time is announced.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sysid.regressors import measurement

__all__ = ["Detection", "Detector", "OracleDetector", "ResidualDetector", "cusum_step",
           "lorden_threshold"]


@dataclass(frozen=True)
class Detection:
    """A detected failure.

    Attributes
    ----------
    time_s : float
        When it was detected, on the flight computer's clock [s].
    engine : int or None
        Suspected engine (1-based), None if the detector does not isolate.
    mode : str or None
        Suspected mode (``loss``, ``stuck``, ``partial``), None if unknown.
    statistic : float
        The test statistic at detection (NaN for the oracle).
    efficiency : float
        The suspected engine's remaining thrust fraction (0 for a loss or a stuck engine;
        NaN if unknown).
    """

    time_s: float
    engine: int | None = None
    mode: str | None = None
    statistic: float = math.nan
    efficiency: float = math.nan


class Detector(Protocol):
    """The contract of a failure detector."""

    def on_sample(self, sample, interval: int, plant, mass_kg: float, ahead=()) -> None:
        """Take one aligned IMU sample (``sysid.regressors.AlignedSample``) of IMU
        interval ``interval``, with the plant model flown and the mass estimate [kg]."""

    def poll(self, clock_s: float) -> Detection | None:
        """Once per flight-software step: a new detection, or None."""

    def rearm(self, plant, cov=None, holdoff_s: float | None = None) -> None:
        """The plant model was updated: test against it from now on. ``cov`` is the
        covariance of its estimated parameters (efficiencies then biases), if any;
        ``holdoff_s`` the pause before testing (None: the detector's own)."""

    def hold_off(self) -> None:
        """A transient the plant model does not hold is coming (a phase change)."""


class OracleDetector:
    """The paper's oracle: each failure is announced at its onset time.

    Parameters
    ----------
    times_s : sequence of float
        Onset times [s] of the failures (the harness knows them; this is the oracle's
        nature, and why it is a baseline, not a detector).
    """

    def __init__(self, times_s=()):
        self._pending = sorted(float(t) for t in times_s)

    def on_sample(self, sample, interval: int, plant, mass_kg: float, ahead=()) -> None:
        return None

    def poll(self, clock_s: float) -> Detection | None:
        if self._pending and clock_s >= self._pending[0]:
            self._pending.pop(0)
            return Detection(clock_s)
        return None

    def rearm(self, plant, cov=None, holdoff_s=None) -> None:
        return None

    def hold_off(self) -> None:
        return None

    statistic = 0.0
    threshold = math.inf


def cusum_step(g, x, m):
    """One step of Page's CUSUM in log-likelihood-ratio form, for a mean shift of ``m``
    (in standard deviations) of a unit-variance statistic ``x``:
    ``g <- max(0, g + m (x - m / 2))``. Works elementwise on arrays (one test each)."""
    return np.maximum(0.0, g + m * (x - 0.5 * m))


def lorden_threshold(n_tests: int, rate_per_s: float, dt_s: float) -> float:
    """Threshold of ``n_tests`` CUSUMs sampled every ``dt_s`` for a false-alarm rate of at
    most ``rate_per_s``: each CUSUM's mean time to a false alarm is at least ``e^h``
    samples (Lorden), so ``h = ln(n_tests / (dt_s rate_per_s))``."""
    return math.log(n_tests / (dt_s * rate_per_s))


_NO_COV = np.zeros((0, 0))
# The engines' common lag as the isolation fits it: the share of the way from the model's
# lag to it plus the allowed lag (ResidualDetector._isolate).
ISOLATION_LAGS = (0.0, 0.25, 0.5, 0.75, 1.0)


def widen_sigmas(cols, thr, cov, sig_f: float, sig_m, jump):
    """The residual's expected spread: the IMU's (``sig_f``, ``sig_m``), the five-point
    stencil's view of a commanded-moment jump, and (``cov`` non-empty) the plant model's
    own parameter uncertainty, counted at 3 sigma since it is fixed over a flight."""
    sig_m = np.hypot(sig_m, jump)
    if cov.size:
        xa = np.hstack([cols * thr, np.eye(3)])  # d z_hat / d theta
        pred = np.einsum("ij,jk,ik->i", xa, cov, xa)
        sig_f = math.hypot(sig_f, 3.0 * math.sqrt(max(pred[0], 0.0)))
        sig_m = np.hypot(sig_m, 3.0 * np.sqrt(np.maximum(pred[1:], 0.0)))
    return sig_f, sig_m


def cusum_update(cols, thr, eff, slow, r, sig_m, frac: float, tmax, g, start,
                 count: int) -> float:
    """One sample of the per-engine CUSUMs (``g`` and ``start`` updated in place); returns
    the largest statistic. The reference for :func:`gnc.detection_kernels.cusum_update`."""
    # Whitened moment residual and each engine's whitened moment column.
    xm = r[1:] / sig_m
    # The lag nuisance: the moments an engine lag up to the allowance would leave
    # unexplained. Along that direction, the part of the residual it can explain is
    # not evidence of a failure (a dead zone of its size).
    # Each engine may have its own lag in the allowance, so the nuisance is the zonotope
    # of the engines' parts n_i: along a direction d it reaches sum |n_i . d|, more than
    # the common part |sum n_i . d| when engines step apart (a differential step through
    # lags dispersed by 20 % left moments of 5 sigma). The dead zone is its box in the
    # frame of the common direction v and its normal w (for one common lag, the former
    # clip along v alone).
    each = cols[1:] * ((slow - thr) * eff) / sig_m[:, None]  # (2, n)
    nuis = each.sum(axis=1)
    size = float(np.hypot(*nuis))
    if float(np.abs(each).sum()) > 1e-12:
        v = nuis / size if size > 1e-12 else np.array([1.0, 0.0])
        w = np.array([-v[1], v[0]])
        for d in (v, w):
            reach = float(np.abs(d @ each).sum())
            xm = xm - np.clip(float(d @ xm), -reach, reach) * d
    cm = cols[1:] / sig_m[:, None]  # (2, n)
    norm = np.sqrt((cm * cm).sum(axis=0))
    u = cm / norm
    proj = u.T @ xm  # (n,) along each engine's moment direction
    # The shift each test is tuned for, in sigma. Loss side: a fraction ``frac`` of the
    # engine's throttle lost (a weak engine is a partial loss). Stuck side: the whole
    # room to full thrust, which is what sticking gains (no failure mode gains part of
    # it), at least ``frac`` of full thrust for an engine already near full. Tuned to a
    # fraction of the room instead, the stuck test integrated an adapted model's own
    # error (an engine modelled a few per cent weak at 0.7 throttle) into false alarms.
    m_loss = np.maximum(frac * thr * eff * norm, 1e-9)
    m_stuck = np.maximum(np.maximum(tmax - thr, frac) * norm, 1e-9)
    new = cusum_step(g, np.vstack([-proj, proj]), np.vstack([m_loss, m_stuck]))
    start[(g == 0.0) & (new > 0.0)] = count
    g[:] = new
    return float(g.max())


class ResidualDetector:
    """Failure detection and isolation from the IMU residual against the plant model.

    Each aligned sample (Eqs. 15-17) gives the measured non-dimensional force and moments
    ``z``; the plant model flown predicts ``z_hat = X(t) theta + theta_b`` from the
    throttles flown (through the flight software's own engine-lag model, if it has one).
    A failure of engine ``i`` shifts the residual ``r = z - z_hat`` along that engine's
    column of Q: down for a loss or a weak engine, up for a stuck one.

    Test: one CUSUM (Page's, in log-likelihood-ratio form) per engine and direction on the
    residual's *moments*, whitened by their standard deviation (the IMU datasheet's noise
    through the five-point stencil, plus a stated model-form allowance). The force channel
    is left out of the test on purpose: a common-mode thrust error (an unknown engine lag
    under a guidance throttle step, an Isp or mass error) shifts it for every engine alike,
    and a single engine's failure always shows in the moments (no engine sits on the
    thrust axis; ``VehicleConfig`` refuses such a layout). Each CUSUM is tuned to the
    smallest change of interest, ``min_thrust_change`` of the engine's current throttle
    (a shift of ``m`` sigma): ``g <- max(0, g + m (x - m / 2))``. Its threshold ``h``
    follows from Lorden's bound (a CUSUM's mean time to a false alarm is at least ``e^h``
    samples): ``h = ln(n_tests f_s / false_alarm_rate)``.

    Isolation: over the samples since the alarming CUSUM last left zero (the change point
    estimate), the mean residual, force included, is fitted by each engine's column: a
    loss or weak engine (a fraction ``f`` of its thrust gone; ``loss`` above 0.85) or a
    stuck one; the best fit names the engine and the mode before the maneuver starts.

    Parameters
    ----------
    cfg : DetectionConfig
    nominal_effectiveness : (3, n) nominal Q [N, N m per unit throttle]
    scales : (3,) row scales [N, N m]
    imu_position_m, inertia_full_kgm2, mass_full_kg : vehicle knowledge for Eqs. 15-17
    imu_dt_s : IMU interval [s]
    throttle_max : (n,) [-]
    accel_noise_mps2_rthz, gyro_noise_radps_rthz : float
        The IMU's datasheet noise densities (``cfg`` overrides them if it sets them).
    engine_model_lag_s : float
        The flight software's engine lag model (0 = thrust follows the command).
    compiled : bool
        Run the per-sample arithmetic in :mod:`gnc.detection_kernels` (numba) instead of
        the reference functions here (:func:`widen_sigmas`, :func:`cusum_update`).
    """

    def __init__(self, cfg, nominal_effectiveness, scales, imu_position_m, inertia_full_kgm2,
                 mass_full_kg: float, imu_dt_s: float, throttle_max, accel_noise_mps2_rthz=0.0,
                 gyro_noise_radps_rthz=0.0, engine_model_lag_s: float = 0.0,
                 compiled: bool = False):
        self.cfg = cfg
        if compiled:
            from gnc import detection_kernels as k
            self._widen, self._cusum = k.widen_sigmas, k.cusum_update
            self._sample_kernel = k.sample_packed
            self._codes = (k.FILTERED, k.NOT_ARMED, k.WIDENED)
            self._bits = (k.LAG_ON, k.STOP, k.BASELINE_ON, k.ARMED, k.ALARM)
        else:
            self._widen, self._cusum = widen_sigmas, cusum_update
            self._sample_kernel = None
        self._hist = np.zeros((4, 2))  # the compiled path's last predicted moments
        self._baseline = np.zeros(2)  # slowly varying mean of the moment residual
        self._baseline_gain = (1.0 - math.exp(-float(imu_dt_s) / cfg.baseline_time_s)
                               if cfg.baseline_time_s > 0.0 else 0.0)
        self._out = np.zeros(8)
        self._baseline_on = cfg.baseline_time_s > 0.0
        self._plant_key = None  # the plant model whose arrays _plant_arrays holds
        self._plant_arrays: tuple = ()
        self.scales = np.asarray(scales, float)
        self.cols = np.asarray(nominal_effectiveness, float) / self.scales[:, None]  # (3, n)
        self.n = self.cols.shape[1]
        self.rho = np.asarray(imu_position_m, float)
        self.inertia_per_kg = np.asarray(inertia_full_kgm2, float) / mass_full_kg
        self.mass_full = float(mass_full_kg)
        self.dt = float(imu_dt_s)
        self.tmax = np.asarray(throttle_max, float)
        self.lag = float(engine_model_lag_s)  # sets the lag model's decay and gain
        self.delay_s = 0.0  # the engines' dead time as identified (the commands before it)
        self._commands: list = []  # recent commands, for the dead time
        na = cfg.accel_noise_mps2_rthz if cfg.accel_noise_mps2_rthz is not None else \
            accel_noise_mps2_rthz
        ng = cfg.gyro_noise_radps_rthz if cfg.gyro_noise_radps_rthz is not None else \
            gyro_noise_radps_rthz
        self.accel_sigma = float(na) / math.sqrt(self.dt)  # interval mean [m/s^2]
        # Rate noise of an interval mean, through the five-point stencil [rad/s^2].
        self.wdot_sigma = float(ng) / math.sqrt(self.dt) * math.sqrt(130.0) / (12.0 * self.dt)
        # The compiled path's state and constants (gnc.detection_kernels.sample_kernel).
        self._filt = np.zeros((3, self.n))
        self._consts = np.array([
            self.accel_sigma, self.wdot_sigma, cfg.model_sigma_force, cfg.model_sigma_moment,
            1.0 - math.exp(-self.dt / cfg.lag_allowance_s) if cfg.lag_allowance_s > 0.0
            else 0.0, self._baseline_gain, cfg.min_thrust_change])
        self.n_tests = 2 * self.n
        self.threshold = lorden_threshold(self.n_tests, cfg.false_alarm_rate_per_s, self.dt)
        self.g = np.zeros((2, self.n))  # [loss side, stuck side] x engine
        self.start = np.zeros((2, self.n), int)  # sample count when each CUSUM left zero
        self.count = 0
        # (count, residual, throttles, throttles through the allowed lag) of the last 200
        self.buffer: deque = deque(maxlen=200)
        self._lagged = None
        self._armed_at_s = cfg.holdoff_s
        self._time_s = 0.0
        self._slow = None  # the commands through the allowed lag (lag_allowance_s)
        self._alarm: tuple | None = None  # (side, engine, change-point count) being isolated
        self.monitored: list[Detection] = []  # detections not acted on (monitor_only)
        self.model_cov = None  # covariance of the plant model's parameters (if estimated)
        self._zhat: list = []  # recent predicted moments (the stencil's reach)
        self._pending: Detection | None = None
        self.suspended = False
        self.statistic = 0.0  # largest CUSUM now [-], for the history
        self.max_statistic = 0.0
        # First time [s] the statistic crossed each level: the detection study reads the
        # false-alarm / delay trade-off of every threshold from one flight.
        self.levels = tuple(float(x) for x in np.geomspace(2.0, 2000.0, 31))
        self.crossings: dict[float, float] = {}
        if compiled:
            # The kernel's constants and float state, each in one array, the named arrays
            # views of them (gnc.detection_kernels.sample_packed): written in place, never
            # replaced.
            from gnc import detection_kernels as k
            self._params, self._state = (np.zeros(m) for m in k.packed_sizes(self.n))
            views = k.packed_views(self._params, self._state, self.n)
            for name, now in (("cols", self.cols), ("inertia_per_kg", self.inertia_per_kg),
                              ("rho", self.rho), ("scales", self.scales),
                              ("consts", self._consts), ("tmax", self.tmax),
                              ("filt", self._filt), ("hist", self._hist),
                              ("baseline", self._baseline), ("g", self.g), ("out", self._out)):
                views[name][...] = now
            self.cols, self.inertia_per_kg, self.rho, self.scales = (
                views["cols"], views["inertia_per_kg"], views["rho"], views["scales"])
            self._consts, self.tmax, self._filt, self._hist = (
                views["consts"], views["tmax"], views["filt"], views["hist"])
            self._baseline, self.g, self._out = views["baseline"], views["g"], views["out"]

    @property
    def lag(self):
        """The engine lag the model passes the commands through [s]: one for every engine,
        or each engine's own (n,). Setting it computes the per-sample decay and gain once
        (this runs at the IMU rate)."""
        return self._lag

    @lag.setter
    def lag(self, value) -> None:
        self._lag = value
        lag = np.asarray(value, float)
        if not np.any(lag > 0.0):
            self._lag_decay = self._lag_gain = None
            return
        self._lag_decay = np.where(lag > 0.0, np.exp(-self.dt / np.maximum(lag, 1e-300)),
                                   0.0)
        self._lag_gain = lag / self.dt * (1.0 - self._lag_decay)
        self._lag_rows = np.array([np.broadcast_to(self._lag_decay, (self.n,)),
                                   np.broadcast_to(self._lag_gain, (self.n,))])

    # -- the Detector protocol --------------------------------------------------------
    def on_sample(self, sample, interval: int, plant, mass_kg: float, ahead=()) -> None:
        """See :class:`Detector`; ``ahead`` holds the throttles flown in the (up to two)
        intervals after this sample's (the five-point stencil already sees them)."""
        self._time_s = (interval + 1) * self.dt
        thr = np.asarray(sample.throttle, float)
        if self.delay_s > 0.0:
            thr = self._delayed(thr)
        if self._sample_kernel is not None:
            self._on_sample_compiled(sample, thr, plant, mass_kg, ahead)
            return
        if self._lag_gain is not None:
            if self._lagged is None:
                self._lagged = thr.copy()
            x0 = self._lagged
            self._lagged = thr + (x0 - thr) * self._lag_decay
            thr = thr + (x0 - thr) * self._lag_gain
        # What an engine lag up to lag_allowance_s could make of these commands.
        if self._slow is None:
            self._slow = thr.copy()
        if self.cfg.lag_allowance_s > 0.0:
            a = 1.0 - math.exp(-self.dt / self.cfg.lag_allowance_s)
            self._slow = self._slow + a * (thr - self._slow)
        else:
            self._slow = thr.copy()
        if self.suspended or self._pending is not None:
            return
        eff = np.asarray(plant.efficiency, float)
        r, jump = self._residual_reference(sample, mass_kg, thr, eff, plant, ahead)
        sig_f, sig_m = self._sigmas(mass_kg)
        self.count += 1
        if self.cfg.baseline_time_s > 0.0 and self._time_s >= self._armed_at_s:
            # A fixed offset (the model's own error) integrates into an alarm however the
            # spread is widened, since the tuned shift widens with it: an LN-200
            # adaptation within its standard errors alarmed 6-15 s later and locked out
            # healthy engines. Its slowly varying mean is left out; a failure's step moves
            # it by 3 % in the 0.1 s the alarm takes. Not learned in a hold-off (a
            # transient the model does not hold).
            r = r.copy()
            r[1:] -= self._baseline
            self._baseline += self._baseline_gain * r[1:]  # b += a (r_raw - b)
        self._keep(r, thr, self._slow)
        if self._time_s < self._armed_at_s:
            self.g[:] = 0.0
            self.start[:] = self.count
            self.statistic = 0.0
            return
        cov = _NO_COV if self.model_cov is None else self.model_cov
        sig_f, sig_m = self._widen(self.cols, thr, cov, sig_f, sig_m, jump)
        if self._alarm is not None:  # collecting samples to isolate
            self._isolate_when_collected(sig_f, sig_m, eff)
            return
        self.statistic = self._cusum(self.cols, thr, eff, self._slow, r, sig_m,
                                     self.cfg.min_thrust_change, self.tmax, self.g,
                                     self.start, self.count)
        self._after_test()

    def _on_sample_compiled(self, sample, thr_in, plant, mass_kg: float, ahead) -> None:
        """:meth:`on_sample` from the engine model on, its arithmetic in one compiled call
        (:func:`gnc.detection_kernels.sample_kernel`)."""
        FILTERED, NOT_ARMED, WIDENED = self._codes
        stop = self.suspended or self._pending is not None
        count = self.count if stop else self.count + 1
        armed = self._time_s >= self._armed_at_s
        if plant is not self._plant_key:
            # A model's arrays are replaced, never written in place: its identity stands
            # for its values (this runs at the IMU rate).
            self._plant_key = plant
            self._plant_arrays = (np.asarray(plant.efficiency, float),
                                  np.asarray(plant.bias, float))
        eff, bias = self._plant_arrays
        lag_on = self._lag_gain is not None
        thr, r, out = np.empty(self.n), np.empty(3), self._out
        n_ahead = len(ahead)
        lag_bit, stop_bit, baseline_bit, armed_bit, alarm_bit = self._bits
        flags = (lag_bit if lag_on else 0) | (stop_bit if stop else 0) | \
            (baseline_bit if self._baseline_on and armed else 0) | \
            (armed_bit if armed else 0) | (alarm_bit if self._alarm is not None else 0)
        code = self._sample_kernel(
            thr_in, flags, self._lag_rows if lag_on else self._filt, self._params,
            self._state, sample.accel_mps2, sample.omega_radps, sample.omega_dot_radps2,
            float(mass_kg), eff, bias, ahead[0] if n_ahead > 0 else thr_in,
            ahead[1] if n_ahead > 1 else thr_in, n_ahead,
            _NO_COV if self.model_cov is None else self.model_cov, self.start, count, thr, r)
        if code == FILTERED:
            return
        self.count = count
        self.buffer.append((count, r, thr, self._filt[1].copy()))  # _keep's, inline
        if code == NOT_ARMED:
            self.statistic = 0.0
            return
        if code == WIDENED:
            self._isolate_when_collected(float(out[0]), out[1:3].copy(), eff)
            return
        self.statistic = statistic = float(out[3])
        if statistic > self.max_statistic or statistic > self.threshold:
            self._after_test()  # nothing to do otherwise (this runs at the IMU rate)

    def _keep(self, r, thr, slow) -> None:
        """Keep the sample's residual (offset removed), throttles and the throttles through
        the allowed lag for the isolation."""
        self.buffer.append((self.count, r, thr, slow))

    def _isolate_when_collected(self, sig_f: float, sig_m, eff) -> None:
        """An alarm is collecting samples: name the engine once there are enough."""
        since = self._alarm[2]
        if self.count - since >= self.cfg.isolation_samples + 2:
            self._pending = self._isolate(since + 2, sig_f, sig_m, eff)
            self._alarm = None

    def _after_test(self) -> None:
        """The levels crossed and the alarm, after a CUSUM update."""
        if self.statistic > self.max_statistic:
            self.max_statistic = self.statistic
            for lv in self.levels:
                if lv < self.statistic and lv not in self.crossings:
                    self.crossings[lv] = self._time_s
        if self.statistic > self.threshold:
            side, engine = np.unravel_index(int(np.argmax(self.g)), self.g.shape)
            # Isolate from the samples after the change point (the first two carry the
            # five-point stencil's view of the time before it).
            self._alarm = (int(side), int(engine), int(self.start[side, engine]))

    def _delayed(self, thr: np.ndarray) -> np.ndarray:
        """The interval mean of the commands ``delay_s`` ago (as
        :func:`sysid.lag.dead_time`, the first command held before it)."""
        shift = self.delay_s / self.dt
        m = int(math.floor(shift + 1e-9))
        f = max(shift - m, 0.0)
        self._commands.append(thr.copy())
        if len(self._commands) > m + 2:
            self._commands.pop(0)
        past = self._commands

        def back(j):  # the command j intervals ago
            return past[max(len(past) - 1 - j, 0)]

        return back(m) if f < 1e-9 else (1.0 - f) * back(m) + f * back(m + 1)

    def _residual_reference(self, sample, mass_kg, thr, eff, plant, ahead):
        """The residual ``z - z_hat`` and the commanded-moment jump of one sample (the
        reference for :func:`gnc.detection_kernels.residual`)."""
        inertia = self.inertia_per_kg * mass_kg
        z = measurement(sample, mass_kg, inertia, self.rho, self.scales)
        zhat = (self.cols * thr) @ eff + np.asarray(plant.bias, float)
        r = z - zhat
        # The five-point stencil spreads a jump of the moment over +-2 samples: right
        # after a step of the commanded moment (an attitude step, the rate feed-forward)
        # the measured moment lags the predicted one by up to that jump. Allowed for.
        self._zhat.append(zhat[1:].copy())
        if len(self._zhat) > 3:
            self._zhat.pop(0)
        # The throttles ahead are predicted as the past ones are, bias included: without
        # it an estimated model's moment biases read as a jump (sigma doubled after an
        # adaptation, a second failure half seen).
        bias = np.asarray(plant.bias, float)[1:]
        window = list(self._zhat) + [((self.cols * np.asarray(t, float)) @ eff)[1:] + bias
                                     for t in ahead]
        jump = np.abs(np.diff(np.array(window), axis=0)).sum(axis=0) \
            if len(window) > 1 else np.zeros(2)
        return r, jump

    def poll(self, clock_s: float) -> Detection | None:
        det, self._pending = self._pending, None
        if det is None:
            return None
        if self.cfg.monitor_only:
            # Record it and go on testing, as a monitor would (the CUSUMs restart).
            self.monitored.append(Detection(clock_s, det.engine, det.mode, det.statistic,
                                            det.efficiency))
            self.g[:] = 0.0
            return None
        self.suspended = True  # the maneuver and the estimate take it from here
        return Detection(clock_s, det.engine, det.mode, det.statistic, det.efficiency)

    def rearm(self, plant, cov=None, holdoff_s: float | None = None) -> None:
        """Test against the new model from now on, after a hold-off (``holdoff_s``, default
        the config's). An estimated model predicts with its own uncertainty: ``cov`` (the
        estimate's covariance, efficiencies then biases) widens the residual's expected
        spread (``x Sigma x^T`` per sample)."""
        self.model_cov = None if cov is None else np.asarray(cov, float)
        self._baseline[:] = 0.0  # the new model's own error is learned afresh
        self.suspended = False
        self._alarm = None
        self.g[:] = 0.0
        self.buffer.clear()
        self._armed_at_s = self._time_s + (self.cfg.holdoff_s if holdoff_s is None
                                           else holdoff_s)

    def hold_off(self) -> None:
        """A transient the model does not hold is coming (a phase change): pause the test
        for ``holdoff_s``."""
        self.g[:] = 0.0
        self._armed_at_s = self._time_s + self.cfg.holdoff_s

    # -- helpers ------------------------------------------------------------------------
    def _sigmas(self, mass_kg: float):
        c = self.cfg
        sig_f = math.hypot(mass_kg * self.accel_sigma / self.scales[0], c.model_sigma_force)
        inertia = self.inertia_per_kg[1:] * mass_kg
        sig_m = np.hypot(inertia * self.wdot_sigma / self.scales[1:], c.model_sigma_moment)
        return sig_f, np.maximum(sig_m, 1e-9)

    def _isolate(self, since: int, sig_f: float, sig_m, eff) -> Detection:
        """Name the engine and mode whose column best fits the mean residual since the
        change point (force and moments, whitened), the engines' common lag a nuisance
        fitted with it: the modelled throttles taken ``m`` of the way (``ISOLATION_LAGS``)
        from the model's lag to it plus ``lag_allowance_s``, the lag the test allows.

        Why: before any lag is identified the model flies the commands as thrust; an
        engine stepping up after the gate, lagging 0.13-0.16 s, then gives less than its
        command for a few samples, as a partial loss would. On eight slow engines a loss
        0.3 s into the descent of an engine at its floor was named on its neighbour
        climbing from 0.3 to 0.7 (engine 1 lost named engine 8 at half thrust)."""
        rows = [row[1:] for row in self.buffer if row[0] >= since] or [self.buffer[-1][1:]]
        rbar = np.mean([r for r, _, _ in rows], axis=0)
        tbar = np.mean([t for _, t, _ in rows], axis=0)
        sbar = np.mean([s for _, _, s in rows], axis=0)
        w = np.r_[1.0 / max(sig_f, 1e-9), 1.0 / sig_m]
        best = None
        for m in ISOLATION_LAGS:
            # z - zhat(t + m (s - t)) = r - m cols (eff (s - t)): the model's thrust is linear
            thr_m = tbar + m * (sbar - tbar)
            y = (rbar - m * (self.cols @ (eff * (sbar - tbar)))) * w
            for i in range(self.n):
                c = self.cols[:, i] * w
                if thr_m[i] * eff[i] > 1e-6:  # lit: a loss of a fraction f of its thrust
                    a = -thr_m[i] * eff[i] * c
                    f = float(np.clip((a @ y) / (a @ a), 0.0, 1.0))
                    cost = float(np.sum((y - f * a) ** 2))
                    mode = "loss" if f >= 0.85 else "partial"
                    cand = (cost, i, mode, f)
                    best = cand if best is None or cand < best else best
                room = self.tmax[i] - thr_m[i] * eff[i]
                if room > 1e-6:  # stuck: it went to full thrust whatever the command
                    cost = float(np.sum((y - room * c) ** 2))
                    cand = (cost, i, "stuck", 1.0)
                    best = cand if best is None or cand < best else best
        _, i, mode, f = best
        remaining = 0.0 if mode in ("loss", "stuck") else 1.0 - f
        return Detection(self._time_s, i + 1, mode, self.statistic, remaining)
