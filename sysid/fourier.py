"""The recursive (sequential) Fourier transform of the paper's Eqs. 3-4.

``X_i(w) = lambda X_{i-1}(w) + x(i) exp(-j w i dt)`` for a fixed set of analysis
frequencies: O(n_freq x n_channels) per sample and no growing arrays. The Euler
approximation omits the factor dt, which cancels in least squares.
"""

from __future__ import annotations

import numpy as np


def harmonic_frequencies(window_s: float, fmax_hz: float = 12.0,
                         fmin_hz: float | None = None) -> np.ndarray:
    """Harmonics ``k / window_s`` in ``[fmin_hz, fmax_hz]`` (default from the first).

    Over a window of exactly ``window_s`` these frequencies are orthogonal to a constant,
    so a bias drops out of the transform.
    """
    if window_s <= 0:
        raise ValueError(f"window_s = {window_s}: must be > 0 s")
    df = 1.0 / window_s
    lo = df if fmin_hz is None else fmin_hz
    k = np.arange(int(np.ceil(lo / df - 1e-9)), int(np.floor(fmax_hz / df + 1e-9)) + 1)
    k = k[k > 0]
    if k.size == 0:
        raise ValueError(f"no harmonic of 1/{window_s:g} s lies in [{lo:g}, {fmax_hz:g}] Hz")
    return k * df


class RecursiveFourier:
    """Running discrete Fourier transform of ``shape``-shaped samples.

    Parameters
    ----------
    freqs_hz : (n_freq,)
        Analysis frequencies [Hz].
    dt_s : float
        Sample interval [s].
    shape : tuple
        Shape of one sample.
    forgetting : float
        Factor ``lambda`` in (0, 1] applied to the past at each sample (1 = none, as in
        the paper; Morelli's real-time method uses e.g. 0.999).
    """

    def __init__(self, freqs_hz, dt_s: float, shape=(), forgetting: float = 1.0):
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting = {forgetting}: must be in (0, 1]")
        if not (np.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s = {dt_s!r}: must be a finite sample interval > 0 s")
        if not np.isfinite(np.asarray(freqs_hz, float)).all():
            raise ValueError("freqs_hz: must be finite")
        self.freqs_hz = np.asarray(freqs_hz, float)
        self.omega = 2.0 * np.pi * self.freqs_hz
        self.dt = float(dt_s)
        self.forgetting = forgetting
        self.shape = tuple(shape)
        self.value = np.zeros((self.freqs_hz.size, *self.shape), complex)
        self.count = 0
        self._step = np.exp(-1j * self.omega * self.dt)
        self._phasor = np.ones_like(self._step)  # exp(-j w i dt) for i = count
        self._expand = (slice(None),) + (None,) * len(self.shape)

    def advance(self) -> None:
        """Move the time index on by one sample without adding data (a missing sample)."""
        self.count += 1
        self._phasor = self._phasor * self._step
        if self.count % 256 == 0:  # keep |phasor| = 1 against round-off
            self._phasor = np.exp(-1j * self.omega * self.dt * self.count)

    def update(self, sample) -> None:
        """Add one sample at time index ``count`` and advance."""
        if self.forgetting != 1.0:
            self.value *= self.forgetting
        self.value += self._phasor[self._expand] * np.asarray(sample, float)
        self.advance()
