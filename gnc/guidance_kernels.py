"""Compiled (numba) twin of the gravity-turn predictor.

:func:`gnc.guidance.predict_gate_miss` is the reference, vectorised over the candidate
throttles for reading; this runs each candidate's midpoint integration as a scalar loop
(the predictor is called a few dozen times per update, each a few hundred small steps, and
numpy's per-operation overhead was 2 ms of it). Same arithmetic in the same order;
tests/gnc/test_guidance_kernels.py holds the two together.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _deriv(v, gam, h, m, a_full, mdot, g, radius):
    sg, cg = math.sin(gam), math.cos(gam)
    return (-a_full / m + g * sg, g * cg / max(v, 1e-3) - v * cg / (radius + h), -v * sg,
            -mdot)


@njit(cache=True)
def _miss(thr, speed, fpa_down, height, mass, thrust_full, mdot_full, g, radius, v_gate,
          max_steps):
    k = thr.size
    out = np.empty(k)
    t_go = 2.0 * max(height, 0.0) / max(speed * math.sin(max(fpa_down, 0.05)) + v_gate, 1e-3)
    dt = min(max(t_go / 40.0, 0.02), 1.0)
    half_pi = 0.5 * math.pi
    for i in range(k):
        a_full = thr[i] * thrust_full
        mdot = thr[i] * mdot_full
        v, gam, h, m = speed, fpa_down, height, mass
        done = False
        for _ in range(max_steps):
            dv, dg, dh, dm = _deriv(v, gam, h, m, a_full, mdot, g, radius)
            v2, g2, h2, m2 = _deriv(v + 0.5 * dt * dv, gam + 0.5 * dt * dg, h + 0.5 * dt * dh,
                                    m + 0.5 * dt * dm, a_full, mdot, g, radius)
            vn = v + dt * v2
            gn = min(gam + dt * g2, half_pi)
            hn = h + dt * h2
            mn = m + dt * m2
            if hn <= 0.0:
                f = h / max(h - hn, 1e-12)
                vg = v + f * (vn - v)
                out[i] = vg * vg - v_gate ** 2
                done = True
                break
            if vn <= v_gate:
                f = (v - v_gate) / max(v - vn, 1e-12)
                a_net = max(a_full / m - g, 0.1)
                out[i] = -2.0 * a_net * (h + f * (hn - h))
                done = True
                break
            v, gam, h, m = vn, gn, hn, mn
        if not done:
            out[i] = -2.0 * g * h
    return out


def predict_gate_miss(throttle, speed_mps: float, fpa_down_rad: float,
                      height_to_gate_m: float, mass_kg: float, thrust_full_n: float,
                      mdot_full_kgps: float, g_mps2: float, radius_m: float,
                      gate_speed_mps: float, max_steps: int = 400) -> np.ndarray:
    """Compiled :func:`gnc.guidance.predict_gate_miss` (same arguments, same result)."""
    return _miss(np.asarray(throttle, dtype=np.float64).ravel(), float(speed_mps),
                 float(fpa_down_rad), float(height_to_gate_m), float(mass_kg),
                 float(thrust_full_n), float(mdot_full_kgps), float(g_mps2), float(radius_m),
                 float(gate_speed_mps), int(max_steps))


@njit(cache=True)
def _kinematics_into(r, v, rotation, site_radius, up, v_rel):
    """:func:`_kinematics` with ``up`` and ``v_rel`` written into the caller's arrays (an
    array returned from compiled code costs some 0.3 us to box); returns ``(height,
    speed, |r|)``."""
    rn = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    for i in range(3):
        up[i] = r[i] / rn
    v_rel[0] = v[0] - -rotation * r[1]
    v_rel[1] = v[1] - rotation * r[0]
    v_rel[2] = v[2] - 0.0
    speed = math.sqrt(v_rel[0] * v_rel[0] + v_rel[1] * v_rel[1] + v_rel[2] * v_rel[2])
    return rn - site_radius, speed, rn


@njit(cache=True)
def _kinematics(r, v, rotation, site_radius):
    up, v_rel = np.empty(3), np.empty(3)
    h, speed, rn = _kinematics_into(r, v, rotation, site_radius, up, v_rel)
    return up, v_rel, h, speed, rn


def kinematics(r_m, v_mps, rotation_radps: float, site_radius_m: float):
    """Local up, planet-relative velocity [m/s], height above the site [m], relative
    speed [m/s] and distance from the planet's centre [m] of an inertial state (as
    :func:`gnc.guidance.local_frame`, ``PlanetModel.relative_velocity``, ``.altitude`` and
    the norms)."""
    return _kinematics(r_m, v_mps, float(rotation_radps), float(site_radius_m))


@njit(cache=True)
def _turn_direction(r, v_rel, speed, normal0, angle, pos_gain, vel_gain, a_t, tilt):
    d = np.empty(3)
    _turn_direction_into(r, v_rel, speed, normal0, angle, pos_gain, vel_gain, a_t, tilt, d)
    return d


@njit(cache=True)
def _turn_direction_into(r, v_rel, speed, normal0, angle, pos_gain, vel_gain, a_t, tilt, d):
    """:func:`_turn_direction` into the caller's ``d`` (see :func:`_kinematics_into`)."""
    s_ = max(speed, 1e-9)
    d0 = np.empty(3)
    for i in range(3):
        d0[i] = -v_rel[i] / s_
    c, s = math.cos(angle), math.sin(angle)
    n = (c * normal0[0] - s * normal0[1], s * normal0[0] + c * normal0[1], normal0[2])
    y_c = r[0] * n[0] + r[1] * n[1] + r[2] * n[2]
    v_c = v_rel[0] * n[0] + v_rel[1] * n[1] + v_rel[2] * n[2]
    a_lat = -(pos_gain * y_c + vel_gain * v_c)
    if a_t > 0.0:
        lim = a_t * tilt
        a_lat = max(-lim, min(lim, a_lat))
        share = a_lat / a_t
    else:  # no thrust: the clipped share's limit (see Guidance._cross_range)
        share = math.copysign(tilt, a_lat) if a_lat != 0.0 else 0.0
    k = share - (d0[0] * n[0] + d0[1] * n[1] + d0[2] * n[2])
    for i in range(3):
        d[i] = d0[i] + k * n[i]
    dn = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    for i in range(3):
        d[i] /= dn


def turn_direction(r_m, v_rel_mps, speed_mps: float, normal0, angle_rad: float,
                   pos_gain: float, vel_gain: float, accel_mps2: float, tan_tilt: float):
    """The gravity turn's thrust direction (as :meth:`gnc.guidance.Guidance.
    _turn_direction`): against the relative velocity, tilted across the plane (whose
    normal at t = 0 is ``normal0``, turned by ``angle_rad`` about the pole) by the
    cross-range law, at most ``tan_tilt`` of the thrust acceleration ``accel_mps2``."""
    return _turn_direction(r_m, v_rel_mps, float(speed_mps), normal0, float(angle_rad),
                           float(pos_gain), float(vel_gain), float(accel_mps2),
                           float(tan_tilt))
