"""IMU error model: white noise, constant bias and scale factor on each axis.

The IMU outputs velocity and angle increments over each sample interval (as real strapdown
IMUs do). Errors are applied to the increments: ``dv = (1 + sf) dv_true + b dt + n``, with
``n ~ N(0, N^2 dt)`` for a noise density ``N``; the same for the gyro.
"""

from __future__ import annotations

import numpy as np


class Imu:
    """A seeded IMU.

    Parameters
    ----------
    errors : dict
        1-sigma magnitudes in SI (``sim.config.imu_errors``): ``accel_noise_mps2_rthz``,
        ``accel_bias_mps2``, ``accel_scale_factor_ppm`` and the ``gyro_`` equivalents
        (``gyro_noise_radps_rthz``, ``gyro_bias_radps``, ``gyro_scale_factor_ppm``).
    seed : int
        Seeds the constant errors of this unit and its noise stream.
    """

    def __init__(self, errors: dict, seed: int = 0):
        self.errors = dict(errors)
        bias_rng, noise_rng = (np.random.default_rng(s)
                               for s in np.random.SeedSequence(seed).spawn(2))
        e = self.errors
        self.accel_bias = bias_rng.normal(0.0, 1.0, 3) * e["accel_bias_mps2"]
        self.gyro_bias = bias_rng.normal(0.0, 1.0, 3) * e["gyro_bias_radps"]
        self.accel_sf = bias_rng.normal(0.0, 1.0, 3) * e["accel_scale_factor_ppm"] * 1e-6
        self.gyro_sf = bias_rng.normal(0.0, 1.0, 3) * e["gyro_scale_factor_ppm"] * 1e-6
        self.rng = noise_rng
        self.perfect = not any(e.values())

    def measure(self, dv_true: np.ndarray, dtheta_true: np.ndarray, dt_s: float):
        """Measured (dv [m/s], dtheta [rad]) for the true increments over ``dt_s``."""
        if self.perfect:
            return dv_true.copy(), dtheta_true.copy()
        e = self.errors
        sq = np.sqrt(dt_s)
        noise = self.rng.standard_normal(6)
        dv = (1.0 + self.accel_sf) * dv_true + self.accel_bias * dt_s \
            + e["accel_noise_mps2_rthz"] * sq * noise[:3]
        dth = (1.0 + self.gyro_sf) * dtheta_true + self.gyro_bias * dt_s \
            + e["gyro_noise_radps_rthz"] * sq * noise[3:]
        return dv, dth
