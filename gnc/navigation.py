"""Strapdown navigation: the paper's IMU propagator, flown on IMU increments.

The IMU reports, every sample, the velocity increment ``dv`` [m/s] (integrated specific
force at the IMU, body axes) and the angle increment ``dtheta`` [rad]. The propagator
integrates the IMU point in the inertial frame with the flight software's own gravity model
and turns it into the centre-of-mass state with the known lever arm. Guidance and control
fly on this state, so IMU errors reach the touchdown conditions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gnc import fastmath as quat
from gnc.planet import PlanetModel


class NavState(NamedTuple):
    """Navigated state of the centre of mass.

    Attributes
    ----------
    time_s : float
    r_m, v_mps : (3,) inertial position [m] and velocity [m/s]
    q : (4,) attitude body -> inertial, scalar last
    omega_radps : (3,) body rates [rad/s], from the last gyro sample
    dcm : (3, 3) body -> inertial rotation matrix
    """

    time_s: float
    r_m: np.ndarray
    v_mps: np.ndarray
    q: tuple
    omega_radps: np.ndarray
    dcm: np.ndarray


class StrapdownNavigator:
    """Propagate position, velocity and attitude from IMU increments.

    Parameters
    ----------
    planet : PlanetModel
        Gravity model used for propagation.
    imu_position_m : (3,)
        IMU location from the CoM, body axes [m].
    r_m, v_mps, q, omega_radps
        Known initial CoM state (inertial), attitude (body -> inertial) and body rates.
    compiled : bool
        Propagate with :mod:`gnc.navigation_kernels` (numba), the same arithmetic.
    """

    def __init__(self, planet: PlanetModel, imu_position_m, r_m, v_mps, q, omega_radps,
                 time_s: float = 0.0, compiled: bool = False):
        self.planet = planet
        self._kernel = self._com_kernel = None
        if compiled:
            # The kernels themselves: the attitude is kept as a tuple of floats, which is
            # what they take (their wrappers' conversions cost a microsecond a step).
            from gnc.navigation_kernels import _com_state_into, _step_into
            self._kernel, self._com_kernel = _step_into, _com_state_into
            self._gravity_params = (float(planet.mu_m3ps2), float(planet.radius_m),
                                    float(planet.j2))
        self.lever = np.asarray(imu_position_m, float)
        self.q = quat.normalize(tuple(q))
        c = np.array(quat.dcm(self.q))
        w = np.asarray(omega_radps, float)
        self.r = np.asarray(r_m, float) + c @ self.lever
        self.v = np.asarray(v_mps, float) + c @ quat.cross(w, self.lever)
        self.omega = w
        self.time_s = time_s

    def update(self, dv_mps, dtheta_rad, dt_s: float) -> None:
        """Propagate over one IMU interval of ``dt_s`` seconds."""
        if self._kernel is not None:
            # New arrays each step (a state handed out is never written in place).
            r, v, w = np.empty(3), np.empty(3), np.empty(3)
            self.q = self._kernel(self.r, self.v, self.q, np.asarray(dv_mps, dtype=np.float64),
                                  np.asarray(dtheta_rad, dtype=np.float64), float(dt_s),
                                  *self._gravity_params, r, v, w)
            self.r, self.v, self.omega = r, v, w
            self.time_s += dt_s
            return
        # Plain floats: this runs at the IMU rate, where numpy's per-call cost dominates.
        dth = (float(dtheta_rad[0]), float(dtheta_rad[1]), float(dtheta_rad[2]))
        half = quat.multiply(self.q, quat.from_rotvec((0.5 * dth[0], 0.5 * dth[1],
                                                        0.5 * dth[2])))
        c = quat.dcm(half)
        dvx, dvy, dvz = float(dv_mps[0]), float(dv_mps[1]), float(dv_mps[2])
        rx, ry, rz = self.r.tolist()
        vx, vy, vz = self.v.tolist()
        h = 0.5 * dt_s
        gx, gy, gz = self.planet.gravity_xyz(rx + h * vx, ry + h * vy, rz + h * vz)
        nx = vx + c[0][0] * dvx + c[0][1] * dvy + c[0][2] * dvz + gx * dt_s
        ny = vy + c[1][0] * dvx + c[1][1] * dvy + c[1][2] * dvz + gy * dt_s
        nz = vz + c[2][0] * dvx + c[2][1] * dvy + c[2][2] * dvz + gz * dt_s
        self.r = np.array([rx + h * (vx + nx), ry + h * (vy + ny), rz + h * (vz + nz)])
        self.v = np.array([nx, ny, nz])
        self.q = quat.normalize(quat.multiply(self.q, quat.from_rotvec(dth)))
        self.omega = np.array(dth) / dt_s
        self.time_s += dt_s

    def state(self) -> NavState:
        """The navigated centre-of-mass state."""
        if self._com_kernel is not None:
            r, v, c = np.empty(3), np.empty(3), np.empty((3, 3))
            self._com_kernel(self.r, self.v, self.q, self.omega, self.lever, r, v, c)
            return NavState(self.time_s, r, v, self.q, self.omega.copy(), c)
        c = np.array(quat.dcm(self.q))
        r = self.r - c @ self.lever
        v = self.v - c @ quat.cross(self.omega, self.lever)
        return NavState(self.time_s, r, v, self.q, self.omega.copy(), c)
