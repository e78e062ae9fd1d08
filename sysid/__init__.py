"""Estimation: the recursive Fourier transform, SLSFD with covariance, IMU regressors.

numpy and scipy only; imports none of gnc, design or sim.
"""

from sysid.fourier import RecursiveFourier, harmonic_frequencies
from sysid.slsfd import SLSFD, NoEstimate, SlsfdResult, fit_error

__all__ = ["SLSFD", "NoEstimate", "SlsfdResult", "fit_error", "RecursiveFourier",
           "harmonic_frequencies"]
