"""Pitch and yaw attitude control by differential throttle.

The controlled quantity is the pointing of the thrust axis (body +x): the error is the
rotation, in body axes, that carries +x onto the guidance direction; only its y (pitch) and
z (yaw) parts are controlled. Roll is not controllable by the fixed engines (paper IV.A): it
is assumed held by an RCS outside this software (the simulation models an ideal roll-rate
damper), and with Iyy = Izz and engines parallel to +x no roll torque arises anyway.

The law is PID on the pointing error with rate feed-forward of the guidance direction,
scaled by the estimated inertia, plus the gyroscopic term, so the closed loop is
``theta'' + 2 zeta wn theta' + wn^2 theta + ki int(theta) = 0`` on each axis.

Engines that answer with a first-order lag ``tau`` cost the loop ``atan(w tau)`` of phase
at crossover (18 deg at 3.25 rad/s and 0.1 s, where the margin is 56 deg without it). When
the flight software knows the lag (given, or identified with the efficiencies), the
commanded angular acceleration passes through the lead ``(tau s + 1) / (r tau s + 1)``
(Tustin at the flight-software rate; ``r = control.lead_ratio``): its zero cancels the
engine's pole, leaving a pole at ``1 / (r tau)``, four times faster at the default.
``gnc.linear_analysis`` analyses the same compensated loop. With a lag compensated, the rate
feed-forward of the guidance direction (outside the loop the lead compensates) passes a
first-order low-pass of ``FEED_SMOOTH_S`` before the lead. Why: the feed-forward
differentiates the guidance direction at the loop rate, and the lead's gain at the Nyquist
rate is ``1 / lead_ratio`` whatever the lag; through it an LN-200's navigated velocity made
the four-engine vertical descent's moment command flip sign each step (some 100 kN m),
which the throttle floor turned into thrust, and the vehicle climbed until its propellant
ran out. Added after the lead instead, the feed-forward lost the lead's phase on the gate's
turn, and on 0.11-0.13 s lags the same descent sank at 1.2-1.4 m/s.

From the vertical-descent gate on, four engines near the bottom of their range fly the loop;
their differential throttle saturates at the floor, and with slew-limited or lagging engines
the saturated loop at the gravity turn's bandwidth falls into a pitch / thrust limit cycle
(measured: no nominal landing with a 2 /s slew limit at 2 rad/s). Two things stop it: the
integral does not wind up on an axis the allocation could not meet (conditional
integration, ``saturated`` set by the flight software from the allocation's unmet axes),
and the vertical descent runs at ``control.vd_natural_frequency_radps`` (1.75 rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gnc.config import ControlConfig
from gnc.fastmath import cross, norm

# With a lag compensated, the rate feed-forward passes a first-order low-pass of this time
# constant [s] before the lead (see the module docstring).
FEED_SMOOTH_S = 0.05


@dataclass(frozen=True)
class Gains:
    """PID gains on angle: alpha = kp e + ki int(e) + kd (w_des - w) [1/s^2, 1/s^3, 1/s]."""

    kp: float
    ki: float
    kd: float

    @classmethod
    def from_config(cls, cfg: ControlConfig, natural_frequency_radps: float | None = None
                    ) -> Gains:
        wn = cfg.natural_frequency_radps if natural_frequency_radps is None else \
            natural_frequency_radps
        kp = wn * wn
        return cls(kp=kp, ki=kp * wn * cfg.integral_ratio, kd=2.0 * cfg.damping * wn)


def pointing_error(desired_body: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] (body axes) that carries body +x onto ``desired_body``."""
    d = desired_body / norm(desired_body)
    axis = np.array([0.0, -d[2], d[1]])  # +x cross d
    s = norm(axis)
    if s < 1e-12:
        return np.zeros(3) if d[0] > 0 else np.array([0.0, math.pi, 0.0])
    return axis / s * math.atan2(s, d[0])


