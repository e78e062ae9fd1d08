"""How much of the thrust a failure leaves a landing needs, for a point mass that turns at once.

From a state (height, speed across and down, mass) the question is the least share ``s`` of
the thrust ``T`` the engines still give balanced (zero pitch and yaw moment,
:func:`gnc.feasibility.balanced_range`) with which *any* thrust history lands: reaches the
ground inside the touchdown envelope (down at ``v_min..v_max``, across at most
``v_across_max``) without passing below it. The vehicle is relaxed to a point mass in the
vertical plane of its velocity that points its thrust anywhere at once, over flat ground in
constant gravity; its mass falls no faster than at the full flow of ``T`` (so the thrust
acceleration never exceeds ``s T / (m0 - mdot t)``, taken at each interval's end) and its
velocity change is bounded by the rocket equation's ``ve ln(m0 / m_dry)``. Every landing
of the vehicle is one of this point mass's, so ``s > 1`` says that no landing exists, and
``s`` below 1 says how little margin a landing has for turning, steering and seeing the
failure (the vehicle needs more; how much more is measured, see the README).

For a final time ``t_f`` the thrust acceleration is held over ``n`` equal intervals and the
least share is a second-order cone program (the heights and velocities are linear in the
accelerations, the share bounds each interval's norm; solved with Clarabel). Over ``t_f``
(not convex) a geometric grid and a bounded Brent search between its least's neighbours
take the least. The intervals restrict
the histories a little, so the share is a bound only to within what they cost (under 1 %
against the closed form of an upright braking, tests/sim); a transient
unbalanced excess of thrust (a moment the vehicle must take out again) is what the
``NO_LANDING_MARGIN`` of :func:`sim.run.infeasible_reason` covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize_scalar

from gnc.braking_plan import solve_cone_program

# The intervals are at most this long [s]: heights are kept above the ground at their
# ends, and between them a history can dip by up to a |a| dt^2 / 8 (0.3 m at 10 m/s^2);
# 3.75 s intervals let a braking from 60 m/s pass 200 m below the ground between two.
MAX_INTERVAL_S = 0.5
MIN_INTERVALS, MAX_INTERVALS = 20, 240


@dataclass(frozen=True)
class LandingBound:
    """The least thrust share of a point-mass landing.

    Attributes
    ----------
    share : float
        Least share of the thrust given (``inf``: none lands, the propellant too short).
    t_f_s : float
        Its time to the ground [s].
    accel_mps2 : (n, 2) array
        Its thrust acceleration per interval [m/s^2]: along the initial horizontal
        velocity, up (at that share; ``None`` when none lands).
    """

    share: float
    t_f_s: float
    accel_mps2: np.ndarray | None


def intervals(t_f: float) -> int:
    """Intervals of a history of final time ``t_f`` [s]: none longer than
    ``MAX_INTERVAL_S`` (up to ``MAX_INTERVALS``)."""
    return int(min(max(math.ceil(t_f / MAX_INTERVAL_S), MIN_INTERVALS), MAX_INTERVALS))


def _radii(t_f: float, n: int, accel0: float, mdot_over_m: float, dry_fraction: float):
    """Largest thrust acceleration per interval at the full thrust [m/s^2]: the thrust
    over the least mass the interval can end at (the full flow from the start)."""
    t_end = (np.arange(n) + 1) * (t_f / n)
    return accel0 / np.maximum(1.0 - mdot_over_m * t_end, dry_fraction)


def share_at(t_f: float, height_m: float, v_across_mps: float, v_down_mps: float,
             accel0_mps2: float, mdot_over_m: float, g_mps2: float, v_min_mps: float,
             v_max_mps: float, v_across_max_mps: float, dv_budget_mps: float = math.inf,
             dry_fraction: float = 0.0, n: int | None = None):
    """The least share of a landing at ``t_f`` [s] (see the module docstring) over
    ``n`` intervals (default: :func:`intervals`).

    Returns ``(share, (n, 2) accelerations at it)``, or None when no share lands at
    ``t_f`` (the velocity budget ``dv_budget_mps`` too short)."""
    import clarabel

    n = intervals(t_f) if n is None else n
    dt = t_f / n
    r = _radii(t_f, n, accel0_mps2, mdot_over_m, dry_fraction)
    k = np.arange(n)
    # Variables: a (2n: across, up per interval), sigma (n: |a_k|), s (the share), and the
    # height and vertical velocity at the end of each interval (n each): sparse dynamics.
    ia, isg, ish = 0, 2 * n, 3 * n
    ih, iv = 3 * n + 1, 4 * n + 1
    nx = 5 * n + 1
    q = np.zeros(nx)
    q[ish] = 1.0
    blocks = []  # (rows, cols, vals, rhs) per constraint group, stacked in cone order

    def group(rows, cols, vals, rhs):
        blocks.append((np.asarray(rows), np.asarray(cols), np.asarray(vals, float),
                       np.asarray(rhs, float)))

    # Zero cone: the dynamics, v_{m+1} = v_m + (a_m - g) dt and h_{m+1} = h_m + v_m dt +
    # (a_m - g) dt^2 / 2 (from the given h_0, v_0), and the ground at t_f.
    v0 = -v_down_mps
    prev_v = np.r_[np.nan, iv + k[:-1]]
    prev_h = np.r_[np.nan, ih + k[:-1]]
    # A x = b as rows: v_m - v_{m-1} - a_{m-1} dt = -g dt (m = 0: v_{-1} = v0).
    rv, cv, xv = [], [], []
    for m in range(n):
        rv += [m, m]
        cv += [iv + m, ia + 2 * m + 1]
        xv += [1.0, -dt]
        if m:
            rv.append(m)
            cv.append(int(prev_v[m]))
            xv.append(-1.0)
    bv = np.full(n, -g_mps2 * dt)
    bv[0] += v0
    group(rv, cv, xv, bv)
    rh, ch, xh = [], [], []
    for m in range(n):
        rh += [m, m]
        ch += [ih + m, ia + 2 * m + 1]
        xh += [1.0, -0.5 * dt * dt]
        if m:
            rh += [m, m]
            ch += [int(prev_h[m]), int(prev_v[m])]
            xh += [-1.0, -dt]
    bh = np.full(n, -0.5 * g_mps2 * dt * dt)
    bh[0] += height_m + v0 * dt
    group(rh, ch, xh, bh)
    group([0], [ih + n - 1], [1.0], [0.0])
    n_zero = 2 * n + 1
    # Nonnegative cone (b - A x >= 0): above the ground at every inner node, the final
    # velocity inside the envelope, sigma_k <= s r_k, the velocity budget.
    group(np.arange(n - 1), ih + k[:-1], -np.ones(n - 1), np.zeros(n - 1))
    group(np.zeros(n, int), ia + 2 * k, np.full(n, dt), [v_across_max_mps - v_across_mps])
    group(np.zeros(n, int), ia + 2 * k, np.full(n, -dt), [v_across_max_mps + v_across_mps])
    group([0], [iv + n - 1], [1.0], [-v_min_mps])  # v_n <= -v_min
    group([0], [iv + n - 1], [-1.0], [v_max_mps])  # v_n >= -v_max
    group(np.r_[k, k], np.r_[isg + k, np.full(n, ish)], np.r_[np.ones(n), -r], np.zeros(n))
    n_nonneg = (n - 1) + 4 + n
    if math.isfinite(dv_budget_mps):
        group(np.zeros(n, int), isg + k, np.full(n, dt), [dv_budget_mps])
        n_nonneg += 1
    # Second-order cones: |a_k| <= sigma_k, rows (sigma_k, a_across, a_up) per interval.
    group(np.arange(3 * n), np.ravel(np.c_[isg + k, ia + 2 * k, ia + 2 * k + 1]),
          -np.ones(3 * n), np.zeros(3 * n))
    rows, cols, vals, b, base = [], [], [], [], 0
    for rr, cc, vv, bb in blocks:
        rows.append(rr + base)
        cols.append(cc)
        vals.append(vv)
        b.append(bb)
        base += len(bb)
    a = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(base, nx))
    cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nonneg)] + \
        [clarabel.SecondOrderConeT(3)] * n
    sol = solve_cone_program(q, a, np.concatenate(b), cones)
    if sol is None:
        return None
    x = np.asarray(sol.x)
    return float(x[ish]), x[:2 * n].reshape(n, 2)


def least_share(height_m: float, v_across_mps: float, v_down_mps: float,
                accel0_mps2: float, mdot_over_m: float, g_mps2: float, v_min_mps: float,
                v_max_mps: float, v_across_max_mps: float, dv_budget_mps: float = math.inf,
                dry_fraction: float = 0.0, n: int | None = None,
                span_s: float = 120.0) -> LandingBound:
    """The least share of the thrust with which a point mass lands from this state, over
    the final time (see the module docstring).

    Parameters
    ----------
    height_m : float
        Height above the ground [m] (> 0).
    v_across_mps, v_down_mps : float
        Speed across and down [m/s].
    accel0_mps2 : float
        The full thrust over the mass now [m/s^2] (> 0).
    mdot_over_m : float
        The full thrust's mass flow over the mass now [1/s].
    g_mps2 : float
        Gravity [m/s^2].
    v_min_mps, v_max_mps, v_across_max_mps : float
        The touchdown envelope: speed down between the two, across at most the third.
    dv_budget_mps : float
        Largest velocity change the propellant gives [m/s] (the rocket equation).
    dry_fraction : float
        Dry mass over the mass now: the mass never falls below it.
    span_s : float
        Longest final time searched [s].
    """
    if not (height_m > 0.0 and accel0_mps2 > 0.0):
        raise ValueError(f"height_m = {height_m}, accel0_mps2 = {accel0_mps2}: both must "
                         "be > 0")
    cache: dict[float, tuple | None] = {}

    def share(t):
        if t not in cache:
            cache[t] = share_at(t, height_m, v_across_mps, v_down_mps, accel0_mps2,
                                mdot_over_m, g_mps2, v_min_mps, v_max_mps,
                                v_across_max_mps, dv_budget_mps, dry_fraction, n)
        got = cache[t]
        return math.inf if got is None else got[0]

    # The final times that land may be a narrow window (a vehicle that cannot stop above
    # the ground lands only between no thrust and all of it) or tens of seconds wide.
    grid = np.geomspace(0.2, span_s, 40)
    shares = [share(float(t)) for t in grid]
    i = int(np.argmin(shares))
    if math.isfinite(shares[i]):
        # Refined between the grid's neighbours of its least (scipy's bounded Brent).
        minimize_scalar(lambda t: share(float(t)), method="bounded",
                        bounds=(float(grid[max(i - 1, 0)]),
                                float(grid[min(i + 1, len(grid) - 1)])),
                        options={"xatol": 1e-3})
    best = min((t for t, v in cache.items() if v is not None), key=lambda t: cache[t][0],
               default=None)
    if best is None:
        return LandingBound(math.inf, math.nan, None)
    s, acc = cache[best]
    return LandingBound(s, best, acc)
