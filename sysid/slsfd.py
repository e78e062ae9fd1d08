"""Sequential least squares in the frequency domain (paper Eqs. 5-9) with covariance.

``SLSFD.update(x, z)`` takes one sample: regressors ``x`` (n_params,) and a scalar
measurement ``z``, or the stacked form (n_outputs, n_params) and (n_outputs,) of Eq. 21.
``solve()`` stacks real and imaginary parts (Eqs. 8-9), solves by an SVD least squares
(no explicit inverse), and returns the estimate, its covariance
``sigma^2 (X^T X)^-1`` (Eq. 7, sigma^2 from the fit residual) and standard errors. The
frequency-domain fit cannot see constant biases; they are found afterwards by a second,
time-domain least squares on the residual (a constant regressor per output: the mean), as
the paper does.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from sysid.fourier import RecursiveFourier


class NoEstimate(RuntimeError):
    """The data cannot support an estimate (too little excitation, or too few samples)."""

    def __init__(self, message: str, condition_number: float = float("inf")):
        super().__init__(message)
        self.condition_number = condition_number


@dataclass(frozen=True)
class SlsfdResult:
    """An SLSFD estimate.

    Attributes
    ----------
    theta : (n_params,) estimate
    cov : (n_params, n_params) covariance (Eq. 7)
    std_err : (n_params,) standard errors, sqrt(diag(cov))
    bias : (n_outputs,) time-domain bias of each output
    bias_std_err : (n_outputs,)
    condition_number : float of the stacked regressor matrix
    residual_variance : float sigma^2
    n_samples : int accepted samples
    n_rejected : int samples refused as non-finite
    """

    theta: np.ndarray
    cov: np.ndarray
    std_err: np.ndarray
    bias: np.ndarray
    bias_std_err: np.ndarray
    condition_number: float
    residual_variance: float
    n_samples: int
    n_rejected: int

    @property
    def theta_all(self) -> np.ndarray:
        """Parameters then biases: the 11 values of the paper's Eq. 23b for 8 engines."""
        return np.concatenate([self.theta, self.bias])


def fit_error(theta_hat, theta_true) -> float:
    """The paper's Eq. 23: RMS difference over all parameters (efficiencies and biases)."""
    a, b = np.asarray(theta_hat, float), np.asarray(theta_true, float)
    if a.shape != b.shape:
        raise ValueError(f"theta_hat has shape {a.shape}, theta_true {b.shape}")
    return float(np.sqrt(np.mean((a - b) ** 2)))


