"""Compiled (numba) twins of the strapdown propagation step and of the centre-of-mass state.

:meth:`gnc.navigation.StrapdownNavigator.update` and ``.state`` are the references (plain
floats and small numpy, for reading); these are the same arithmetic, compiled, for the
IMU-rate and flight-software-rate hot paths. tests/gnc/test_navigation_kernels.py holds
them together.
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
def _step_into(r, v, q, dv, dth, dt, mu, radius, j2, r_new, v_new, omega):
    """:func:`_step` writing the new position, velocity and rate into ``r_new``,
    ``v_new`` and ``omega`` (an array made in compiled code and returned costs some
    0.3 us to box, more than one made by the caller); returns the new attitude."""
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
    r_new[0], r_new[1], r_new[2] = rx + h * (vx + nx), ry + h * (vy + ny), rz + h * (vz + nz)
    v_new[0], v_new[1], v_new[2] = nx, ny, nz
    qx, qy, qz, qw = _multiply(q, _from_rotvec((d0, d1, d2)))
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    omega[0], omega[1], omega[2] = d0 / dt, d1 / dt, d2 / dt
    return (qx / n, qy / n, qz / n, qw / n)


@njit(cache=True)
def _step(r, v, q, dv, dth, dt, mu, radius, j2):
    r_new, v_new, omega = np.empty(3), np.empty(3), np.empty(3)
    q_new = _step_into(r, v, q, dv, dth, dt, mu, radius, j2, r_new, v_new, omega)
    return r_new, v_new, q_new, omega


def strapdown_step(r, v, q, dv, dth, dt_s: float, mu: float, radius: float, j2: float):
    """One compiled strapdown step: ``(r, v, q, omega)`` after ``dt_s`` (see the module)."""
    return _step(r, v, (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                 np.asarray(dv, dtype=np.float64), np.asarray(dth, dtype=np.float64),
                 float(dt_s), mu, radius, j2)


@njit(cache=True)
def _com_state_into(r, v, q, omega, lever, r_cm, v_cm, c):
    """:func:`_com_state` into ``r_cm``, ``v_cm`` and ``c`` (see :func:`_step_into`)."""
    d = _dcm(q)
    for i in range(3):
        for j in range(3):
            c[i, j] = d[i][j]
    w0, w1, w2 = omega[0], omega[1], omega[2]
    l0, l1, l2 = lever[0], lever[1], lever[2]
    x0, x1, x2 = w1 * l2 - w2 * l1, w2 * l0 - w0 * l2, w0 * l1 - w1 * l0  # omega x lever
    for i in range(3):
        r_cm[i] = r[i] - (c[i, 0] * l0 + c[i, 1] * l1 + c[i, 2] * l2)
        v_cm[i] = v[i] - (c[i, 0] * x0 + c[i, 1] * x1 + c[i, 2] * x2)


@njit(cache=True)
def _com_state(r, v, q, omega, lever):
    r_cm, v_cm, c = np.empty(3), np.empty(3), np.empty((3, 3))
    _com_state_into(r, v, q, omega, lever, r_cm, v_cm, c)
    return r_cm, v_cm, c


def com_state(r, v, q, omega, lever):
    """Centre-of-mass ``(r [m], v [m/s], dcm)`` of the IMU point's state (as
    :meth:`gnc.navigation.StrapdownNavigator.state`)."""
    return _com_state(r, v, (float(q[0]), float(q[1]), float(q[2]), float(q[3])), omega,
                      lever)
