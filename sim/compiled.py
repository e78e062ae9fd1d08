"""Compiled (numba) twins of the simulation's per-step hot paths.

``sim.dynamics.rk4_step`` stays the reference, written for reading; the kernels here do the
same arithmetic in the same order on float64 arrays and are compiled once (numba's on-disk
cache, so a process after the first pays nothing). ``[sim] compiled = false`` flies the
reference instead; tests/sim/test_compiled.py holds the two to 1e-9 over a whole flight.

Parameters travel as one float64 array (:func:`pack_params`) because numba compiles a
function per argument type and a frozen dataclass is not one it accepts.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.dynamics import BodyParams, gravity
from sim.engines import output_of

_gravity = njit(cache=True)(gravity)  # the reference function itself, compiled

# Layout of the packed parameters.
_MU, _RE, _J2, _IPK, _RHO, _ROLL = 0, 1, 2, 3, 6, 9
N_PARAMS = 10


def pack_params(p: BodyParams) -> np.ndarray:
    """``BodyParams`` as the float64 array the kernels take."""
    out = np.empty(N_PARAMS)
    out[_MU], out[_RE], out[_J2] = p.mu_m3ps2, p.radius_m, p.j2
    out[_IPK:_IPK + 3] = p.inertia_per_kg
    out[_RHO:_RHO + 3] = p.imu_position_m
    out[_ROLL] = p.roll_damping_radps
    return out


@njit(cache=True)
def _derivative(s, fb, mb, mdot, p, out):
    x, y, z = s[0], s[1], s[2]
    vx, vy, vz = s[3], s[4], s[5]
    q0, q1, q2, q3 = s[6], s[7], s[8], s[9]
    wx, wy, wz, m = s[10], s[11], s[12], s[13]
    # dcm((q0, q1, q2, q3)) of gnc.fastmath, scalar last.
    c00 = 1 - 2 * (q1 * q1 + q2 * q2)
    c01 = 2 * (q0 * q1 - q2 * q3)
    c02 = 2 * (q0 * q2 + q1 * q3)
    c10 = 2 * (q0 * q1 + q2 * q3)
    c11 = 1 - 2 * (q0 * q0 + q2 * q2)
    c12 = 2 * (q1 * q2 - q0 * q3)
    c20 = 2 * (q0 * q2 - q1 * q3)
    c21 = 2 * (q1 * q2 + q0 * q3)
    c22 = 1 - 2 * (q0 * q0 + q1 * q1)
    fx, fy, fz = fb[0], fb[1], fb[2]
    ax = (c00 * fx + c01 * fy + c02 * fz) / m
    ay = (c10 * fx + c11 * fy + c12 * fz) / m
    az = (c20 * fx + c21 * fy + c22 * fz) / m
    gx, gy, gz = _gravity(x, y, z, p[_MU], p[_RE], p[_J2])
    ix, iy, iz = p[_IPK] * m, p[_IPK + 1] * m, p[_IPK + 2] * m
    mx = mb[0] - p[_ROLL] * ix * wx
    dwx = (mx - (iz - iy) * wy * wz) / ix
    dwy = (mb[1] - (ix - iz) * wz * wx) / iy
    dwz = (mb[2] - (iy - ix) * wx * wy) / iz
    rx, ry, rz = p[_RHO], p[_RHO + 1], p[_RHO + 2]
    cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
    out[0], out[1], out[2] = vx, vy, vz
    out[3], out[4], out[5] = gx + ax, gy + ay, gz + az
    # rate() of gnc.fastmath.
    out[6] = 0.5 * (q3 * wx + q1 * wz - q2 * wy)
    out[7] = 0.5 * (q3 * wy + q2 * wx - q0 * wz)
    out[8] = 0.5 * (q3 * wz + q0 * wy - q1 * wx)
    out[9] = -0.5 * (q0 * wx + q1 * wy + q2 * wz)
    out[10], out[11], out[12] = dwx, dwy, dwz
    out[13] = -mdot
    out[14] = fx / m + (dwy * rz - dwz * ry) + (wy * cz - wz * cy)
    out[15] = fy / m + (dwz * rx - dwx * rz) + (wz * cx - wx * cz)
    out[16] = fz / m + (dwx * ry - dwy * rx) + (wx * cy - wy * cx)
    out[17], out[18], out[19] = wx, wy, wz


@njit(cache=True)
def _rk4(s, dt, fb, mb, mdot, p):
    n = s.shape[0]
    s0 = s.copy()
    s0[14:] = 0.0
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    _derivative(s0, fb, mb, mdot, p, k1)
    for i in range(n):
        tmp[i] = s0[i] + 0.5 * dt * k1[i]
    _derivative(tmp, fb, mb, mdot, p, k2)
    for i in range(n):
        tmp[i] = s0[i] + 0.5 * dt * k2[i]
    _derivative(tmp, fb, mb, mdot, p, k3)
    for i in range(n):
        tmp[i] = s0[i] + dt * k3[i]
    _derivative(tmp, fb, mb, mdot, p, k4)
    out = np.empty(n)
    for i in range(n):
        out[i] = s0[i] + dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    qn = math.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
    for i in range(6, 10):
        out[i] /= qn
    return out


def rk4_step(s: np.ndarray, dt: float, force_b, moment_b, mdot: float,
             packed: np.ndarray) -> np.ndarray:
    """Compiled :func:`sim.dynamics.rk4_step`; ``packed`` from :func:`pack_params`."""
    return _rk4(s, float(dt), np.asarray(force_b, np.float64),
                np.asarray(moment_b, np.float64), float(mdot), packed)


# -- engines -------------------------------------------------------------------------------
# Failure modes as the kernel takes them.
MODE_CODES = {"loss": 0, "stuck": 1, "partial": 2}


# Columns of the packed engine parameters (:func:`pack_engines`).
_LO, _HI, _LAG, _TMAX, _FLOW, _FORCE, _MOMENT = 0, 1, 2, 3, 4, 5, 8
N_ENGINE_PARAMS = 11


def pack_engines(throttle_min, throttle_max, lags_s, max_thrust_n, flow_per_n,
                 force_per_n, moment_per_n) -> np.ndarray:
    """Each engine's parameters as the (n, 11) float64 array :func:`engine_step` takes."""
    n = len(np.atleast_1d(max_thrust_n))
    out = np.empty((n, N_ENGINE_PARAMS))
    for col, v in ((_LO, throttle_min), (_HI, throttle_max), (_LAG, lags_s),
                   (_TMAX, max_thrust_n), (_FLOW, flow_per_n)):
        out[:, col] = v
    out[:, _FORCE:_FORCE + 3] = force_per_n
    out[:, _MOMENT:_MOMENT + 3] = moment_per_n
    return out


