"""Sequential least squares in the frequency domain (paper Eqs. 5-9) with covariance.

``SLSFD.update(x, z)`` takes one sample: regressors ``x`` (n_params,) and a scalar
measurement ``z``, or the stacked form (n_outputs, n_params) and (n_outputs,) of Eq. 21.
``solve()`` stacks real and imaginary parts (Eqs. 8-9), solves by an SVD least squares
(no explicit inverse), and returns the estimate, its covariance
``sigma^2 (X^T X)^-1`` (Eq. 7, sigma^2 from the fit residual) and standard errors. The
frequency-domain fit cannot see constant biases; they are found afterwards by a second,
time-domain least squares on the residual (a constant regressor per output: the mean), as
the paper does.

A constant bias drops out of the transform only over whole periods with every sample
accepted. So the transforms are taken of the data *differenced against the first accepted
sample* (as SIDPAC's ``rtpid``): ``z_i - z_0 = (x_i - x_0) theta`` holds whatever the bias,
so a refused sample or a window that is not whole periods no longer lets the bias leak into
the parameters (over whole periods the difference changes nothing: a constant has no
harmonic content).

Covariance: ``covariance="paper"`` is Eq. 7 with the pooled residual variance, right for
white residuals. ``"sandwich"`` (the default) lets the residual variance differ by harmonic
and output, as coloured (e.g. AR(1)) residuals have it: ``(A^T A)^-1 A^T Omega A (A^T A)^-1``
with ``Omega`` the residual power of each (harmonic, output), from its real and imaginary
parts, leverage-corrected (HC2).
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
    covariance : str ``"paper"`` (Eq. 7) or ``"sandwich"``, the form of ``cov``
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
    covariance: str = "paper"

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


COVARIANCES = ("sandwich", "paper")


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
    covariance : {"sandwich", "paper"}
        Form of the parameter covariance (see the module docstring).
    """

    def __init__(self, freqs_hz, dt: float, forgetting: float = 1.0,
                 max_condition: float = 1e6, covariance: str = "sandwich"):
        if covariance not in COVARIANCES:
            raise ValueError(f"covariance = {covariance!r}: must be one of "
                             f"{', '.join(COVARIANCES)}")
        self.covariance = covariance
        self.freqs_hz = np.atleast_1d(np.asarray(freqs_hz, float))
        self.dt = float(dt)
        if not (np.isfinite(self.dt) and self.dt > 0.0):
            raise ValueError(f"dt = {dt!r}: must be a finite sample interval > 0 s")
        if self.freqs_hz.ndim != 1 or self.freqs_hz.size == 0 or not (
                np.isfinite(self.freqs_hz).all() and (self.freqs_hz > 0).all()):
            raise ValueError(f"freqs_hz = {self.freqs_hz.tolist()}: must be one or more "
                             "finite frequencies > 0 Hz")
        if (self.freqs_hz >= 0.5 / self.dt).any():
            raise ValueError(f"freqs_hz: max {self.freqs_hz.max():g} Hz must be below the "
                             f"Nyquist frequency 1 / (2 dt) = {0.5 / self.dt:g} Hz")
        if not (np.isfinite(max_condition) and max_condition > 1.0):
            raise ValueError(f"max_condition = {max_condition!r}: must be finite and > 1")
        self.forgetting = forgetting
        self.max_condition = max_condition
        self._x: RecursiveFourier | None = None
        self._z: RecursiveFourier | None = None
        self.n_rejected = 0
        self.n_samples = 0
        self._pending = 0  # refused samples before the first complete one

    def _start(self, n_out: int, n_par: int) -> None:
        self._x = RecursiveFourier(self.freqs_hz, self.dt, (n_out, n_par), self.forgetting)
        self._z = RecursiveFourier(self.freqs_hz, self.dt, (n_out,), self.forgetting)
        self._sum_x = np.zeros((n_out, n_par))
        self._sum_z = np.zeros(n_out)
        self._sum_zz = np.zeros(n_out)
        self._sum_xz = np.zeros((n_out, n_par))
        self._sum_xx = np.zeros((n_out, n_par, n_par))
        self._x0: np.ndarray | None = None  # first accepted sample (differencing)
        self._z0: np.ndarray | None = None
        # Lag-1 sums over pairs of adjacent accepted samples, for the residual's
        # autocorrelation (the bias standard error under coloured residuals).
        self._prev: tuple | None = None
        self._pairs = 0
        self._p_zz = np.zeros(n_out)
        self._p_z, self._p_z1 = np.zeros(n_out), np.zeros(n_out)
        self._p_x, self._p_x1 = np.zeros((n_out, n_par)), np.zeros((n_out, n_par))
        self._p_xz1 = np.zeros((n_out, n_par))  # x_i z_{i-1}
        self._p_zx1 = np.zeros((n_out, n_par))  # z_i x_{i-1}
        self._p_xx1 = np.zeros((n_out, n_par, n_par))  # x_i x_{i-1}^T

    def update(self, x, z) -> bool:
        """Add one sample; returns False (and counts a warning) if it was refused.

        A refused sample (NaN, inf, or missing: pass ``None``) still advances the time
        index, so the transform of later samples stays aligned.
        """
        x = None if x is None else np.atleast_2d(np.asarray(x, float))
        z = None if z is None else np.atleast_1d(np.asarray(z, float))
        if self._x is None:
            if x is None or z is None or not (np.isfinite(x).all() and np.isfinite(z).all()):
                # Before the first complete sample the shapes are unknown: count the
                # refused sample and advance the time index once the transforms exist.
                self._pending += 1
                self.n_rejected += 1
                return False
            if x.shape[0] != z.shape[0]:
                raise ValueError(f"x has {x.shape[0]} output rows but z has {z.shape[0]}")
            self._start(*x.shape)
            for _ in range(self._pending):
                self._x.advance()
                self._z.advance()
        if (x is None or z is None or x.shape != self._x.shape or z.shape != self._z.shape
                or not (np.all(np.isfinite(x)) and np.all(np.isfinite(z)))):
            self.n_rejected += 1
            if self.n_rejected == 1:
                warnings.warn("SLSFD: refused a non-finite or missing sample (counted in "
                              "n_rejected)", RuntimeWarning, stacklevel=2)
            self._x.advance()
            self._z.advance()
            self._prev = None
            return False
        if self._x0 is None:
            self._x0, self._z0 = x.copy(), z.copy()
        self._x.update(x - self._x0)
        self._z.update(z - self._z0)
        self._sum_x += x
        self._sum_z += z
        self._sum_zz += z * z
        self._sum_xz += x * z[:, None]
        self._sum_xx += x[:, :, None] * x[:, None, :]
        if self._prev is not None:
            x1, z1 = self._prev
            self._pairs += 1
            self._p_zz += z * z1
            self._p_z += z
            self._p_z1 += z1
            self._p_x += x
            self._p_x1 += x1
            self._p_xz1 += x * z1[:, None]
            self._p_zx1 += x1 * z[:, None]
            self._p_xx1 += x[:, :, None] * x1[:, None, :]
        self._prev = (x, z)
        self.n_samples += 1
        return True

    def update_batch(self, xs, zs) -> None:
        """Add N complete samples at once (``xs`` (N, n_out, n_par), ``zs`` (N, n_out)):
        the same result as N calls of :meth:`update`, by matrix products. Non-finite rows
        go through :meth:`update` one by one, so that they are refused as usual."""
        xs = np.asarray(xs, float)
        zs = np.asarray(zs, float)
        if xs.ndim != 3 or zs.ndim != 2 or len(xs) != len(zs):
            raise ValueError(f"xs {xs.shape} and zs {zs.shape}: expected (N, n_out, n_par) "
                             "and (N, n_out)")
        ok = np.isfinite(xs).all(axis=(1, 2)) & np.isfinite(zs).all(axis=1)
        if not ok.all() or self._x is None or self._pending:
            for x, z in zip(xs, zs, strict=True):
                self.update(x, z)
            return
        if xs.shape[1:] != self._x.shape or zs.shape[1:] != self._z.shape:
            raise ValueError("sample shapes differ from the first sample's")
        n = len(xs)
        if self._x0 is None:
            self._x0, self._z0 = xs[0].copy(), zs[0].copy()
        k = self._x.count + np.arange(n)
        phasors = np.exp(-1j * np.outer(self._x.omega, k * self.dt))  # (n_freq, N)
        if self.forgetting != 1.0:
            w = self.forgetting ** (n - 1 - np.arange(n))
            phasors = phasors * w
            self._x.value *= self.forgetting ** n
            self._z.value *= self.forgetting ** n
        # Real products (the regressors are real): several times faster than one complex
        # product with a real operand.
        dx = xs - self._x0
        self._x.value += np.tensordot(phasors.real, dx, axes=(1, 0)) + \
            1j * np.tensordot(phasors.imag, dx, axes=(1, 0))
        self._z.value += phasors @ (zs - self._z0)
        for rf in (self._x, self._z):
            rf.count += n
            rf._phasor = np.exp(-1j * rf.omega * rf.dt * rf.count)
        self._sum_x += xs.sum(axis=0)
        self._sum_z += zs.sum(axis=0)
        self._sum_zz += (zs * zs).sum(axis=0)
        self._sum_xz += np.einsum("koi,ko->oi", xs, zs)
        self._sum_xx += np.einsum("koi,koj->oij", xs, xs)
        # Lag-1 pairs: the last sample before this batch, then within it.
        px = xs[:-1] if self._prev is None else np.concatenate([self._prev[0][None], xs[:-1]])
        pz = zs[:-1] if self._prev is None else np.concatenate([self._prev[1][None], zs[:-1]])
        cx = xs[1:] if self._prev is None else xs
        cz = zs[1:] if self._prev is None else zs
        self._pairs += len(cx)
        self._p_zz += (cz * pz).sum(axis=0)
        self._p_z += cz.sum(axis=0)
        self._p_z1 += pz.sum(axis=0)
        self._p_x += cx.sum(axis=0)
        self._p_x1 += px.sum(axis=0)
        self._p_xz1 += np.einsum("koi,ko->oi", cx, pz)
        self._p_zx1 += np.einsum("koi,ko->oi", px, cz)
        self._p_xx1 += np.einsum("koi,koj->oij", cx, px)
        self._prev = (xs[-1].copy(), zs[-1].copy())
        self.n_samples += n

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

    def solve(self, regressor_gain=None, fixed=None) -> SlsfdResult:
        """Estimate parameters, covariance and biases from the data so far.

        ``fixed`` maps parameter indices to values that are not estimated (an engine that
        was not lit over the window has no data: it keeps its current value, with zero
        variance), so that the rest is solved on the columns that carry information.

        Raises
        ------
        NoEstimate
            If the stacked regressors are rank deficient or worse conditioned than
            ``max_condition`` (no excitation), or there are too few samples.
        """
        a_full, y = self.stacked(regressor_gain)
        p_full = a_full.shape[1]
        fixed = dict(fixed or {})
        free = np.array([i for i in range(p_full) if i not in fixed], int)
        theta_fixed = np.zeros(p_full)
        for i, v in fixed.items():
            theta_fixed[int(i)] = float(v)
        y = y - a_full @ theta_fixed
        a = a_full[:, free]
        m, p = a.shape
        if self.n_samples < 2 or m <= p:
            raise NoEstimate(f"too little data: {m} equations for {p} parameters")
        u, s, vt = np.linalg.svd(a, full_matrices=False)
        cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        if not cond <= self.max_condition:
            raise NoEstimate(f"regressors ill-conditioned (condition number {cond:.3g} > "
                             f"{self.max_condition:.3g}): no excitation?", cond)
        theta_free = vt.T @ ((u.T @ y) / s)
        resid = y - a @ theta_free
        sigma2 = float(resid @ resid) / (m - p)
        v_s = vt.T / s
        if self.covariance == "paper":
            cov_free = sigma2 * (v_s @ v_s.T)
        else:
            cov_free = _sandwich(u, v_s, resid)
        theta = theta_fixed.copy()
        theta[free] = theta_free
        cov = np.zeros((p_full, p_full))
        cov[np.ix_(free, free)] = cov_free
        # Second stage (time domain): b = mean(z - x theta) per output.
        n = self.n_samples
        bias = (self._sum_z - self._sum_x @ theta) / n
        # Time-domain residual variance of each output, from the running sums.
        sse = (self._sum_zz - 2.0 * self._sum_xz @ theta
               + np.einsum("i,oij,j->o", theta, self._sum_xx, theta) - n * bias**2)
        if self.covariance == "paper":
            bias_se = np.sqrt(np.maximum(sse, 0.0) / max(n - 1, 1) / n)
        else:
            bias_se = self._bias_std_err(theta, bias, sse, cov)
        return SlsfdResult(theta, cov, np.sqrt(np.diag(cov)), bias, bias_se, cond, sigma2,
                           n, self.n_rejected, self.covariance)

    def _bias_std_err(self, theta, bias, sse, cov) -> np.ndarray:
        """Standard error of ``b = mean(z) - mean(x) theta``: the residual mean's, with an
        AR(1) long-run factor ``(1 + phi) / (1 - phi)`` from the residual's lag-1
        autocorrelation, plus what the error of theta carries in (``mean(x)`` is large: the
        throttles sit near 0.6, so this term dominates)."""
        n = self.n_samples
        c0 = np.maximum(sse, 0.0) / n
        phi = np.zeros_like(c0)
        if self._pairs > 2:
            c1 = _lag1(self, theta, bias) / self._pairs
            phi = np.clip(np.divide(c1, c0, out=np.zeros_like(c0), where=c0 > 0), -0.95, 0.95)
        mean_var = c0 * n / max(n - 1, 1) / n * (1.0 + phi) / (1.0 - phi)
        xbar = self._sum_x / n
        carried = np.einsum("oi,ij,oj->o", xbar, cov, xbar)
        return np.sqrt(mean_var + carried)


def _lag1(est: SLSFD, theta, bias) -> np.ndarray:
    """Sum over adjacent pairs of r_i r_{i-1} per output, r = z - x theta - b."""
    b = bias
    return (est._p_zz - est._p_xz1 @ theta - est._p_zx1 @ theta
            + np.einsum("i,oij,j->o", theta, est._p_xx1, theta)
            - b * (est._p_z - est._p_x @ theta) - b * (est._p_z1 - est._p_x1 @ theta)
            + est._pairs * b * b)


def _sandwich(u, v_s, resid) -> np.ndarray:
    """Heteroscedasticity-consistent covariance with one residual power per (harmonic,
    output): the stacked rows are the real parts of every (harmonic, output), then the
    imaginary parts in the same order."""
    half = resid.size // 2
    lev = np.sum(u * u, axis=1)  # leverage h_ii of each row
    r2 = resid**2 / np.maximum(1.0 - lev, 1e-3)  # HC2
    pooled = 0.5 * (r2[:half] + r2[half:])  # Re and Im of the same (harmonic, output)
    omega = np.concatenate([pooled, pooled])
    bread = v_s @ u.T  # (A^T A)^-1 A^T = V S^-1 U^T
    return (bread * omega) @ bread.T
