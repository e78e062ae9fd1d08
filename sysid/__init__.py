"""Estimation: the recursive Fourier transform, SLSFD with covariance, IMU regressors.

numpy and scipy only; imports none of gnc, design or sim.
"""

from sysid.fourier import RecursiveFourier, harmonic_frequencies
from sysid.lag import LagFit, fit_with_lag, lag_filter, per_engine_lags
from sysid.slsfd import SLSFD, NoEstimate, SlsfdResult, fit_error

__all__ = ["SLSFD", "NoEstimate", "SlsfdResult", "fit_error", "RecursiveFourier",
           "harmonic_frequencies", "LagFit", "fit_with_lag", "lag_filter",
           "per_engine_lags"]
