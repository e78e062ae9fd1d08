"""On-board adaptation: maneuver at failure onset, SLSFD, plant-model update, lockout.

The maneuver is data the lander carries (a :class:`Maneuver`: designed offline by
``design/``, handed over by the harness); the flight software never designs it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from gnc.config import param
from sysid import SLSFD, NoEstimate, fit_with_lag, harmonic_frequencies, per_engine_lags
from sysid.lag import engine_response, window_regressors
from sysid.regressors import MOMENT_ROWS, measurement, regressor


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
                           doc="vehicle: all phases jointly, minimising the peak pitch/yaw "
                               "attitude excursion the maneuver drives through the closed "
                               "loop (about a minute at T = 1.5 s)")
    starts: int = param(10, lo=1, hi=100, doc="CasADi starts (each ~0.1 s at T = 1.5 s)")
    seed: int = param(0, lo=0)
    engine_model_lag_s: float | str = param(
        "estimate", lo=0.0, hi=1.0, unit="s", choices=("estimate",),
        doc="the engine lag the regressors pass the commands through: a number (known; 0 = "
            "the paper's model) or \"estimate\" (identified with the efficiencies)")
    engine_lag_max_s: float = param(0.3, lo=0.01, hi=1.0, unit="s",
                                    doc="upper end of the lag search range")
    engine_delay_max_s: float = param(
        0.06, lo=0.0, hi=0.5, unit="s",
        doc="upper end of the engine dead-time search, identified with the lag when "
            "engine_model_lag_s = \"estimate\" (0: no dead time modelled; with a known "
            "lag none is)")
    engine_lag_per_engine: bool = param(
        True, doc="with the lag estimated, also each engine's own (Gauss-Newton from the "
                  "common fit; kept when the data tell them apart, a likelihood ratio at "
                  "95 %)")
    covariance: str = param(
        "sandwich", choices=("sandwich", "paper"),
        doc="form of the estimate's reported covariance: per-harmonic residual power in a "
            "sandwich (holds under coloured residuals) or the paper's pooled Eq. 7")
    stencil_matched: bool = param(
        True, doc="pass the moment rows' regressors through what the five-point rate "
                  "stencil does to a thrust held over each IMU interval, as the measured "
                  "angular acceleration is (exact for held thrust); false: the paper's "
                  "regressors as they are, which read every efficiency 1-2 % low at 100 Hz")
    repeat_std_err: float = param(
        0.04, lo=0.0, hi=1.0,
        doc="fly the maneuver again, over up to repeat_periods periods, when an "
            "identified efficiency's standard error is above this (0: only for an "
            "implausible estimate); the longer window's estimate replaces the first")
    repeat_periods: int = param(
        3, lo=1, hi=10,
        doc="most periods a repeated maneuver flies back to back, as many as fit before "
            "the gate (an imprecise estimate is repeated only over more periods than it "
            "came from; 1: the one-period window again)")
    checkout_at_s: float | None = param(
        None, lo=0.0, hi=1e4, unit="s",
        doc="fly the maneuver once at this time on a healthy vehicle (a check-out, as in "
            "flight test): the efficiencies, biases and engine lag are identified before "
            "any failure, and the loops compensate the lag from then on (None: only at a "
            "failure)")
    closed_loop_lag: bool = param(
        True, doc="with the lag estimated and none identified (no maneuver flown, or a "
                  "failure flown on the detector's isolation), identify it in the vertical "
                  "descent from the loop's own throttles and IMU data: windows of "
                  "maneuver_T_s, nothing added to the throttles, the efficiencies held at "
                  "the model's; the attitude loop and the detector take a lag the data tell")


# Throttles kept from before the maneuver's window for the engine model [s] (>= 3 lags).
PRE_HISTORY_S = 1.0
# A lag identified from the closed loop's own data (no maneuver) is taken only at a
# standard error below this fraction of it: the loop's throttles are what its feedback
# made of the vehicle's motion, and a window of a calm descent tells little.
CLOSED_LOOP_LAG_REL_SE = 0.2
# ... and only a lag of at least this [s]: below the flight software's step it costs the
# loop little phase, and the lead for it (Tustin) has a pole near -1 that rings at the
# loop's Nyquist rate.
CLOSED_LOOP_LAG_MIN_S = 0.02
# A closed-loop window is fitted only when some engine's throttle moved by at least this
# standard deviation over it [-]: a calm descent tells no lag, and its fit would cost a
# healthy flight some 50 ms of its computer each window for nothing. Measured: the gate's
# transient on engines that do not lag, 0.03-0.07 (eight engines, six with an LN-200);
# the descents that limit-cycled on an uncompensated 0.1 s lag, 0.16-0.22.
CLOSED_LOOP_MIN_MOTION = 0.1


class Maneuver(Protocol):
    """What the flight software needs of the multisine it carries
    (``design.multisine.MultisineDesign`` is one)."""

    T_s: float
    amp: float

    def value(self, t_s: float) -> np.ndarray:
        """Throttle deviations (n,) at ``t_s`` since the maneuver began."""


class Adaptation:
    """Maneuver, on-board SLSFD and plant-model update after a failure is detected.

    Parameters
    ----------
    cfg : AdaptationConfig
    nominal_effectiveness : (3, n) nominal Q [N, N m per unit throttle]
    scales : (3,) row scales of the non-dimensional model
    imu_position_m, inertia_full_kgm2, mass_full_kg : vehicle knowledge for Eqs. 15-17
    imu_dt_s : IMU sample interval [s]
    lockout_efficiency : engines estimated below this are locked out
    maneuver : Maneuver, optional
        The multisine the lander carries; needed when ``cfg.enabled``.
    """

    def __init__(self, cfg: AdaptationConfig, nominal_effectiveness, scales, imu_position_m,
                 inertia_full_kgm2, mass_full_kg: float, imu_dt_s: float,
                 lockout_efficiency: float, maneuver: Maneuver | None = None):
        self.cfg = cfg
        self.q0 = np.asarray(nominal_effectiveness, float)
        self.scales = np.asarray(scales, float)
        self.rho = np.asarray(imu_position_m, float)
        self.inertia_per_kg = np.asarray(inertia_full_kgm2, float) / mass_full_kg
        self.dt = imu_dt_s
        self.lockout = lockout_efficiency
        self.n = self.q0.shape[1]
        if cfg.enabled and maneuver is None:
            raise ValueError("adaptation is enabled but no maneuver was handed over")
        if maneuver is not None and not (math.isclose(maneuver.T_s, cfg.maneuver_T_s)
                                         and math.isclose(maneuver.amp, cfg.maneuver_amp)):
            raise ValueError(f"the maneuver carried (T {maneuver.T_s:g} s, amp "
                             f"{maneuver.amp:g}) is not the configured one (T "
                             f"{cfg.maneuver_T_s:g} s, amp {cfg.maneuver_amp:g})")
        self.design = maneuver
        self.lag_fit = None  # the lag identified with the plant ("estimate")
        self.new_lag = None  # a lag just identified from the closed loop, not yet taken
        self.closed_loop_windows = 0  # closed-loop lag windows fitted
        self.passive = False  # the window is the closed loop's own (no maneuver)
        self.restarts = 0
        self.maneuvers = 0  # maneuvers flown (one per detected failure)
        self._history: deque = deque(maxlen=int(round(PRE_HISTORY_S / imu_dt_s)))
        self.start_s: float | None = None
        self.done = False
        self.result = None
        self.status = "idle"
        self._est = None
        self.periods = 1
        self._n_samples = int(round(cfg.maneuver_T_s / imu_dt_s))
        self._lit_seen = np.zeros(self.n, bool)
        self._held: dict[int, float] = {}  # engines a re-fit holds (index -> efficiency)
        # Engines whose efficiency is known, not estimated (index -> efficiency): a stuck
        # engine that cannot shut, lit at full whatever the command. Estimated, its
        # constant throttle is the bias's own column: no estimate (cond 1e16).
        self.known: dict[int, float] = {}
        self._window_u: list = []  # the throttles of the window's samples, as flown
        self._window_pre = None  # the history the completed window was fitted with

    @property
    def _running(self) -> bool:
        return self.start_s is not None and not self.done

    @property
    def active(self) -> bool:
        """A maneuver is being flown (its window open)."""
        return self._running and not self.passive

    @property
    def listening(self) -> bool:
        """A closed-loop lag window is open (nothing added to the throttles)."""
        return self._running and self.passive

    def listen_for_lag(self, time_s: float, interval: int, current_efficiency) -> None:
        """Open a window of the closed loop's own data to identify the engine lag from
        (``adaptation.closed_loop_lag``): nothing is added to the throttles, every
        efficiency is held at ``current_efficiency`` and the biases are fitted with the
        lag. A failure detected meanwhile starts its maneuver over it. When the window is
        complete it is fitted if its throttles moved (CLOSED_LOOP_MIN_MOTION), and a lag
        the data tell (estimated inside the range, at least CLOSED_LOOP_LAG_MIN_S, its
        standard error below CLOSED_LOOP_LAG_REL_SE of it) is left in ``new_lag`` (and
        ``lag_fit``); the plant model is not touched."""
        if not (self.cfg.enabled and self.cfg.closed_loop_lag and self.estimate_lag) or \
                self._running:
            return
        status = self.status  # the last maneuver's, which a lag window does not change
        self._begin(time_s, interval, current_efficiency, 1)
        self.passive = True
        self.status = status

    def stop_listening(self) -> None:
        """Close a closed-loop lag window unfitted (the vehicle it was reading changed)."""
        if self.listening:
            self._history.extend(self._window_u)
            self.done = True

    def start(self, time_s: float, interval: int = 0, current_efficiency=None,
              periods: int = 1) -> None:
        """Failure detected: begin the maneuver and the estimator (once).

        ``interval`` is the first IMU interval of the maneuver; the estimator takes the
        aligned samples from two intervals later (the five-point stencil needs two flown
        intervals on either side of a sample). ``current_efficiency`` (n,) is the model
        flown now: engines not lit over the window keep these values (no data).
        ``periods``: the multisine flown that many times back to back and the window as
        long (the estimate's standard errors fall as one over its square root; the
        harmonics stay those of one period, orthogonal over whole periods).
        """
        if not self.cfg.enabled or self.active:
            return  # one maneuver at a time; a later failure starts another
        if int(periods) < 1:
            raise ValueError(f"periods = {periods!r}: must be an integer >= 1")
        self._begin(time_s, interval, current_efficiency, int(periods))
        self.maneuvers += 1

    def restart(self, time_s: float, interval: int, current_efficiency=None) -> None:
        """Fly the maneuver again from ``time_s`` (the lit set changed under it)."""
        if not self.active:
            return
        self._begin(time_s, interval, current_efficiency, self.periods)
        self.restarts += 1

    @property
    def lit_over_window(self) -> np.ndarray:
        """(n,) bool: engines commanded lit during the current (or last) window."""
        return self._lit_seen.copy()

    @property
    def window_s(self) -> float:
        """Length of the maneuver being flown (or last flown) [s]."""
        return self.periods * self.cfg.maneuver_T_s

    def _begin(self, time_s: float, interval: int, current_efficiency, periods: int) -> None:
        if self._running:
            # A window cut short (a maneuver over a closed-loop window, or one flown again
            # from the start): the throttles it took are the history the engine model
            # runs through first.
            self._history.extend(self._window_u)
        self._window_u = []
        self._window_pre = None
        self.passive = False
        self.periods = periods
        self._n_samples = int(round(periods * self.cfg.maneuver_T_s / self.dt))
        self.current_eff = (np.ones(self.n) if current_efficiency is None
                            else np.asarray(current_efficiency, float).copy())
        self._lit_seen = np.zeros(self.n, bool)
        self._held = {}
        self.done = False
        self.start_s = time_s
        self._first = int(interval) + 2
        freqs = harmonic_frequencies(self.cfg.maneuver_T_s, 12.0, 2.0 / self.cfg.maneuver_T_s)
        self._est = SLSFD(freqs, self.dt, covariance=self.cfg.covariance)
        self._seen = 0
        self._lagged = None
        self._samples = []
        self._ahead = []
        self.status = "maneuver"

    def excitation(self, time_s: float) -> np.ndarray:
        """Throttle deviations to add now (zeros outside the maneuver)."""
        if not self.active:
            return np.zeros(self.n)
        t = time_s - self.start_s
        if not 0.0 <= t < self.window_s:
            # Before the window (a maneuver flown on an isolation starts after the engines
            # settle) and after it: nothing.
            return np.zeros(self.n)
        # One period's multisine, flown again each period (value is zero outside one).
        return self.design.value(t - self.cfg.maneuver_T_s * min(
            math.floor(t / self.cfg.maneuver_T_s), self.periods - 1))

    def on_sample(self, s, interval: int, mass_kg: float, ahead=()):
        """Feed one aligned sample (of IMU interval ``interval``); returns the SLSFD
        estimate when the maneuver's window is complete, else None. ``ahead``: the
        throttles held over the two intervals after this sample's (the rate stencil
        reaches them; needed with ``stencil_matched``)."""
        if not self._running or interval < self._first:
            # The throttles flown before the window: the engine model runs through them,
            # so that the window does not start on engines assumed settled.
            self._history.append(np.asarray(s.throttle, float).copy())
            return None
        inertia = self.inertia_per_kg * mass_kg
        z = measurement(s, mass_kg, inertia, self.rho, self.scales)
        throttle = s.throttle
        self._lit_seen |= np.asarray(throttle) > 0.0
        self._window_u.append(np.asarray(throttle, float).copy())
        if self.estimate_lag or self.cfg.stencil_matched:
            self._samples.append((self._window_u[-1], z))
            self._seen += 1
            if self._seen < self._n_samples:
                return None
            self._ahead = [np.asarray(t, float).copy() for t in ahead]
            return self._complete(self._finish_with_lag if self.estimate_lag
                                  else self._finish_known)
        if self.cfg.engine_model_lag_s > 0.0:
            # The known engine model, run in the time domain on the commands: exact from
            # the first sample (the engines start the window settled on the pre-maneuver
            # throttle), where a per-frequency gain holds only in periodic steady state.
            # What the IMU sees over an interval is the lagged thrust's mean over it.
            u = np.asarray(throttle, float)
            if self._lagged is None:
                self._lagged = u.copy()
                for h in self._history:  # run the model through what was flown before
                    self._lagged = h + (self._lagged - h) * math.exp(
                        -self.dt / self.cfg.engine_model_lag_s)
            decay = np.exp(-self.dt / self.cfg.engine_model_lag_s)
            x0 = self._lagged
            self._lagged = u + (x0 - u) * decay
            throttle = u + (x0 - u) * self.cfg.engine_model_lag_s / self.dt * (1.0 - decay)
        self._est.update(regressor(throttle, self.q0, self.scales), z)
        self._seen += 1
        if self._seen < self._n_samples:
            return None
        return self._complete(self._solve)

    def _complete(self, finish):
        """Fit the completed window with ``finish``, then hand its throttles to the
        engine model's history. Why: a maneuver flown again straight after it (an
        imprecise or implausible estimate) ran its engine model from the throttles flown
        before the first window, seconds stale: an artificial transient at the window's
        start that the fit's common-lag transient could not take (eight engines lagging
        0.13 s +- 25 % behind 0.03 s, engine 8 stuck at 9.6 and 27.9 s: a good first
        estimate, then repeats reading the lag 0.107 s and the engines at 0.67-0.98, and a
        tumble in the vertical descent). A re-fit of the window keeps the history it was
        fitted with."""
        try:
            return finish()
        finally:
            if not self.passive:
                self._window_pre = np.array(self._history) if self._history else \
                    np.empty((0, self.n))
                self._history.extend(self._window_u)

    def _solve(self):
        """The window is complete: SLSFD's estimate on what it was fed (None, with the
        reason in ``status``, if there is none)."""
        self.done = True
        try:
            self.result = self._est.solve(fixed=self._fixed())
        except NoEstimate as exc:
            self.status = f"no estimate: {exc}"
            return None
        self.status = "identified"
        return self.result

    def _window(self):
        """``(u, z, pre, post)`` of the window: throttles (N, n) and measurements (N, 3)
        flown, with the throttles before (M, n) and after it (P, n)."""
        u = np.array([t for t, _ in self._samples])
        z = np.array([m for _, m in self._samples])
        if self._window_pre is not None:  # a re-fit: the history the window had
            pre = self._window_pre
        else:
            pre = np.array(self._history) if self._history else np.empty((0, self.n))
        post = np.array(self._ahead) if self._ahead else np.empty((0, self.n))
        return u, z, pre, post

    def _finish_known(self):
        """The window is complete, the engine lag known (0: thrust = command): SLSFD on
        the engine model's response, the moment rows through the rate stencil."""
        u, z, pre, post = self._window()
        response = engine_response(np.concatenate([pre, u, post]),
                                   float(self.cfg.engine_model_lag_s), self.dt)
        xs = window_regressors(lambda th: regressor(th, self.q0, self.scales), response,
                               len(pre), len(u), MOMENT_ROWS)
        for x, m in zip(xs, z, strict=True):
            self._est.update(x, m)
        return self._solve()

    def _fixed(self) -> dict:
        """Engines not lit over the window: no data, they keep the current model's value
        (every engine in a closed-loop lag window); those known (:attr:`known`); and those
        a re-fit holds."""
        held = np.ones(self.n, bool) if self.passive else ~self._lit_seen
        fixed = {int(i): float(self.current_eff[i]) for i in np.nonzero(held)[0]}
        fixed.update(self.known)
        fixed.update(self._held)
        return fixed

    def refit(self, held: dict):
        """The last maneuver's window solved again with the engines in ``held`` (index ->
        efficiency) held at those values and the rest estimated with them (the lag too,
        when it is estimated); the new estimate (None, with the reason in ``status``, if
        there is none). Why: an estimate that puts an engine far outside [0, 1] with no
        time to fly the maneuver again is better solved on what is known of it."""
        if self.result is None or self._running or self.passive:
            # (after a closed-loop window the samples kept are that window's)
            raise RuntimeError("refit needs a completed maneuver's window")
        self._held = {int(i): float(v) for i, v in held.items()}
        try:
            return self._finish_with_lag() if self.estimate_lag else self._solve()
        finally:
            self._held = {}

    @property
    def estimate_lag(self) -> bool:
        return self.cfg.engine_model_lag_s == "estimate"

    def _finish_with_lag(self):
        """The window is complete: efficiencies, biases and the lag by variable projection
        (:func:`sysid.fit_with_lag`)."""
        self.done = True
        freqs = harmonic_frequencies(self.cfg.maneuver_T_s, 12.0, 2.0 / self.cfg.maneuver_T_s)
        u, z, pre, post = self._window()
        shared = dict(pre_throttles=pre if len(pre) else None,
                      fixed=self._fixed(), transient=True, covariance=self.cfg.covariance)
        if self.cfg.stencil_matched:
            shared.update(post_throttles=post, stencil_rows=MOMENT_ROWS)
        lag_range = (0.0, self.cfg.engine_lag_max_s)

        def reg(th):
            return regressor(th, self.q0, self.scales)

        if self.passive:
            self._closed_loop_window(freqs, u, z, reg, lag_range, shared)
            return None
        try:
            fit = fit_with_lag(freqs, self.dt, u, z, reg, lag_range,
                               delay_range_s=(0.0, self.cfg.engine_delay_max_s), **shared)
        except NoEstimate as exc:
            self.status = f"no estimate: {exc}"
            return None
        if self.cfg.engine_lag_per_engine and fit.status != "not identifiable":
            taus, delay, res, accepted = per_engine_lags(
                freqs, self.dt, u, z, reg, fit, lag_range_s=lag_range,
                delay_max_s=self.cfg.engine_delay_max_s, **shared)
            if accepted:
                fit = replace(fit, result=res, delay_s=delay,
                              lags_s=tuple(float(t) for t in taus))
        self.lag_fit = fit
        self.result = fit.result
        self.status = "identified"
        return self.result

    def _closed_loop_window(self, freqs, u, z, reg, lag_range, shared) -> None:
        """A closed-loop window is complete: fit it if its throttles moved enough to tell
        a lag (a calm descent's do not, and its fit is skipped), then hand its throttles to
        the engine model's history (a maneuver after it starts from them)."""
        try:
            if float(np.std(u, axis=0).max()) >= CLOSED_LOOP_MIN_MOTION:
                try:
                    fit = fit_with_lag(freqs, self.dt, u, z, reg, lag_range,
                                       delay_range_s=(0.0, self.cfg.engine_delay_max_s),
                                       **shared)
                except NoEstimate:
                    self.closed_loop_windows += 1
                else:
                    self._take_closed_loop_lag(fit)
        finally:
            self._history.extend(u)

    def _take_closed_loop_lag(self, fit) -> None:
        """A closed-loop window's fit: its lag kept only if the data tell it (the
        efficiencies were held; the fit's biases and efficiencies are not an estimate) and
        it is worth compensating (CLOSED_LOOP_LAG_MIN_S)."""
        self.closed_loop_windows += 1
        told = fit.status == "estimated" and math.isfinite(fit.lag_std_err_s) and \
            fit.lag_std_err_s <= CLOSED_LOOP_LAG_REL_SE * fit.lag_s and \
            fit.lag_s >= CLOSED_LOOP_LAG_MIN_S
        if not told:
            return
        self.lag_fit = self.new_lag = fit