class AttitudeController:
    """PID attitude controller for the pitch and yaw axes.

    Parameters
    ----------
    cfg : ControlConfig
    inertia_full_kgm2 : (3,)
        Principal inertia at the full mass [kg m^2].
    mass_full_kg : float
        Mass at which ``inertia_full_kgm2`` holds; inertia scales linearly with mass.
    """

    integral_limit_rad_s = 0.2
    feedforward_limit_radps = 0.2

    def __init__(self, cfg: ControlConfig, inertia_full_kgm2, mass_full_kg: float,
                 compiled: bool = False):
        self.cfg = cfg
        self.gains = Gains.from_config(cfg)
        self.dt = 1.0 / cfg.fsw_hz
        self.inertia_per_kg = np.asarray(inertia_full_kgm2, float) / mass_full_kg
        self.integral = np.zeros(3)
        self._prev_dir: np.ndarray | None = None
        self.last_error = np.zeros(3)  # pointing error of the last step [rad], body axes
        self.lead_ratio = cfg.lead_ratio
        self.engine_lag_s = 0.0  # the lag compensated for (0: none)
        self._lead_in: np.ndarray | None = None
        self._lead_out: np.ndarray | None = None
        self._feed: np.ndarray | None = None  # the smoothed feed-forward, with a lead
        self.saturated = None  # (3,) bool: axes the last allocation could not meet
        self._kernel = None
        if compiled:
            from gnc import control_kernels as k
            self._kernel = k.moment_command
            self._state = np.zeros(k.STATE)  # the state, in one array (control_kernels)
            self.integral = self._state[k.INTEGRAL:k.INTEGRAL + 3]
            self.last_error = self._state[k.LAST_ERROR:k.LAST_ERROR + 3]
            self._has_prev = k.HAS_PREV
            self._no_saturation = np.zeros(3, bool)

    def set_engine_lag(self, lag_s: float) -> None:
        """Compensate an engine lag of ``lag_s`` seconds from the next step (0: none)."""
        lag_s = float(lag_s)
        if not (math.isfinite(lag_s) and lag_s >= 0.0):
            raise ValueError(f"lag_s = {lag_s!r}: must be finite and >= 0 s")
        self.engine_lag_s = lag_s

    def _lead(self, alpha: np.ndarray) -> np.ndarray:
        tau = self.engine_lag_s
        if tau <= 0.0 or self.lead_ratio >= 1.0:
            self._lead_in = self._lead_out = None
            return alpha
        if self._lead_in is None:  # start settled: no kick on the first step
            self._lead_in, self._lead_out = alpha.copy(), alpha.copy()
        a = 2.0 * tau / self.dt
        b = 2.0 * self.lead_ratio * tau / self.dt
        out = ((1.0 + a) * alpha + (1.0 - a) * self._lead_in
               - (1.0 - b) * self._lead_out) / (1.0 + b)
        self._lead_in, self._lead_out = alpha.copy(), out
        return out

    def use_vertical_descent_gains(self) -> None:
        """From the gate on: the loop at ``control.vd_natural_frequency_radps``."""
        self.gains = Gains.from_config(self.cfg, self.cfg.vd_natural_frequency_radps)

    def reset_integrator(self) -> None:
        """Zero the integral and forget the last direction (a new phase starts)."""
        self.integral[:] = 0.0
        self._prev_dir = None
        if self._kernel is not None:
            self._state[self._has_prev] = 0.0

    def moment_command(self, direction_inertial: np.ndarray, dcm_body_to_inertial: np.ndarray,
                       omega_radps: np.ndarray, mass_kg: float) -> np.ndarray:
        """Commanded body moment [N m] (x component always 0).

        Parameters
        ----------
        direction_inertial : (3,) desired thrust axis, unit, inertial
        dcm_body_to_inertial : (3, 3)
        omega_radps : (3,) measured body rates
        mass_kg : float, estimated mass (for the inertia)
        """
        g = self.gains
        if self._kernel is not None:
            moment = np.empty(3)
            sat = self.saturated
            self._kernel(np.asarray(direction_inertial, float), dcm_body_to_inertial,
                         np.asarray(omega_radps, float), float(mass_kg), g.kp, g.ki, g.kd,
                         self.dt, self.feedforward_limit_radps, self.integral_limit_rad_s,
                         self.inertia_per_kg, self._no_saturation if sat is None else sat,
                         sat is not None, self.engine_lag_s, self.lead_ratio, FEED_SMOOTH_S,
                         self._state,
                         moment)
            return moment
        if not (np.isfinite(direction_inertial).all() and np.isfinite(omega_radps).all()):
            # A corrupt input must not poison the integrator or the feed-forward memory:
            # say so with a non-finite command, which the allocator refuses and answers
            # by holding its previous solution.
            return np.full(3, np.nan)
        d_body = dcm_body_to_inertial.T @ direction_inertial
        err = pointing_error(d_body)
        self.last_error = err
        if self._prev_dir is None:
            w_des_i = np.zeros(3)
        else:
            # Rate feed-forward of the guidance direction; limited so that a jump of the
            # command (as at the vertical-descent gate) is not read as a fast rotation.
            w_des_i = cross(self._prev_dir, direction_inertial) / self.dt
            rate = norm(w_des_i)
            if rate > self.feedforward_limit_radps:
                w_des_i *= self.feedforward_limit_radps / rate
        self._prev_dir = direction_inertial.copy()
        w_des = dcm_body_to_inertial.T @ w_des_i
        step = err * self.dt
        if self.saturated is not None:
            # Conditional integration (anti-windup): an axis the allocation could not meet
            # last step does not wind its integral further the same way.
            step = np.where(self.saturated & (np.sign(err) == np.sign(self.integral)), 0.0, step)
        self.integral = np.clip(self.integral + step, -self.integral_limit_rad_s,
                                self.integral_limit_rad_s)
        # With a lead, the feed-forward is smoothed first (why: the module docstring).
        if self.engine_lag_s > 0.0 and self.lead_ratio < 1.0:
            ff = g.kd * w_des
            if self._lead_in is None:
                self._feed = ff
            else:
                self._feed = self._feed + self.dt / (FEED_SMOOTH_S + self.dt) * (ff - self._feed)
            alpha = self._lead(g.kp * err + g.ki * self.integral - g.kd * omega_radps
                               + self._feed)
        else:
            alpha = self._lead(g.kp * err + g.ki * self.integral + g.kd * (w_des - omega_radps))
        inertia = self.inertia_per_kg * mass_kg
        moment = inertia * alpha + cross(omega_radps, inertia * omega_radps)
        moment[0] = 0.0
        return moment
