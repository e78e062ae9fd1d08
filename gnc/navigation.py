"""Strapdown navigation: the paper's IMU propagator, flown on IMU increments.

The IMU reports, every sample, the velocity increment ``dv`` [m/s] (integrated specific
force at the IMU, body axes) and the angle increment ``dtheta`` [rad]. The propagator
integrates the IMU point in the inertial frame with the flight software's own gravity model
and turns it into the centre-of-mass state with the known lever arm. Guidance and control
fly on this state, so IMU errors reach the touchdown conditions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnc import fastmath as quat
from gnc.planet import PlanetModel


@dataclass(frozen=True)
class NavState:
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
    """

    def __init__(self, planet: PlanetModel, imu_position_m, r_m, v_mps, q, omega_radps,
                 time_s: float = 0.0):
        self.planet = planet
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
        dth = tuple(float(x) for x in dtheta_rad)
        half = quat.multiply(self.q, quat.from_rotvec(tuple(0.5 * x for x in dth)))
        c_mid = np.array(quat.dcm(half))
        r_mid = self.r + 0.5 * dt_s * self.v
        v_new = self.v + c_mid @ np.asarray(dv_mps, float) + self.planet.gravity(r_mid) * dt_s
        self.r = self.r + 0.5 * dt_s * (self.v + v_new)
        self.v = v_new
        self.q = quat.normalize(quat.multiply(self.q, quat.from_rotvec(dth)))
        self.omega = np.asarray(dtheta_rad, float) / dt_s
        self.time_s += dt_s

    def state(self) -> NavState:
        """The navigated centre-of-mass state."""
        c = np.array(quat.dcm(self.q))
        r = self.r - c @ self.lever
        v = self.v - c @ quat.cross(self.omega, self.lever)
        return NavState(self.time_s, r, v, self.q, self.omega.copy(), c)
