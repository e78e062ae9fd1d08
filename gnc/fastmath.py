"""Quaternions and 3-vector products on plain floats, for the hot paths (RK4, strapdown).

``scipy.spatial.transform.Rotation`` is the reference everywhere else, and the tests check
these few functions against it; here a Rotation object (or ``numpy.cross``, which costs
about 40 us on 3-vectors) per call would cost more than the whole control step.
Convention: ``q = (x, y, z, w)`` rotates body vectors into the reference frame, as
``Rotation.from_quat(q).apply(v_body)``.
"""

from __future__ import annotations

import math

import numpy as np


def dcm(q) -> tuple:
    """Rotation matrix body -> reference of quaternion ``q`` (x, y, z, w), row-major 3x3."""
    x, y, z, w = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def multiply(a, b) -> tuple:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + bw * ax + ay * bz - az * by,
            aw * by + bw * ay + az * bx - ax * bz,
            aw * bz + bw * az + ax * by - ay * bx,
            aw * bw - ax * bx - ay * by - az * bz)


def from_rotvec(v) -> tuple:
    """Quaternion of rotation vector ``v`` [rad]."""
    vx, vy, vz = v
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle < 1e-12:
        return (0.5 * vx, 0.5 * vy, 0.5 * vz, 1.0)
    s = math.sin(0.5 * angle) / angle
    return (vx * s, vy * s, vz * s, math.cos(0.5 * angle))


def normalize(q) -> tuple:
    """Unit quaternion along ``q``."""
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def rate(q, w) -> tuple:
    """Time derivative of ``q`` for body angular velocity ``w`` [rad/s]."""
    x, y, z, s = q
    p, qq, r = w
    return (0.5 * (s * p + y * r - z * qq), 0.5 * (s * qq + z * p - x * r),
            0.5 * (s * r + x * qq - y * p), -0.5 * (x * p + y * qq + z * r))


def cross(a, b) -> np.ndarray:
    """Cross product of two 3-vectors, as an array."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def dot(a, b) -> float:
    """Dot product of two short float vectors, summed in index order (as :func:`norm`:
    BLAS's rounding depends on the CPU)."""
    s = 0.0
    for x, y in zip(a.tolist() if isinstance(a, np.ndarray) else a,
                    b.tolist() if isinstance(b, np.ndarray) else b, strict=True):
        s += x * y
    return s


def norm(v) -> float:
    """Euclidean norm of a short float vector, its squares summed in index order.

    Not ``v @ v``: numpy's dot goes through BLAS, whose dot kernel fuses the multiply-adds
    on some CPUs (OpenBLAS's AVX-512 / FMA builds) and not on others, so one state gave
    a different last bit from one machine to the next, and the compiled kernels (which
    sum in this order) matched it only on some (``numpy.linalg.norm`` costs ~3 us a call).
    """
    s = 0.0
    for c in v.tolist() if isinstance(v, np.ndarray) else v:
        s += c * c
    return math.sqrt(s)
