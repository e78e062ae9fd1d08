"""Measurements and regressors of the plant model from IMU data (paper Eqs. 12-17).

Measurements are the non-dimensional force and moments on the vehicle,
``[C_x, C_my, C_mz] = [F_x / T_max, M_y / (T_max D), M_z / (T_max D)]``, reconstructed
from the IMU with the rigid-body equations about the centre of mass:

- ``F = m (a_imu - w' x rho - w x (w x rho))``, the paper's Eq. 15 (rho is the IMU's
  position from the CoM; the paper writes the CoM-from-IMU vector, hence its signs);
- ``M = I w' + w x (I w)``. The paper's Eqs. 16-17 add ``m (r_IMU2CoM x a_sensed)``, which is
  the moment about the IMU rather than the CoM; with engine arms measured from the CoM that
  term biases every efficiency by the thrust times the IMU offset (0.1 m x 480 kN here, half
  a unit of C_my), so it is left out (tests/sysid/test_regressors.py shows both).

Regressors are the commanded throttles times each engine's nominal row of Eq. 10d, so that
``C = X theta + theta_b`` with theta = 1 for a healthy engine.

Angular acceleration is not measured. The IMU gives interval averages of the rate, which
are samples of the box-filtered rate at the interval midpoints; differentiating them gives
the interval average of the angular acceleration, aligned in time with the interval's
average specific force and the throttle held over it. The five-point central stencil
``(-w_{k+2} + 8 w_{k+1} - 8 w_{k-1} + w_{k-2}) / (12 dt)`` does it to fourth order for a
smooth rate: its gain error at 12 Hz and 100 Hz sampling is 1 % where the three-point
difference loses 9 % (sin(w dt) / (w dt)). Two samples of latency buy that; a one-sided
difference would be half a sample late, a 0.38 rad phase error at 12 Hz. The
frequency-domain fit then rejects the noise that differencing amplifies above the
analysis band.

The engines' thrust is not smooth: it is held over each interval (the throttle is a
zero-order hold, and a lagging engine's thrust is flown as its interval mean). With the
angular acceleration ``a_j`` held over interval j the mean rate of the interval is
``w(s_j) + dt a_j / 2`` (``s_j`` its start), and the stencil returns
``(-a_{k-2} / 2 + 3 a_{k-1} + 7 a_k + 3 a_{k+1} - a_{k+2} / 2) / 12``
(:data:`STENCIL_ON_HELD`), not ``a_k``: a gain of ``(7 + 6 cos x - cos 2x) / 12`` at
``x = w dt``, 0.943 at 12 Hz and 100 Hz, which read every efficiency 1-2 % low (a
noise-free check-out read the eight healthy engines 0.975-0.991). The moment rows'
regressors are therefore passed through the same kernel (:func:`stencil_matched`), which
is exact for held thrust: both sides of the equation-error model see the same filter.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np
from numba import njit


def force_moment(accel_mps2, omega_radps, omega_dot_radps2, mass_kg: float, inertia_kgm2,
                 imu_position_m) -> tuple[np.ndarray, np.ndarray]:
    """Force [N] and moment about the CoM [N m], body axes, from IMU quantities.

    Parameters
    ----------
    accel_mps2 : (3,) specific force sensed at the IMU, body axes
    omega_radps, omega_dot_radps2 : (3,) body rates and angular acceleration
    mass_kg : float
    inertia_kgm2 : (3,) principal moments of inertia
    imu_position_m : (3,) IMU position from the CoM, body axes
    """
    a = np.asarray(accel_mps2, float)
    w = np.asarray(omega_radps, float)
    wd = np.asarray(omega_dot_radps2, float)
    rho = np.asarray(imu_position_m, float)
    inertia = np.asarray(inertia_kgm2, float)
    a_cm = a - _cross(wd, rho) - _cross(w, _cross(w, rho))
    return mass_kg * a_cm, inertia * wd + _cross(w, inertia * w)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # numpy.cross costs ~40 us on 3-vectors (axis handling); this runs every IMU sample.
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]))


class AlignedSample(NamedTuple):
    """One IMU interval with everything referred to its midpoint."""

    accel_mps2: np.ndarray
    omega_radps: np.ndarray
    omega_dot_radps2: np.ndarray
    throttle: np.ndarray


class ImuAligner:
    """Turns a stream of IMU increments and held throttles into aligned samples.

    ``push(dv, dtheta, throttle)`` for interval k returns the aligned sample of interval
    k - 2 (or ``None`` for the first four), whose angular acceleration is the five-point
    central difference of the neighbouring average rates. ``compiled``: the same numbers
    from one compiled call a sample (tests/sysid/test_regressors.py holds the two together).
    """

    def __init__(self, dt_s: float, compiled: bool = False):
        self.dt = float(dt_s)
        self._buf: deque = deque(maxlen=5)
        # Compiled: the last five intervals' mean rates in one (5, 6) array, the stencil
        # in one call (:func:`_push_rates`, the same arithmetic); their throttles in _buf.
        self._rates = np.zeros((5, 6)) if compiled else None
        self._pushed = 0

    def push(self, dv_mps, dtheta_rad, throttle) -> AlignedSample | None:
        if self._rates is not None:
            self._pushed += 1
            self._buf.append(np.asarray(throttle, float))
            full = self._pushed >= 5
            a, w, w_dot = (np.empty(3), np.empty(3), np.empty(3)) if full else \
                (_NO_OUT, _NO_OUT, _NO_OUT)
            _push_rates(np.asarray(dv_mps, dtype=np.float64),
                        np.asarray(dtheta_rad, dtype=np.float64), self.dt, self._rates, full,
                        a, w, w_dot)
            return AlignedSample(a, w, w_dot, self._buf[2]) if full else None
        # Plain floats until a sample is returned: three components are cheaper in float
        # arithmetic than in numpy calls (the same divisions, the same numbers), and only
        # the middle interval's arrays are ever built.
        dt = self.dt
        dv0, dv1, dv2 = np.asarray(dv_mps, float).tolist()
        w0, w1, w2 = np.asarray(dtheta_rad, float).tolist()
        self._buf.append(((dv0 / dt, dv1 / dt, dv2 / dt), (w0 / dt, w1 / dt, w2 / dt),
                          np.asarray(throttle, float)))
        if len(self._buf) < 5:
            return None
        (_, m2, _), (_, m1, _), (a0, w0, t0), (_, p1, _), (_, p2, _) = self._buf
        k = 12.0 * dt
        return AlignedSample(np.array(a0), np.array(w0), np.array((
            (m2[0] - 8.0 * m1[0] + 8.0 * p1[0] - p2[0]) / k,
            (m2[1] - 8.0 * m1[1] + 8.0 * p1[1] - p2[1]) / k,
            (m2[2] - 8.0 * m1[2] + 8.0 * p1[2] - p2[2]) / k)), t0)


_NO_OUT = np.zeros(3)  # the outputs of a push that returns no sample (never written)


@njit(cache=True)
def _push_rates(dv, dth, dt, rates, full, accel, omega, omega_dot):
    """:meth:`ImuAligner.push`'s arithmetic: shift the five intervals' mean rates
    ``rates`` (rows oldest first: specific force, then body rate) by one, add this
    interval's, and (``full``) write the middle interval's and its rate's five-point
    derivative, in the plain code's order of operations."""
    for i in range(4):
        for j in range(6):
            rates[i, j] = rates[i + 1, j]
    for j in range(3):
        rates[4, j] = dv[j] / dt
        rates[4, 3 + j] = dth[j] / dt
    if full:
        k = 12.0 * dt
        for j in range(3):
            accel[j] = rates[2, j]
            omega[j] = rates[2, 3 + j]
            omega_dot[j] = (rates[0, 3 + j] - 8.0 * rates[1, 3 + j] + 8.0 * rates[3, 3 + j]
                            - rates[4, 3 + j]) / k


