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
        # Per-axis constants of the error model, accelerometer then gyro, and the noise
        # drawn in blocks: a Generator's block of normals is the stream of its single
        # draws, so the samples are the same as one draw per sample, for far less call
        # overhead at the IMU rate.
        self._gain = np.concatenate((1.0 + self.accel_sf, 1.0 + self.gyro_sf))
        self._bias = np.concatenate((self.accel_bias, self.gyro_bias))
        self._density = np.repeat([e["accel_noise_mps2_rthz"], e["gyro_noise_radps_rthz"]], 3)
        self._dt = None  # the interval the rate-scaled constants are for
        self._block = np.empty((0, 6))
        self._next = 0

    def measure(self, dv_true: np.ndarray, dtheta_true: np.ndarray, dt_s: float):
        """Measured (dv [m/s], dtheta [rad]) for the true increments over ``dt_s``."""
        if self.perfect:
            return dv_true.copy(), dtheta_true.copy()
        gain, bias_dt, sigma, noise = self.error_terms(dt_s)
        # (1 + sf) x + b dt + N sqrt(dt) n, in that order.
        out = gain * np.concatenate((dv_true, dtheta_true)) + bias_dt + sigma * noise
        return out[:3], out[3:]

    def error_terms(self, dt_s: float):
        """The next sample's error terms, accelerometer then gyro axes: ``(1 + sf, b dt,
        N sqrt(dt), n)``, each (6,), the sample's normals drawn (none for a perfect unit,
        whose terms leave the truth as it is). :meth:`measure` applies them; a compiled
        step (:class:`sim.compiled.FusedPhysics`) applies them in the same order."""
        if self.perfect:
            return _PERFECT
        if dt_s != self._dt:
            self._dt = dt_s
            self._bias_dt = self._bias * dt_s
            self._sigma = self._density * np.sqrt(dt_s)
        if self._next == len(self._block):
            self._block = self.rng.standard_normal((NOISE_BLOCK, 6))
            self._next = 0
        noise = self._block[self._next]
        self._next += 1
        return self._gain, self._bias_dt, self._sigma, noise


_PERFECT = (np.ones(6), np.zeros(6), np.zeros(6), np.zeros(6))
NOISE_BLOCK = 1024  # IMU samples of noise drawn at a time (about 10 s at 100 Hz)
