"""The flight software's planet model: J2 gravity, rotation, and the landing-site radius."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gnc.fastmath import norm

G0_MPS2 = 9.80665  # standard gravity, by definition (Isp in seconds)
# Mars (the reference planet): gravitational parameter, equatorial radius, J2, rotation.
MARS_MU_M3PS2 = 4.282837e13
MARS_RADIUS_M = 3396190.0
MARS_J2 = 1.96045e-3
MARS_ROTATION_RADPS = 7.088218e-5


def j2_gravity_xyz(x: float, y: float, z: float, mu_m3ps2: float, radius_m: float,
                   j2: float) -> tuple:
    """J2 gravitational acceleration [m/s^2] at inertial ``(x, y, z)`` [m], on plain floats
    (the strapdown hot path; :mod:`gnc.navigation_kernels` compiles this very function)."""
    r2 = x * x + y * y + z * z
    r = math.sqrt(r2)
    zr2 = z * z / r2
    k = 1.5 * j2 * radius_m ** 2 / r2
    f = -mu_m3ps2 / (r2 * r)
    fxy = f * (1 + k * (1 - 5 * zr2))
    return fxy * x, fxy * y, f * (1 + k * (3 - 5 * zr2)) * z


@dataclass(frozen=True)
class PlanetModel:
    """What the flight software knows about the planet and the site.

    Attributes
    ----------
    mu_m3ps2 : float
        Gravitational parameter [m^3/s^2].
    radius_m : float
        Equatorial (reference) radius [m].
    j2 : float
        Second zonal harmonic [-].
    rotation_radps : float
        Rotation rate about inertial +z [rad/s].
    site_radius_m : float
        Distance of the landing site from the planet's centre [m].
    """

    mu_m3ps2: float
    radius_m: float
    j2: float
    rotation_radps: float
    site_radius_m: float
    g0_mps2: float = G0_MPS2

    @property
    def surface_gravity_mps2(self) -> float:
        """Gravity at the landing site, ``mu / r_site^2`` [m/s^2] (J2 and rotation left
        out: a sizing figure, 3.71 m/s^2 for Mars)."""
        return self.mu_m3ps2 / self.site_radius_m ** 2

    @classmethod
    def mars(cls, site_elevation_m: float = -2341.0) -> PlanetModel:
        """The reference planet (Mars, the paper's) with a site ``site_elevation_m`` above
        the reference sphere; ``sim.config.PlanetConfig`` takes its defaults from here."""
        return cls(MARS_MU_M3PS2, MARS_RADIUS_M, MARS_J2, MARS_ROTATION_RADPS,
                   MARS_RADIUS_M + site_elevation_m)

    def gravity(self, r_m: np.ndarray) -> np.ndarray:
        """Gravitational acceleration [m/s^2] at inertial position ``r_m`` [m]."""
        r2 = float(r_m @ r_m)
        r = np.sqrt(r2)
        zr2 = r_m[2] ** 2 / r2
        k = 1.5 * self.j2 * self.radius_m ** 2 / r2
        f = -self.mu_m3ps2 / (r2 * r)
        return f * r_m * np.array([1 + k * (1 - 5 * zr2), 1 + k * (1 - 5 * zr2),
                                   1 + k * (3 - 5 * zr2)])

    def gravity_xyz(self, x: float, y: float, z: float) -> tuple:
        """:meth:`gravity` on plain floats (the strapdown hot path)."""
        return j2_gravity_xyz(x, y, z, self.mu_m3ps2, self.radius_m, self.j2)

    def omega_vec(self) -> np.ndarray:
        """Planet rotation vector [rad/s], inertial frame."""
        return np.array([0.0, 0.0, self.rotation_radps])

    def relative_velocity(self, r_m: np.ndarray, v_mps: np.ndarray) -> np.ndarray:
        """Planet-relative velocity [m/s] (inertial components) from inertial r, v."""
        w = self.rotation_radps
        return v_mps - np.array([-w * r_m[1], w * r_m[0], 0.0])

    def altitude(self, r_m: np.ndarray) -> float:
        """Height above the landing site's radius [m]."""
        return norm(r_m) - self.site_radius_m
