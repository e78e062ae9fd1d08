"""The flight software's vehicle knowledge: engine geometry and the plant model (Eq. 10).

The plant model is the paper's: one efficiency per engine and three biases, so that the
force and moments on the vehicle are ``Q t + B`` with ``Q`` of shape (3, n): rows
[F_x, M_y, M_z] in N and N m per unit throttle, and ``B`` (3,) in N and N m. Efficiencies
are 1 and biases 0 for a healthy vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gnc.config import VehicleConfig


@dataclass(frozen=True)
class EngineGeometry:
    """Engine layout in arrays, built once from the config.

    Attributes
    ----------
    position_m : (n, 3) nozzle positions from the CoM, body axes [m]
    direction : (n, 3) unit thrust directions, body axes
    max_thrust_n : (n,) [N]
    isp_s : (n,) [s]
    throttle_min, throttle_max : (n,) lit-engine throttle range [-]
    arms : (3, n) [F_x, M_y, M_z] per newton of thrust: [d_x, (r x d)_y, (r x d)_z]
    """

    position_m: np.ndarray
    direction: np.ndarray
    max_thrust_n: np.ndarray
    isp_s: np.ndarray
    throttle_min: np.ndarray
    throttle_max: np.ndarray
    arms: np.ndarray

    @property
    def n(self) -> int:
        return len(self.max_thrust_n)


def engine_geometry(vehicle: VehicleConfig) -> EngineGeometry:
    """Arrays of the engine layout of ``vehicle``."""
    n = vehicle.n_engines
    pos = np.array([e.position_m for e in vehicle.engines], dtype=float)
    d = np.array([e.direction for e in vehicle.engines], dtype=float)
    mom = np.cross(pos, d)
    get = lambda key: np.array([vehicle.engine_value(i, key) for i in range(n)], float)  # noqa: E731
    return EngineGeometry(position_m=pos, direction=d, max_thrust_n=get("max_thrust_n"),
                          isp_s=get("isp_s"), throttle_min=get("throttle_min"),
                          throttle_max=get("throttle_max"),
                          arms=np.vstack([d[:, 0], mom[:, 1], mom[:, 2]]))


def reference_scales(vehicle: VehicleConfig) -> np.ndarray:
    """Non-dimensionalising scales of [F_x, M_y, M_z]: T_max, T_max D_noz, T_max D_noz.

    ``T_max`` is the vehicle's per-engine maximum thrust (Eqs. 12-14).
    """
    t = vehicle.engine_max_thrust_n
    return np.array([t, t * vehicle.nozzle_diameter_m, t * vehicle.nozzle_diameter_m])


@dataclass(frozen=True)
class PlantModel:
    """The paper's plant model: efficiencies (n,) and non-dimensional biases (3,).

    ``bias`` is [theta_bx, theta_by, theta_bz]: force bias over T_max, moment biases over
    T_max D_noz (Eq. 10e), so that it has the units of the paper's estimates.
    """

    efficiency: np.ndarray
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def nominal(cls, n: int) -> PlantModel:
        return cls(efficiency=np.ones(n), bias=np.zeros(3))

    def effectiveness(self, geom: EngineGeometry) -> np.ndarray:
        """Q of Eq. 10d, shape (3, n), in N and N m per unit throttle."""
        return geom.arms * (geom.max_thrust_n * self.efficiency)

    def bias_vector(self, scales: np.ndarray) -> np.ndarray:
        """B of Eq. 10e in N and N m."""
        return self.bias * scales

    @classmethod
    def after_failure(cls, failure, geom: EngineGeometry, scales,
                      locked_out=None) -> PlantModel:
        """What the GNC team believes a failure does to the plant (design knowledge).

        ``loss``: efficiency 0. ``partial``: efficiency ``failure.efficiency``. ``stuck``:
        efficiency 0 (it no longer answers its command) and its full thrust in the biases,
        unless the software has shut it (``locked_out``) and it can be shut
        (``failure.can_shut_down``), as the model form of Eq. 10 implies.

        Parameters
        ----------
        failure : FailureConfig
            ``engine`` (1-based, 0 = none), ``mode``, ``efficiency``, ``can_shut_down``.
        geom : EngineGeometry
        scales : (3,) row scales [N, N m] of the non-dimensional bias
        locked_out : (n,) bool, optional
            Engines the flight software has shut (default none).
        """
        n = geom.n
        eff, bias = np.ones(n), np.zeros(3)
        if failure.engine:
            i = failure.engine - 1
            shut = locked_out is not None and bool(np.asarray(locked_out)[i]) and \
                failure.can_shut_down
            if failure.mode == "partial":
                eff[i] = failure.efficiency
            else:
                eff[i] = 0.0
                if failure.mode == "stuck" and not shut:
                    bias = geom.arms[:, i] * geom.max_thrust_n[i] * geom.throttle_max[i] / \
                        np.asarray(scales, float)
        return cls(eff, bias)

    @classmethod
    def after_failures(cls, failures, geom: EngineGeometry, scales,
                       locked_out=None) -> PlantModel:
        """:meth:`after_failure` of several failures together (each engine's own)."""
        eff, bias = np.ones(geom.n), np.zeros(3)
        for f in failures:
            if not f.engine:
                continue
            one = cls.after_failure(f, geom, scales, locked_out)
            i = f.engine - 1
            eff[i] = min(eff[i], one.efficiency[i])
            bias = bias + one.bias
        return cls(eff, bias)

    def theta_all(self) -> np.ndarray:
        """The 11 (n + 3) parameters of Eq. 23b."""
        return np.concatenate([self.efficiency, self.bias])
