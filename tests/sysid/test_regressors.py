"""Force and moment reconstruction (Eqs. 15-17) from a simulated rigid body."""

import numpy as np

from sim.dynamics import N_STATE, BodyParams, rk4_step
from sysid.regressors import ImuAligner, force_moment

DT = 0.01
M0 = 46400.0
INERTIA = np.array([2.9e5, 3.6e5, 3.6e5])
RHO = (0.5, 0.2, -0.1)


def fly(n=300):
    p = BodyParams(4.282837e13, 3396190.0, 1.96e-3, tuple(INERTIA / M0), RHO, 0.0)
    s = np.zeros(N_STATE)
    s[0:3], s[3:6], s[6:10], s[13] = (3.39e6, 0, 0), (0, 300, 0), (0, 0, 0, 1), M0
    forces, moments, incs = [], [], []
    for k in range(n):
        t = k * DT
        f = np.array([4.8e5 + 2e4 * np.sin(5 * t), 0.0, 0.0])
        m = np.array([0.0, 4e4 * np.sin(3 * t) + 1e4, -3e4 * np.cos(7 * t)])
        s = rk4_step(s, DT, f, m, 0.0, p)
        forces.append(f)
        moments.append(m)
        incs.append((s[14:17].copy(), s[17:20].copy()))
    return np.array(forces), np.array(moments), incs


def test_reconstruction_recovers_applied_force_and_moment_off_the_cog():
    forces, moments, incs = fly()
    al = ImuAligner(DT)
    errs_f, errs_m, paper_m = [], [], []
    for k, (dv, dth) in enumerate(incs):
        s = al.push(dv, dth, np.zeros(8))
        if s is None:
            continue
        f, m = force_moment(s.accel_mps2, s.omega_radps, s.omega_dot_radps2, M0, INERTIA, RHO)
        j = k - 2  # the aligned sample is two intervals back
        errs_f.append(abs(f[0] - forces[j, 0]) / 1e5)
        errs_m.append(np.abs(m[1:] - moments[j, 1:]).max() / 1e5)
        # The paper's Eq. 16 form adds m (r_IMU2CoM x a_sensed): r_IMU2CoM = -rho.
        extra = np.cross(-np.asarray(RHO), M0 * s.accel_mps2)
        paper_m.append(abs(m[1] + extra[1] - moments[j, 1]) / 1e5)
    assert max(errs_f) < 1e-4  # in units of T_max: far below any IMU noise
    assert max(errs_m) < 1e-3
    assert min(paper_m) > 0.3  # the moment about the IMU is not the moment about the CoM