def pack_failures(failures) -> np.ndarray:
    """``FailureConfig``s (in time order) as (m, 4) rows: engine, mode code, can shut
    down, efficiency."""
    out = np.zeros((len(failures), 4))
    for row, f in zip(out, failures, strict=True):
        row[:] = f.engine, MODE_CODES[f.mode], float(f.can_shut_down), f.efficiency
    return out


@njit(cache=True)
def engine_step(command, lit, params, dt, state, memory, queue, delay_steps, rate,
                failures, n_failed, out, clipped, wrench):
    """One step of :meth:`sim.engines.Engines._step` (clip, dead time, slew, lag,
    failures, sums), the same arithmetic in the same order, in place.

    ``params`` from :func:`pack_engines`, ``failures`` from :func:`pack_failures` (the
    first ``n_failed`` have begun). ``state`` (2, n) is [lagged, slewed] throttle;
    ``memory`` = [steps taken, lag started, slew started]; ``queue`` (delay_steps + 1, n)
    holds the recent clipped commands, command k in row k % (delay_steps + 1) (the
    reference's list: the command ``delay_steps`` ago, the first one before that).
    ``out`` (3, n) gets the throttle flown, the thrust [N] and the clip amount; ``clipped``
    the clipped flags; ``wrench`` force (3) [N], moment (3) [N m], propellant flow [kg/s].
    """
    n = command.shape[0]
    target = np.empty(n)
    for i in range(n):
        c, lo, hi = command[i], params[i, _LO], params[i, _HI]
        if lit[i]:
            target[i] = min(max(c, lo), hi)
            clipped[i] = (c < lo - 1e-9) or (c > hi + 1e-9)
        else:
            target[i] = 0.0
            clipped[i] = False
        out[2, i] = abs(c - target[i]) if clipped[i] else 0.0
    k = int(memory[0])
    memory[0] += 1.0
    if delay_steps > 0:
        rows = delay_steps + 1
        queue[k % rows, :] = target
        j = max(k - delay_steps, 0) % rows
        for i in range(n):
            target[i] = queue[j, i]
    if rate > 0.0:
        if memory[2] == 0.0:
            state[1, :] = target
            memory[2] = 1.0
        step = rate * dt
        for i in range(n):
            state[1, i] = state[1, i] + min(max(target[i] - state[1, i], -step), step)
            target[i] = state[1, i]
    throttle = out[0]
    if memory[1] == 0.0:
        memory[1] = 1.0
        for i in range(n):
            state[0, i] = target[i]
            throttle[i] = target[i]
    else:
        for i in range(n):
            x0, lag = state[0, i], params[i, _LAG]
            if lag > 0.0:
                decay = math.exp(-dt / lag)
                gain = lag / dt * (1.0 - decay)
            else:
                decay = 0.0
                gain = 0.0
            state[0, i] = target[i] + (x0 - target[i]) * decay
            throttle[i] = target[i] + (x0 - target[i]) * gain
    for j in range(n_failed):
        i = int(failures[j, 0]) - 1
        mode = int(failures[j, 1])
        if mode == 0:
            throttle[i] = 0.0
        elif mode == 1:
            throttle[i] = params[i, _HI] if (lit[i] or failures[j, 2] == 0.0) else 0.0
        else:
            throttle[i] *= failures[j, 3]
    for a in range(7):
        wrench[a] = 0.0
    for i in range(n):
        t = throttle[i] * params[i, _TMAX]
        out[1, i] = t
        for a in range(3):
            wrench[a] += t * params[i, _FORCE + a]
            wrench[3 + a] += t * params[i, _MOMENT + a]
        wrench[6] += t * params[i, _FLOW]