class SLSFD:
    """Sequential least-squares estimator in the frequency domain.

    Parameters
    ----------
    freqs_hz : (n_freq,)
        Analysis frequencies [Hz] (``harmonic_frequencies`` of the window is the default
        choice: harmonics below 12 Hz).
    dt : float
        Sample interval [s].
    forgetting : float
        Exponential forgetting factor of the transform (1 = none, the paper's choice).
    max_condition : float
        Above this condition number of the stacked regressors ``solve`` reports no
        estimate instead of a wild one.
    """

    def __init__(self, freqs_hz, dt: float, forgetting: float = 1.0,
                 max_condition: float = 1e6):
        self.freqs_hz = np.asarray(freqs_hz, float)
        self.dt = float(dt)
        self.forgetting = forgetting
        self.max_condition = max_condition
        self._x: RecursiveFourier | None = None
        self._z: RecursiveFourier | None = None
        self.n_rejected = 0
        self.n_samples = 0

    def _start(self, n_out: int, n_par: int) -> None:
        self._x = RecursiveFourier(self.freqs_hz, self.dt, (n_out, n_par), self.forgetting)
        self._z = RecursiveFourier(self.freqs_hz, self.dt, (n_out,), self.forgetting)
        self._sum_x = np.zeros((n_out, n_par))
        self._sum_z = np.zeros(n_out)
        self._sum_zz = np.zeros(n_out)
        self._sum_xz = np.zeros((n_out, n_par))
        self._sum_xx = np.zeros((n_out, n_par, n_par))

    def update(self, x, z) -> bool:
        """Add one sample; returns False (and counts a warning) if it was refused.

        A refused sample (NaN, inf, or missing: pass ``None``) still advances the time
        index, so the transform of later samples stays aligned.
        """
        x = None if x is None else np.atleast_2d(np.asarray(x, float))
        z = None if z is None else np.atleast_1d(np.asarray(z, float))
        if self._x is None:
            if x is None or z is None:
                raise ValueError("the first sample must be complete (it fixes the shapes)")
            if x.shape[0] != z.shape[0]:
                raise ValueError(f"x has {x.shape[0]} output rows but z has {z.shape[0]}")
            self._start(*x.shape)
        if (x is None or z is None or x.shape != self._x.shape or z.shape != self._z.shape
                or not (np.all(np.isfinite(x)) and np.all(np.isfinite(z)))):
            self.n_rejected += 1
            if self.n_rejected == 1:
                warnings.warn("SLSFD: refused a non-finite or missing sample (counted in "
                              "n_rejected)", RuntimeWarning, stacklevel=2)
            self._x.advance()
            self._z.advance()
            return False
        self._x.update(x)
        self._z.update(z)
        self._sum_x += x
        self._sum_z += z
        self._sum_zz += z * z
        self._sum_xz += x * z[:, None]
        self._sum_xx += x[:, :, None] * x[:, None, :]
        self.n_samples += 1
        return True

    def stacked(self, regressor_gain=None) -> tuple[np.ndarray, np.ndarray]:
        """The real-valued stacked problem (Eqs. 8-9, 21): ``(X_ReIm, z_ReIm)``.

        ``regressor_gain`` (n_freq,) complex multiplies the regressor transforms, e.g. a
        known engine transfer function between command and thrust.
        """
        if self._x is None:
            raise NoEstimate("no samples")
        xt = self._x.value
        if regressor_gain is not None:
            xt = xt * np.asarray(regressor_gain)[:, None, None]
        n_par = xt.shape[-1]
        xs = xt.reshape(-1, n_par)
        zs = self._z.value.reshape(-1)
        return np.vstack([xs.real, xs.imag]), np.concatenate([zs.real, zs.imag])

    def solve(self, regressor_gain=None) -> SlsfdResult:
        """Estimate parameters, covariance and biases from the data so far.

        Raises
        ------
        NoEstimate
            If the stacked regressors are rank deficient or worse conditioned than
            ``max_condition`` (no excitation), or there are too few samples.
        """
        a, y = self.stacked(regressor_gain)
        m, p = a.shape
        if self.n_samples < 2 or m <= p:
            raise NoEstimate(f"too little data: {m} equations for {p} parameters")
        u, s, vt = np.linalg.svd(a, full_matrices=False)
        cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        if not cond <= self.max_condition:
            raise NoEstimate(f"regressors ill-conditioned (condition number {cond:.3g} > "
                             f"{self.max_condition:.3g}): no excitation?", cond)
        theta = vt.T @ ((u.T @ y) / s)
        resid = y - a @ theta
        sigma2 = float(resid @ resid) / (m - p)
        v_s = vt.T / s
        cov = sigma2 * (v_s @ v_s.T)
        # Second stage (time domain): b = mean(z - x theta) per output.
        n = self.n_samples
        bias = (self._sum_z - self._sum_x @ theta) / n
        # Time-domain residual variance of each output, from the running sums.
        sse = (self._sum_zz - 2.0 * self._sum_xz @ theta
               + np.einsum("i,oij,j->o", theta, self._sum_xx, theta) - n * bias**2)
        bias_se = np.sqrt(np.maximum(sse, 0.0) / max(n - 1, 1) / n)
        return SlsfdResult(theta, cov, np.sqrt(np.diag(cov)), bias, bias_se, cond, sigma2,
                           n, self.n_rejected)
