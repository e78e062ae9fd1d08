"""6-DoF rigid-body dynamics of the lander about Mars: the truth.

Frame: Mars-centred inertial, +z along the spin axis, +x through the prime meridian at
t = 0. Mars rotates about +z, so planet-relative velocity is ``v - omega x r``; J2 gravity
is axisymmetric about +z and so is written directly in the inertial frame.

State (20 floats): position r [m] (0:3), velocity v [m/s] (3:6), attitude quaternion
body -> inertial, scalar last (6:10), body rates w [rad/s] (10:13), mass [kg] (13), and two
accumulators that the IMU reads: the integral of the specific force at the IMU, body axes
[m/s] (14:17), and the integral of the body rates [rad] (17:20).

Rotational dynamics: ``I w' + w x (I w) = M`` with I = I_full m / m_full. The I' w and
jet-damping terms of a variable-mass body are neglected (they are small over a 60 s burn
at low rates, and the paper's Eqs. 16-17 assume the same rigid-body form).

Integration: fixed-step RK4 at the IMU rate (default 100 Hz, 10 ms) with forces held
constant over the step (zero-order hold of the engine commands, which change at most at the
50 Hz flight-software rate, so the held input is exact rather than approximated). The
fastest free motion is the attitude loop (about 2 rad/s, 0.3 Hz), far below the step rate;
tests/sim/test_dynamics.py checks conservation and fourth-order convergence.

The derivative runs on plain floats: for 20 states it is several times faster than numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gnc.fastmath import dcm, rate

N_STATE = 20


@dataclass(frozen=True)
class BodyParams:
    """Constants of the equations of motion.

    Attributes
    ----------
    mu_m3ps2, radius_m, j2 : planet gravity
    inertia_per_kg : (3,) principal inertia per kilogram of mass [m^2]
    imu_position_m : (3,) IMU location from the CoM, body axes [m]
    roll_damping_radps : float, gain of the ideal RCS roll-rate damper [1/s]
    """

    mu_m3ps2: float
    radius_m: float
    j2: float
    inertia_per_kg: tuple
    imu_position_m: tuple
    roll_damping_radps: float = 0.0


def gravity(x: float, y: float, z: float, mu: float, re: float, j2: float) -> tuple:
    """J2 gravitational acceleration [m/s^2] at inertial position (x, y, z) [m]."""
    r2 = x * x + y * y + z * z
    r = math.sqrt(r2)
    zr2 = z * z / r2
    k = 1.5 * j2 * re * re / r2
    f = -mu / (r2 * r)
    fxy = f * (1.0 + k * (1.0 - 5.0 * zr2))
    return (fxy * x, fxy * y, f * (1.0 + k * (3.0 - 5.0 * zr2)) * z)


def potential(r_m: np.ndarray, mu: float, re: float, j2: float) -> float:
    """J2 gravitational potential energy per kilogram [J/kg] (for conservation checks)."""
    r = float(np.linalg.norm(r_m))
    s2 = (r_m[2] / r) ** 2
    return -mu / r * (1.0 - j2 * (re / r) ** 2 * 0.5 * (3.0 * s2 - 1.0))


def derivative(s, force_b, moment_b, mdot: float, p: BodyParams) -> list:
    """State derivative for body-axis thrust force and moment held over the step.

    Parameters
    ----------
    s : sequence of 20 floats
    force_b : (3,) non-gravitational force on the vehicle, body axes [N]
    moment_b : (3,) moment about the CoM, body axes [N m]
    mdot : float, propellant mass flow [kg/s] (>= 0)
    p : BodyParams
    """
    x, y, z, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz, m = s[:14]
    c = dcm((q0, q1, q2, q3))
    fx, fy, fz = force_b
    ax = (c[0][0] * fx + c[0][1] * fy + c[0][2] * fz) / m
    ay = (c[1][0] * fx + c[1][1] * fy + c[1][2] * fz) / m
    az = (c[2][0] * fx + c[2][1] * fy + c[2][2] * fz) / m
    gx, gy, gz = gravity(x, y, z, p.mu_m3ps2, p.radius_m, p.j2)
    ix, iy, iz = (k * m for k in p.inertia_per_kg)
    mx = moment_b[0] - p.roll_damping_radps * ix * wx
    dwx = (mx - (iz - iy) * wy * wz) / ix
    dwy = (moment_b[1] - (ix - iz) * wz * wx) / iy
    dwz = (moment_b[2] - (iy - ix) * wx * wy) / iz
    dq = rate((q0, q1, q2, q3), (wx, wy, wz))
    # Specific force at the IMU: a_cm + w' x rho + w x (w x rho), body axes.
    rx, ry, rz = p.imu_position_m
    cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
    sx = fx / m + (dwy * rz - dwz * ry) + (wy * cz - wz * cy)
    sy = fy / m + (dwz * rx - dwx * rz) + (wz * cx - wx * cz)
    sz = fz / m + (dwx * ry - dwy * rx) + (wx * cy - wy * cx)
    return [vx, vy, vz, gx + ax, gy + ay, gz + az, dq[0], dq[1], dq[2], dq[3],
            dwx, dwy, dwz, -mdot, sx, sy, sz, wx, wy, wz]


def rk4_step(s: np.ndarray, dt: float, force_b, moment_b, mdot: float,
             p: BodyParams) -> np.ndarray:
    """One RK4 step of ``dt`` seconds with the inputs held (accumulators restart at 0).

    Returns the new state; its entries 14:20 are the IMU's true velocity and angle
    increments over the step.
    """
    s = s.copy()
    s[14:] = 0.0
    args = (force_b, moment_b, mdot, p)
    k1 = np.array(derivative(s.tolist(), *args))
    k2 = np.array(derivative((s + 0.5 * dt * k1).tolist(), *args))
    k3 = np.array(derivative((s + 0.5 * dt * k2).tolist(), *args))
    k4 = np.array(derivative((s + dt * k3).tolist(), *args))
    out = s + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    out[6:10] /= math.sqrt(float(out[6:10] @ out[6:10]))
    return out


def angular_momentum_inertial(s: np.ndarray, p: BodyParams) -> np.ndarray:
    """Rotational angular momentum about the CoM, inertial axes [kg m^2/s]."""
    c = np.array(dcm(tuple(s[6:10])))
    inertia = np.asarray(p.inertia_per_kg) * s[13]
    return c @ (inertia * s[10:13])