# -- one physics step ----------------------------------------------------------------------
@njit(cache=True)
def _physics(s, dt, command, lit, params, state, memory, queue, delay_steps, rate, failures,
             n_failed, propellant, body, gain, bias_dt, sigma, noise, out, clipped, wrench,
             extra, s_out):
    engine_step(command, lit, params, dt, state, memory, queue, delay_steps, rate, failures,
                n_failed, out, clipped, wrench)
    burn = wrench[6] * dt
    if not burn <= propellant:  # the last drop: a fraction of the step's thrust
        f = max(propellant, 0.0) / burn
        for i in range(out.shape[1]):
            out[0, i] *= f
            out[1, i] *= f
        for a in range(7):
            wrench[a] *= f
    s_new = _rk4(s, dt, wrench[0:3], wrench[3:6], wrench[6], body)
    finite = True
    for i in range(s_new.shape[0]):
        s_out[i] = s_new[i]  # into the caller's array: a returned one costs its boxing
        if not math.isfinite(s_new[i]):
            finite = False
    for i in range(6):  # (1 + sf) x + b dt + N sqrt(dt) n, as sim.imu.Imu.measure
        extra[i] = gain[i] * s_new[14 + i] + bias_dt[i] + sigma[i] * noise[i]
    extra[6] = 1.0 if finite else 0.0
    extra[7] = math.sqrt(s_new[0] * s_new[0] + s_new[1] * s_new[1] + s_new[2] * s_new[2])


class FusedPhysics:
    """The engines, the rigid body and the IMU of one physics step in one compiled call:
    :meth:`sim.engines.Engines.step` (the tanks' last drop included),
    :func:`rk4_step` and :meth:`sim.imu.Imu.measure`, the same arithmetic in the same order
    (the plain loop of ``sim.run`` is the reference; tests/sim/test_compiled.py holds
    whole flights together).

    Parameters
    ----------
    engines : sim.engines.Engines, built with ``compiled=True``
    imu : sim.imu.Imu
    packed : (N_PARAMS,) from :func:`pack_params`
    """

    def __init__(self, engines, imu, packed: np.ndarray):
        self.engines, self.imu, self.packed = engines, imu, packed
        self._state = engines.kernel_state()
        n = engines.geom.n
        self._scratch = (np.empty((3, n)), np.empty(n, np.bool_), np.empty(7))

    def step(self, s, command, lit, time_s: float, dt_s: float, propellant_kg: float,
             output: bool = True):
        """``(engine output, new state, dv, dtheta, finite, |r| [m])`` of the step that
        starts at ``time_s`` from state ``s``; the engine output is None unless
        ``output`` (a step whose caller does not read it need not build it)."""
        n = len(command)
        if output:
            out, clipped, wrench = np.empty((3, n)), np.empty(n, np.bool_), np.empty(7)
        else:  # nothing handed out: the scratch arrays serve
            out, clipped, wrench = self._scratch
        extra = np.empty(8)
        gain, bias_dt, sigma, noise = self.imu.error_terms(dt_s)
        params, state, memory, queue, delay, rate, failures = self._state
        s_new = np.empty(len(s))
        _physics(s, float(dt_s), np.asarray(command, float), np.asarray(lit, np.bool_), params,
                 state, memory, queue, delay, rate, failures, self.engines.failed(time_s),
                 float(propellant_kg), self.packed, gain, bias_dt, sigma, noise, out, clipped,
                 wrench, extra, s_new)
        return (output_of(out, clipped, wrench) if output else None, s_new, extra[0:3],
                extra[3:6], extra[6] == 1.0, float(extra[7]))
