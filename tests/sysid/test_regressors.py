"""Force and moment reconstruction (Eqs. 15-17) from a simulated rigid body."""

import numpy as np

from sim.dynamics import N_STATE, BodyParams, rk4_step
from sysid.regressors import ImuAligner, force_moment, stencil_matched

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


def _aligned_accelerations(held, dt=DT):
    """The aligner's angular accelerations from the exact interval-mean rates of an
    angular acceleration ``held`` (N, 3) held over each interval."""
    start = np.concatenate([np.zeros((1, 3)), np.cumsum(held * dt, axis=0)[:-1]])
    mean_rate = start + 0.5 * dt * held  # the interval's mean of a linear rate
    al = ImuAligner(dt)
    out = [al.push(np.zeros(3), w * dt, np.zeros(8)) for w in mean_rate]
    return np.array([s.omega_dot_radps2 for s in out if s is not None])


def test_the_stencil_of_held_accelerations_is_the_matched_kernel():
    """With the angular acceleration held over each interval (as the engines' thrust is),
    the five-point stencil of the mean rates returns STENCIL_ON_HELD over the held values,
    exactly; the held values themselves it misses by several per cent at 12 Hz."""
    rng = np.random.default_rng(3)
    held = rng.normal(size=(200, 3))
    got = _aligned_accelerations(held)  # samples of intervals 2 .. 197
    want = stencil_matched(held[:, None, :], 2, len(got), rows=(0,))[:, 0, :]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # A 12 Hz tone: the gain (7 + 6 cos x - cos 2x) / 12 at x = 2 pi 12 Hz dt.
    t = np.arange(400) * DT
    tone = np.sin(2 * np.pi * 12.0 * t)[:, None] * np.ones(3)
    got = _aligned_accelerations(tone)[50:-50]
    x = 2 * np.pi * 12.0 * DT
    gain = (7 + 6 * np.cos(x) - np.cos(2 * x)) / 12
    np.testing.assert_allclose(got, gain * tone[52:-52], atol=1e-9)
    assert 0.93 < gain < 0.95  # not the held tone itself: the paper's regressors miss it


def test_matched_rows_leave_the_other_outputs_alone_and_repeat_the_ends():
    xs = np.arange(10.0)[:, None, None] * np.ones((1, 3, 2))
    out = stencil_matched(xs, 0, 10, rows=(1, 2))
    np.testing.assert_array_equal(out[:, 0], xs[:, 0])  # the force row as it was
    # A ramp through a symmetric kernel with unit sum is the ramp, away from the ends;
    # at the ends the missing neighbours repeat the first and last values.
    np.testing.assert_allclose(out[2:-2, 1:], xs[2:-2, 1:])
    np.testing.assert_allclose(out[0, 1], (-0.5 * 0 + 3 * 0 + 7 * 0 + 3 * 1 - 0.5 * 2) / 12)
    np.testing.assert_array_equal(stencil_matched(xs, 3, 4, rows=()), xs[3:7])


def test_the_compiled_aligner_is_the_plain_one_to_the_bit():
    """The same increments and throttles through both aligners: the same None for the
    first four, then the same specific force, rate, stencil and throttle, bit for bit."""
    rng = np.random.default_rng(17)
    plain, fast = ImuAligner(0.01), ImuAligner(0.01, compiled=True)
    for k in range(500):
        dv = rng.normal(size=3) * 10.0 ** rng.uniform(-4, 0)
        dth = rng.normal(size=3) * 10.0 ** rng.uniform(-6, -2)
        thr = rng.uniform(0.2, 1.0, 8)
        a, b = plain.push(dv, dth, thr), fast.push(list(dv), tuple(dth), thr)
        assert (a is None) == (b is None) == (k < 4)
        if a is not None:
            for x, y in zip(a, b, strict=True):
                assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), k
