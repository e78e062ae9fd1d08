"""Landing-radar measurement models: slant range and line-of-sight velocity of a beam.

Shared by the truth sensors (``sim.radar``, which evaluate them on the true state) and the
navigation filter (``gnc.eskf``, which evaluates them and their Jacobians on its estimate).
The ground is the sphere through the landing site (no terrain). Frames: inertial position
and velocity, body -> inertial rotation ``C``; a beam is a unit vector in body axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ALTIMETER = "altimeter"
VELOCIMETER = "velocimeter"


@dataclass(frozen=True)
class RadarMeasurement:
    """One radar sample: the valid beams and their values.

    Attributes
    ----------
    kind : str
        ``"altimeter"`` (slant ranges [m]) or ``"velocimeter"`` (line-of-sight velocities
        [m/s], the sensor's ground-relative velocity along the beam).
    time_s : float
    beams : tuple of int
        Indices of the beams that returned (the others dropped out).
    values : (len(beams),) array
    """

    kind: str
    time_s: float
    beams: tuple
    values: np.ndarray


@dataclass(frozen=True)
class RadarModel:
    """What the flight software knows of its radar (the datasheet, not a unit's draw).

    Attributes
    ----------
    position_m : (3,) antenna from the CoM, body axes [m]
    altimeter_beams, velocimeter_beams : (k, 3) unit beam directions, body axes
    altimeter_noise_fraction, altimeter_noise_floor_m : range noise, 1-sigma
        ``fraction * range + floor`` [m]
    altimeter_bias_m : 1-sigma of the altimeter's constant bias [m]
    velocimeter_noise_fraction, velocimeter_noise_floor_mps : velocity noise, 1-sigma
        ``fraction * |v_los| + floor`` [m/s]
    """

    position_m: np.ndarray
    altimeter_beams: np.ndarray
    velocimeter_beams: np.ndarray
    altimeter_noise_fraction: float
    altimeter_noise_floor_m: float
    altimeter_bias_m: float
    velocimeter_noise_fraction: float
    velocimeter_noise_floor_mps: float

    def altimeter_sigma_m(self, range_m: np.ndarray) -> np.ndarray:
        return self.altimeter_noise_fraction * np.abs(range_m) + self.altimeter_noise_floor_m

    def velocimeter_sigma_mps(self, v_los_mps: np.ndarray) -> np.ndarray:
        return (self.velocimeter_noise_fraction * np.abs(v_los_mps)
                + self.velocimeter_noise_floor_mps)


def unit_rows(vectors) -> np.ndarray:
    """(k, 3) array of the given directions, each normalised."""
    a = np.atleast_2d(np.asarray(vectors, float))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def slant_range(p_m: np.ndarray, u: np.ndarray, ground_radius_m: float) -> float:
    """Distance [m] along unit direction ``u`` from ``p_m`` to the sphere of radius
    ``ground_radius_m`` (the nearer intersection; NaN if the beam misses or points up).

    Solves ``|p + rho u|^2 = R^2`` for the smaller root.
    """
    a = float(p_m @ u)
    d = a * a - (float(p_m @ p_m) - ground_radius_m * ground_radius_m)
    if d < 0.0:
        return math.nan
    rho = -a - math.sqrt(d)
    return rho if rho >= 0.0 else math.nan


def off_nadir_rad(p_m: np.ndarray, u: np.ndarray) -> float:
    """Angle [rad] between beam ``u`` and the local nadir at ``p_m``."""
    c = -float(p_m @ u) / math.sqrt(float(p_m @ p_m))
    return math.acos(max(-1.0, min(1.0, c)))


def skew(a) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def range_and_jacobian(p_m, c_bi, beam_b, offset_b, ground_radius_m):
    """Slant range of one beam and its derivatives.

    Parameters
    ----------
    p_m : (3,) antenna position, inertial [m]
    c_bi : (3, 3) body -> inertial rotation
    beam_b : (3,) unit beam, body axes
    offset_b : (3,) antenna from the navigated point, body axes [m]
    ground_radius_m : float

    Returns
    -------
    (range [m], d range / d position (3,), d range / d attitude error (3,))
        The attitude error is the body-axis rotation vector ``dtheta`` of
        ``C_true = C (I + [dtheta x])``; moving the navigated point moves the antenna
        one for one.
    """
    u = c_bi @ beam_b
    rho = slant_range(p_m, u, ground_radius_m)
    if not math.isfinite(rho):
        return rho, None, None
    a = float(p_m @ u)
    sq = math.sqrt(a * a - (float(p_m @ p_m) - ground_radius_m ** 2))
    d_p = -u - (a * u - p_m) / sq
    d_u = -p_m - a * p_m / sq
    # d u / d theta = -C [b x], d p / d theta = -C [offset x]
    d_theta = -(d_u @ c_bi @ skew(beam_b)) - (d_p @ c_bi @ skew(offset_b))
    return rho, d_p, d_theta


def los_velocity(v_rel_mps: np.ndarray, u: np.ndarray) -> float:
    """Line-of-sight velocity [m/s]: ground-relative velocity along unit beam ``u``."""
    return float(v_rel_mps @ u)
