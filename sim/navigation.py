"""The navigator of ``[navigation]`` and what the world hands it at the start.

The flight software starts from an initial estimate: the truth (the paper's known initial
state) or, with ``draw_initial_error``, the truth moved by an error drawn from the
configured initial uncertainty. The filter's noise model is the IMU's and the radar's
datasheet (the scenario's figures, not the unit's drawn errors).
"""

from __future__ import annotations

import math

import numpy as np

from gnc.eskf import ErrorStateKalmanFilter, FilterNoise, InitialSigma
from gnc.fastmath import from_rotvec, multiply
from gnc.navigation import StrapdownNavigator
from gnc.planet import PlanetModel
from sim.config import Scenario, imu_errors
from sim.radar import radar_model

# Scale of the datasheet scale-factor error turned into a bias walk (the filter has no
# scale-factor states): the specific force and body rate it multiplies, and the time over
# which the resulting bias is allowed to wander (about the powered descent).
SCALE_FACTOR_FORCE_MPS2 = 10.0
SCALE_FACTOR_RATE_RADPS = 0.1
SCALE_FACTOR_SPREAD_S = 60.0


def initial_estimate(scn: Scenario, r_m, v_mps, q, omega_radps):
    """The flight software's initial CoM estimate (r, v, q, omega) for the true one.

    With ``navigation.draw_initial_error`` the error is drawn per axis from the initial
    1-sigma values (seed ``navigation.seed``); the estimate is truth minus error, the
    attitude ``q_est = q_true * exp(-dtheta)``.
    """
    nav = scn.navigation
    if not nav.draw_initial_error:
        return np.asarray(r_m, float), np.asarray(v_mps, float), tuple(q), omega_radps
    rng = np.random.default_rng(np.random.SeedSequence([nav.seed, 19]))
    dr = rng.normal(size=3) * nav.initial_position_sigma_m
    dv = rng.normal(size=3) * nav.initial_velocity_sigma_mps
    dth = rng.normal(size=3) * math.radians(nav.initial_attitude_sigma_deg)
    q_est = multiply(tuple(q), from_rotvec(tuple(-dth)))
    return np.asarray(r_m) - dr, np.asarray(v_mps) - dv, q_est, omega_radps


def filter_noise(scn: Scenario) -> FilterNoise:
    """The filter's IMU noise model from the scenario's IMU figures."""
    e = imu_errors(scn.imu)
    nav = scn.navigation
    walk_a = nav.accel_bias_walk_mps2_rts
    if walk_a is None:
        walk_a = (e["accel_scale_factor_ppm"] * 1e-6 * SCALE_FACTOR_FORCE_MPS2
                  / math.sqrt(SCALE_FACTOR_SPREAD_S))
    walk_g = nav.gyro_bias_walk_radps_rts
    if walk_g is None:
        walk_g = (e["gyro_scale_factor_ppm"] * 1e-6 * SCALE_FACTOR_RATE_RADPS
                  / math.sqrt(SCALE_FACTOR_SPREAD_S))
    return FilterNoise(e["accel_noise_mps2_rthz"], e["gyro_noise_radps_rthz"],
                       e["accel_bias_mps2"], e["gyro_bias_radps"], walk_a, walk_g)


def make_navigator(scn: Scenario, planet: PlanetModel, r_m, v_mps, q, omega_radps):
    """The navigator of ``navigation.filter`` started from the given estimate."""
    veh, nav = scn.vehicle, scn.navigation
    if nav.filter == "strapdown":
        return StrapdownNavigator(planet, veh.imu_position_m, r_m, v_mps, q, omega_radps,
                                  compiled=scn.sim.compiled)
    radar = radar_model(scn.radar) if scn.radar.enabled else None
    sigma = InitialSigma(nav.initial_position_sigma_m, nav.initial_velocity_sigma_mps,
                         math.radians(nav.initial_attitude_sigma_deg))
    return ErrorStateKalmanFilter(planet, veh.imu_position_m, r_m, v_mps, q, omega_radps,
                                  filter_noise(scn), sigma, radar, nav.innovation_gate,
                                  compiled=scn.sim.compiled)
