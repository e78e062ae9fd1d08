"""The landing radar (truth): a radar altimeter and a multi-beam Doppler velocimeter.

Each sensor samples at its own rate from the true state: every beam whose geometry allows
it (range below the maximum, off-nadir angle below the maximum, and for the velocimeter a
range beyond the minimum) returns its slant range or line-of-sight velocity with white
noise ``fraction * value + floor`` (1-sigma) and the unit's constant bias (drawn once
from ``[radar] seed``: one range bias for the altimeter, one per velocimeter beam).
The ground is the sphere through the site (``gnc.radar_model``).
"""

from __future__ import annotations

import math

import numpy as np

from gnc.fastmath import cross, dcm
from gnc.radar_model import (
    ALTIMETER,
    VELOCIMETER,
    RadarMeasurement,
    RadarModel,
    off_nadir_rad,
    slant_range,
    unit_rows,
)
from sim.config import RadarConfig


def radar_model(cfg: RadarConfig) -> RadarModel:
    """The flight software's datasheet of this radar (the figures, not the drawn unit)."""
    f = cfg.figures()
    return RadarModel(np.asarray(cfg.position_m, float), unit_rows(cfg.altimeter_beams),
                      unit_rows(cfg.velocimeter_beams), f["altimeter_noise_fraction"],
                      f["altimeter_noise_floor_m"], f["altimeter_bias_m"],
                      f["velocimeter_noise_fraction"], f["velocimeter_noise_floor_mps"])


class Radar:
    """A seeded radar unit flown on the truth state.

    Parameters
    ----------
    cfg : RadarConfig
    ground_radius_m : float
        Radius of the ground sphere (the site) [m].
    omega_planet_radps : (3,)
        Planet rotation vector, inertial [rad/s].
    sim_rate_hz : float
        Rate of the truth steps; each sensor samples every ``round(sim_rate / rate)`` steps.
    """

    def __init__(self, cfg: RadarConfig, ground_radius_m: float, omega_planet_radps,
                 sim_rate_hz: float):
        f = cfg.figures()
        self.f = f
        self.position = np.asarray(cfg.position_m, float)
        self.alt_beams = unit_rows(cfg.altimeter_beams)
        self.vel_beams = unit_rows(cfg.velocimeter_beams)
        self.radius = float(ground_radius_m)
        self.omega_p = np.asarray(omega_planet_radps, float)
        bias_rng, alt_rng, vel_rng = (np.random.default_rng(s) for s in
                                      np.random.SeedSequence([cfg.seed, 17]).spawn(3))
        self.alt_bias = float(bias_rng.normal()) * f["altimeter_bias_m"]
        self.vel_bias = bias_rng.normal(size=len(self.vel_beams)) * f["velocimeter_bias_mps"]
        self.alt_rng, self.vel_rng = alt_rng, vel_rng
        self.alt_every = max(1, int(round(sim_rate_hz / f["altimeter_rate_hz"])))
        self.vel_every = max(1, int(round(sim_rate_hz / f["velocimeter_rate_hz"])))

    def samples(self, step: int, time_s: float, s: np.ndarray) -> list[RadarMeasurement]:
        """The samples due at truth step ``step`` (time ``time_s``) of state ``s``."""
        out = []
        if step % self.alt_every == 0:
            out.append(self.altimeter(time_s, s))
        if step % self.vel_every == 0:
            out.append(self.velocimeter(time_s, s))
        return out

    def _antenna(self, s):
        c = np.array(dcm(tuple(s[6:10])))
        return c, s[0:3] + c @ self.position

    def _returns(self, c, p, beams, kind: str, min_range_m: float = 0.0):
        """(index, inertial direction, slant range) of each beam that returns."""
        f = self.f
        max_off = math.radians(f[f"{kind}_max_off_nadir_deg"])
        for i, b in enumerate(beams):
            u = c @ b
            rho = slant_range(p, u, self.radius)
            if (math.isfinite(rho) and min_range_m <= rho <= f[f"{kind}_max_range_m"]
                    and off_nadir_rad(p, u) <= max_off):
                yield i, u, rho

    def altimeter(self, time_s: float, s: np.ndarray) -> RadarMeasurement:
        f = self.f
        c, p = self._antenna(s)
        beams, values = [], []
        noise = self.alt_rng.standard_normal(len(self.alt_beams))
        for i, _, rho in self._returns(c, p, self.alt_beams, ALTIMETER):
            sigma = f["altimeter_noise_fraction"] * rho + f["altimeter_noise_floor_m"]
            beams.append(i)
            values.append(rho + self.alt_bias + sigma * noise[i])
        return RadarMeasurement(ALTIMETER, time_s, tuple(beams), np.array(values))

    def velocimeter(self, time_s: float, s: np.ndarray) -> RadarMeasurement:
        f = self.f
        c, p = self._antenna(s)
        v_ant = s[3:6] + c @ cross(s[10:13], self.position) - cross(self.omega_p, p)
        beams, values = [], []
        noise = self.vel_rng.standard_normal(len(self.vel_beams))
        for i, u, _ in self._returns(c, p, self.vel_beams, VELOCIMETER,
                                     f["velocimeter_min_range_m"]):
            v = float(v_ant @ u)
            sigma = f["velocimeter_noise_fraction"] * abs(v) + f["velocimeter_noise_floor_mps"]
            beams.append(i)
            values.append(v + self.vel_bias[i] + sigma * noise[i])
        return RadarMeasurement(VELOCIMETER, time_s, tuple(beams), np.array(values))
