"""Compiled (numba) twin of the strapdown propagation step.

:meth:`gnc.navigation.StrapdownNavigator.update` is the reference (plain floats, for
reading); this is the same arithmetic in the same order, compiled, for the IMU-rate hot
path. tests/gnc/test_navigation_kernels.py holds the two together.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gnc import fastmath
from gnc.planet import j2_gravity_xyz

_gravity = njit(cache=True)(j2_gravity_xyz)
_dcm = njit(cache=True)(fastmath.dcm)  # the reference functions themselves, compiled
_multiply = njit(cache=True)(fastmath.multiply)
_from_rotvec = njit(cache=True)(fastmath.from_rotvec)


@njit(cache=True)
def _step(r, v, q, dv, dth, dt, mu, radius, j2):
    d0, d1, d2 = dth[0], dth[1], dth[2]
    half = _multiply(q, _from_rotvec((0.5 * d0, 0.5 * d1, 0.5 * d2)))
    c = _dcm(half)
    dvx, dvy, dvz = dv[0], dv[1], dv[2]
    rx, ry, rz = r[0], r[1], r[2]
    vx, vy, vz = v[0], v[1], v[2]
    h = 0.5 * dt
    gx, gy, gz = _gravity(rx + h * vx, ry + h * vy, rz + h * vz, mu, radius, j2)
    nx = vx + c[0][0] * dvx + c[0][1] * dvy + c[0][2] * dvz + gx * dt
    ny = vy + c[1][0] * dvx + c[1][1] * dvy + c[1][2] * dvz + gy * dt
    nz = vz + c[2][0] * dvx + c[2][1] * dvy + c[2][2] * dvz + gz * dt
    r_new = np.array([rx + h * (vx + nx), ry + h * (vy + ny), rz + h * (vz + nz)])
    v_new = np.array([nx, ny, nz])
    qx, qy, qz, qw = _multiply(q, _from_rotvec((d0, d1, d2)))
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    omega = np.array([d0 / dt, d1 / dt, d2 / dt])
    return r_new, v_new, (qx / n, qy / n, qz / n, qw / n), omega


def strapdown_step(r, v, q, dv, dth, dt_s: float, mu: float, radius: float, j2: float):
    """One compiled strapdown step: ``(r, v, q, omega)`` after ``dt_s`` (see the module)."""
    return _step(r, v, (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                 np.asarray(dv, dtype=np.float64), np.asarray(dth, dtype=np.float64),
                 float(dt_s), mu, radius, j2)