def measurement(sample: AlignedSample, mass_kg: float, inertia_kgm2, imu_position_m,
                scales) -> np.ndarray:
    """``[C_x, C_my, C_mz]`` of one aligned sample (Eqs. 12-17)."""
    f, m = force_moment(sample.accel_mps2, sample.omega_radps, sample.omega_dot_radps2,
                        mass_kg, inertia_kgm2, imu_position_m)
    return np.array([f[0], m[1], m[2]]) / np.asarray(scales, float)


# What the five-point stencil of interval-mean rates makes of an angular acceleration held
# over each interval: weights on the held values at k-2 .. k+2 (see the module docstring).
STENCIL_ON_HELD = np.array([-0.5, 3.0, 7.0, 3.0, -0.5]) / 12.0
# The measurement's rows made from the stencil's angular acceleration: C_my, C_mz.
MOMENT_ROWS = (1, 2)


def stencil_matched(xs, first: int, count: int, rows=MOMENT_ROWS) -> np.ndarray:
    """Regressor samples ``xs[first:first + count]`` with the outputs ``rows`` seen as the
    measurement sees them: through :data:`STENCIL_ON_HELD` over their neighbours.

    Parameters
    ----------
    xs : (M, n_out, ...) regressors of consecutive IMU intervals, each the interval's held
        (or interval-mean) thrust; two before ``first`` and two after the last are used
        (missing ones repeat the nearest: an engine settled there).
    first, count : int
        The window's samples in ``xs``.
    rows : sequence of int
        Outputs measured through the stencil (empty: ``xs`` as it is).
    """
    xs = np.asarray(xs, float)
    out = xs[first:first + count].copy()
    rows = list(rows)
    if rows and count > 0:
        # Compiled: the lag search calls this some 150 times a fit, and the fancy indexing
        # of the numpy form cost a quarter of each call.
        _stencil_rows(np.ascontiguousarray(xs).reshape(len(xs), xs.shape[1], -1), first,
                      count, np.asarray(rows, np.int64), STENCIL_ON_HELD,
                      out.reshape(count, xs.shape[1], -1))
    return out


@njit(cache=True)
def _stencil_rows(xs, first, count, rows, weights, out):
    """``out[k, r] = sum_j weights[j] xs[first - 2 + k + j, r]`` for the rows ``r``, the
    sample index held inside ``xs``; summed in j's order from zero, as the numpy form
    ``sum(w * ext[j:j + count] for j, w in ...)`` did (the same numbers to the bit)."""
    last = xs.shape[0] - 1
    for k in range(count):
        for r in rows:
            for p in range(xs.shape[2]):
                acc = 0.0
                for j in range(weights.shape[0]):
                    i = min(max(first - 2 + k + j, 0), last)
                    acc = acc + weights[j] * xs[i, r, p]
                out[k, r, p] = acc


def regressor(throttle, nominal_effectiveness, scales) -> np.ndarray:
    """Regressor matrix (3, n): throttle times each engine's nominal scaled Q row."""
    return np.asarray(nominal_effectiveness, float) / np.asarray(scales, float)[:, None] \
        * np.asarray(throttle, float)
