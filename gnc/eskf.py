r"""Error-state (multiplicative) Kalman filter: strapdown IMU aided by a landing radar.

The nominal state is propagated by the strapdown mechanisation of
:class:`gnc.navigation.StrapdownNavigator` on bias-corrected IMU increments; the filter
carries the covariance of the 16-element error state

    x = [dr (3), dv (3), dtheta (3), db_a (3), db_g (3), db_alt (1)]

(position and velocity of the IMU point, inertial [m, m/s]; attitude error as a body-axis
rotation vector, ``q_true = q_nav * exp(dtheta)``; accelerometer and gyro biases [m/s^2,
rad/s]; the altimeter's constant range bias [m], unobservable against altitude and carried
so that the covariance says so). Error dynamics (J. Sola, "Quaternion kinematics for the
error-state Kalman filter", 2017, Sec. 5.3, in the local-angular-error form):

    dr'     = dv
    dv'     = G dr - C [f x] dtheta - C db_a - C n_a
    dtheta' = -[w x] dtheta - db_g - n_g
    db_a'   = n_ba,  db_g' = n_bg

with ``G`` the point-mass gravity gradient. The transition is ``I + F dt`` per IMU sample
(10 ms; the fastest error dynamics, attitude at ~0.3 rad/s, make the second-order term
~1e-5). Radar updates: each valid beam's slant range and line-of-sight velocity
(:mod:`gnc.radar_model`) with the datasheet noise, refused beam by beam when the
normalised innovation squared exceeds the gate, applied in Joseph form; the error is then
injected into the nominal state and reset to zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gnc import fastmath as quat
from gnc.navigation import NavState, StrapdownNavigator
from gnc.planet import PlanetModel
from gnc.radar_model import (
    ALTIMETER,
    VELOCIMETER,
    RadarMeasurement,
    RadarModel,
    range_and_jacobian,
    skew,
)

N_ERR = 16
_I3 = np.diag_indices(3)
_DIAG = np.diag_indices(N_ERR)
R, V, TH, BA, BG, BALT = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                          slice(12, 15), slice(15, 16))


@dataclass(frozen=True)
class FilterNoise:
    """The filter's noise model (datasheet figures, SI, 1-sigma).

    Attributes
    ----------
    accel_noise_mps2_rthz, gyro_noise_radps_rthz : white-noise densities
    accel_bias_mps2, gyro_bias_radps : prior 1-sigma of the constant biases
    accel_bias_walk_mps2_rts, gyro_bias_walk_radps_rts : bias random walks
    """

    accel_noise_mps2_rthz: float
    gyro_noise_radps_rthz: float
    accel_bias_mps2: float
    gyro_bias_radps: float
    accel_bias_walk_mps2_rts: float = 0.0
    gyro_bias_walk_radps_rts: float = 0.0


@dataclass(frozen=True)
class InitialSigma:
    """1-sigma prior per axis of position [m], velocity [m/s] and attitude [rad]."""

    position_m: float
    velocity_mps: float
    attitude_rad: float


class ErrorStateKalmanFilter:
    """Strapdown navigation with radar aiding; a drop-in for the strapdown navigator.

    Parameters
    ----------
    planet : PlanetModel
    imu_position_m : (3,) IMU from the CoM, body axes [m]
    r_m, v_mps, q, omega_radps
        The initial estimate of the CoM state (inertial), attitude and body rates.
    noise : FilterNoise
    initial : InitialSigma
    radar : RadarModel or None
        The radar datasheet; ``None``: no aiding (the filter then only propagates).
    innovation_gate : float
        Largest normalised innovation squared of a beam that is accepted.
    compiled : bool
        Propagate the nominal state with the compiled strapdown step.
    """

    def __init__(self, planet: PlanetModel, imu_position_m, r_m, v_mps, q, omega_radps,
                 noise: FilterNoise, initial: InitialSigma, radar: RadarModel | None = None,
                 innovation_gate: float = 25.0, time_s: float = 0.0, compiled: bool = False):
        self.core = StrapdownNavigator(planet, imu_position_m, r_m, v_mps, q, omega_radps,
                                       time_s, compiled=compiled)
        self.planet = planet
        self.noise = noise
        self.radar = radar
        self.gate = float(innovation_gate)
        self.bias_accel_mps2 = np.zeros(3)
        self.bias_gyro_radps = np.zeros(3)
        self.bias_altimeter_m = 0.0
        p = np.zeros(N_ERR)
        p[R] = initial.position_m ** 2
        p[V] = initial.velocity_mps ** 2
        p[TH] = initial.attitude_rad ** 2
        p[BA] = noise.accel_bias_mps2 ** 2
        p[BG] = noise.gyro_bias_radps ** 2
        p[BALT] = radar.altimeter_bias_m ** 2 if radar is not None else 0.0
        self.P = np.diag(p)
        self._dt = None  # step size the fixed part of the transition was built for
        # Counters for the run summary and consistency checks.
        self.updates = {ALTIMETER: 0, VELOCIMETER: 0}
        self.refused = {ALTIMETER: 0, VELOCIMETER: 0}
        # (kind, NIS, beams) of each applied update, for consistency checks.
        self.nis_log: list[tuple[str, float, int]] = []
        lever = radar.position_m - self.core.lever if radar is not None else np.zeros(3)
        self._offset = np.asarray(lever, float)  # antenna from the IMU point, body axes
        # Constants of the velocimeter rows, built once rather than per beam.
        self._omega_p = planet.omega_vec()
        self._skew_omega_p = skew(self._omega_p)
        self._skew_offset = skew(self._offset)

    # -- the navigator interface ----------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.core.time_s

    def state(self) -> NavState:
        return self.core.state()

    def corrected(self, dv_mps, dtheta_rad, dt_s: float):
        """IMU increments with the estimated biases taken out."""
        return (np.asarray(dv_mps, float) - self.bias_accel_mps2 * dt_s,
                np.asarray(dtheta_rad, float) - self.bias_gyro_radps * dt_s)

    def update(self, dv_mps, dtheta_rad, dt_s: float) -> None:
        """Propagate the nominal state and the covariance over one IMU interval."""
        dv, dth = self.corrected(dv_mps, dtheta_rad, dt_s)
        self.core.update(dv, dth, dt_s)
        c = np.array(quat.dcm(self.core.q))
        f = dv / dt_s
        w = self.core.omega
        r = self.core.r
        rn = math.sqrt(float(r @ r))
        k = self.planet.mu_m3ps2 / rn ** 3
        grad = (3.0 * k / (rn * rn)) * np.outer(r, r)
        grad[_I3] -= k
        phi = self._transition(dt_s)
        phi[V, R] = grad * dt_s
        phi[V, TH] = (c @ skew(f)) * -dt_s
        phi[V, BA] = c * -dt_s
        phi[TH, TH] = skew(w) * -dt_s
        phi[TH, TH][_I3] += 1.0
        self.P = phi @ self.P @ phi.T
        self.P[_DIAG] += self._q

    def _transition(self, dt_s: float) -> np.ndarray:
        """The transition's fixed entries (and the process noise) for this step size."""
        if dt_s != self._dt:
            self._dt = dt_s
            self._phi = np.eye(N_ERR)
            self._phi[R, V] = np.eye(3) * dt_s
            self._phi[TH, BG] = -np.eye(3) * dt_s
            n = self.noise
            self._q = np.zeros(N_ERR)
            self._q[V] = n.accel_noise_mps2_rthz ** 2 * dt_s
            self._q[TH] = n.gyro_noise_radps_rthz ** 2 * dt_s
            self._q[BA] = n.accel_bias_walk_mps2_rts ** 2 * dt_s
            self._q[BG] = n.gyro_bias_walk_radps_rts ** 2 * dt_s
        return self._phi

    # -- radar updates --------------------------------------------------------------------
    def on_radar(self, meas: RadarMeasurement) -> None:
        """Update on one radar sample (each returned beam a scalar measurement)."""
        if self.radar is None or not len(meas.beams):
            return
        rows, nus, variances = [], [], []
        c = np.array(quat.dcm(self.core.q))
        p = self.core.r + c @ self._offset
        for b, y in zip(meas.beams, meas.values, strict=True):
            h = np.zeros(N_ERR)
            if meas.kind == ALTIMETER:
                beam = self.radar.altimeter_beams[b]
                rho, d_p, d_th = range_and_jacobian(p, c, beam, self._offset,
                                                    self.planet.site_radius_m)
                if not math.isfinite(rho):
                    continue
                pred = rho + self.bias_altimeter_m
                sigma = float(self.radar.altimeter_sigma_m(rho))
                h[R], h[TH], h[BALT] = d_p, d_th, 1.0
            else:
                beam = self.radar.velocimeter_beams[b]
                pred, h = self._velocity_row(p, c, beam)
                sigma = float(self.radar.velocimeter_sigma_mps(pred))
            nu = float(y) - pred
            var = sigma * sigma
            s = float(h @ self.P @ h) + var
            if nu * nu / s > self.gate:
                self.refused[meas.kind] += 1
                continue
            rows.append(h)
            nus.append(nu)
            variances.append(var)
        if not rows:
            return
        nis = self._correct(np.array(rows), np.array(nus), np.diag(variances))
        self.nis_log.append((meas.kind, nis, len(rows)))
        self.updates[meas.kind] += 1

    def _velocity_row(self, p, c, beam):
        """Predicted line-of-sight velocity of a beam and its row of H."""
        u = c @ beam
        wxd = quat.cross(self.core.omega, self._offset)
        w = self.core.v + c @ wxd - quat.cross(self._omega_p, p)
        h = np.zeros(N_ERR)
        sk_o = self._skew_omega_p
        c_off = c @ self._skew_offset
        h[R] = -(u @ sk_o)
        h[V] = u
        h[TH] = -(w @ c @ skew(beam)) - (u @ c @ skew(wxd)) + (u @ sk_o @ c_off)
        h[BG] = u @ c_off
        return float(u @ w), h

    def _correct(self, h: np.ndarray, nu: np.ndarray, r: np.ndarray) -> float:
        """Apply one batch update; return its normalised innovation squared."""
        ph = self.P @ h.T
        s = h @ ph + r
        k = np.linalg.solve(s, ph.T).T
        dx = k @ nu
        ikh = np.eye(N_ERR) - k @ h
        self.P = ikh @ self.P @ ikh.T + k @ r @ k.T
        self.P = 0.5 * (self.P + self.P.T)
        self._inject(dx)
        return float(nu @ np.linalg.solve(s, nu))

    def _inject(self, dx: np.ndarray) -> None:
        core = self.core
        core.r = core.r + dx[R]
        core.v = core.v + dx[V]
        core.q = quat.normalize(quat.multiply(core.q, quat.from_rotvec(tuple(dx[TH]))))
        self.bias_accel_mps2 = self.bias_accel_mps2 + dx[BA]
        self.bias_gyro_radps = self.bias_gyro_radps + dx[BG]
        self.bias_altimeter_m += float(dx[15])
        # The reset Jacobian of the attitude error, I - [dtheta/2 x], is first order in a
        # correction of ~1e-4 rad: left out.

    # -- consistency checks ---------------------------------------------------------------
    def error_of(self, r_imu_m, v_imu_mps, q_true, accel_bias_mps2, gyro_bias_radps,
                 altimeter_bias_m: float = 0.0) -> np.ndarray:
        """The true error state, given the truth (tests and studies: NEES)."""
        dq = quat.multiply(_conj(self.core.q), tuple(q_true))
        if dq[3] < 0.0:
            dq = tuple(-c for c in dq)
        vec = np.array(dq[:3])
        sn = float(np.linalg.norm(vec))
        th = 2.0 * math.atan2(sn, dq[3]) * vec / sn if sn > 1e-15 else 2.0 * vec
        return np.concatenate([np.asarray(r_imu_m) - self.core.r,
                               np.asarray(v_imu_mps) - self.core.v, th,
                               np.asarray(accel_bias_mps2) - self.bias_accel_mps2,
                               np.asarray(gyro_bias_radps) - self.bias_gyro_radps,
                               [altimeter_bias_m - self.bias_altimeter_m]])


def _conj(q):
    return (-q[0], -q[1], -q[2], q[3])
