"""The braking of a gravity turn short of thrust, planned as a second-order cone program.

When the engines left cannot fly the gravity turn to the gate at its gate speed even at
the turn's short ceiling (two engines lost in the turn leave 343-433 kN balanced of 800),
thrust against the velocity is not the best use of what is left: the turn spends it on the
horizontal speed as much as on the vertical, and meets the gate at 60-90 m/s. The plan here
asks the question a powered-descent engineer asks (Acikmese & Ploen 2007; Blackmore et
al. 2010): with the thrust bounded, which thrust history meets the gate altitude at the
gate velocity (``gate_speed_mps`` down, nothing across), or as near it as the thrust
allows?

Point mass in the vertical plane of the relative velocity, flat ground, constant gravity,
the thrust acceleration held over ``n`` equal intervals of a final time ``t_f``
(zero-order hold), bounded per interval by the thrust over the mass at the interval's
start with the mass falling at the full flow. Velocity and height are linear in the
accelerations: for a given ``t_f`` the plan is a small second-order cone program (solved
with Clarabel) that meets the gate plane at ``t_f``, stays above it before (``PLANE_MARGIN_M``
above until its last seconds), flies its last ``UPRIGHT_S`` upright (and comes upright
no faster than ``UPRIGHT_RATE_DEG_S`` before them) and minimises the
velocity error there, the propellant breaking ties. Over ``t_f`` (not convex) a geometric
grid and a golden-section search take the best; :func:`least_share_plan` finds the least
thrust with which a plan still meets the gate (the rest is the margin it is flown with).
Flown as model-predictive guidance (:class:`gnc.guidance.Guidance`): planned again at each
guidance update from the navigated state, the current interval's direction flown between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

N_INTERVALS = 20
# Propellant against the gate velocity's error: a tie-break among the plans that meet it
# (per m/s of thrust velocity change, per m/s of error). Tried instead and not kept: the
# distance flown across (the horizontal taken out early) plus a time cost, which the
# thin margins of two engines lost in the turn left no room for (3 / 10 of the pairs that
# land with this).
FUEL_WEIGHT = 0.01
# The last seconds of the plan are flown upright, within this tilt: the vertical descent
# begins upright (a plan free to the end took out the last 30 m/s across in its last two
# seconds at 45-60 deg of tilt, and the descent's turn upright put 5 m/s back).
UPRIGHT_S, UPRIGHT_TILT_DEG = 3.0, 5.0
# Before its last seconds the plan keeps this far above the gate plane [m] (or as far as a
# descent at the gate speed to it, or as high as it starts): the least-propellant plan
# took out the vertical speed first and flew the last 25 m/s across 1.5 m above the
# plane, and the vehicle, a little below the plan, met the gate altitude there and began
# the vertical descent at that speed (433 kN pairs lost at 36-38 s: 3 / 24 landed, 18 / 24
# with this margin and the least share of gnc.guidance; 25 m lost one pair lost at 30 s).
PLANE_MARGIN_M = 10.0
# Before its last seconds the plan comes upright no faster than this [deg/s]: its tilt
# bound grows from UPRIGHT_TILT_DEG at UPRIGHT_S before the end by this much per second
# further back. A plan free to come upright in one interval braked the last 60 m/s across
# at 75 deg of tilt, 10 m above the gate plane, and asked to be upright an interval later:
# the turn upright took seconds, braking all the while, and put 5-9 m/s back the other
# way (433 kN pairs lost at 38 s: 4 / 8 landed; 8 / 8 with this, the slew limit and the
# stall rule of gnc.guidance).
UPRIGHT_RATE_DEG_S = 15.0
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class BrakingPlan:
    """A planned braking to the gate velocity.

    Attributes
    ----------
    t_f_s : float
        Time from the plan's start to the gate velocity [s].
    gate_error_mps : float
        How far from the gate velocity the plan meets the gate altitude [m/s] (0: it
        meets it; more: the thrust left is short).
    accel_mps2 : (n, 2)
        Thrust acceleration per interval [m/s^2]: along the horizontal velocity, up.
    """

    t_f_s: float
    gate_error_mps: float
    accel_mps2: np.ndarray

    def _interval(self, elapsed_s: float) -> int:
        n = len(self.accel_mps2)
        k = int(elapsed_s / self.t_f_s * n) if self.t_f_s > 0.0 else 0
        return min(max(k, 0), n - 1)

    def accel_at(self, elapsed_s: float) -> np.ndarray:
        """The planned thrust acceleration ``elapsed_s`` seconds after the start."""
        return self.accel_mps2[self._interval(elapsed_s)]


def _radii(t_f: float, n: int, accel0: float, mdot_over_m: float) -> np.ndarray:
    """Largest thrust acceleration per interval [m/s^2]: the thrust over the mass at the
    interval's start (heavier, so never above what the engines give)."""
    t = np.arange(n) * (t_f / n)
    return accel0 / np.maximum(1.0 - mdot_over_m * t, 1e-3)


TILT_FREE_DEG = 85.0  # a bound this wide binds no braking: left out of the program


def tilt_bounds_deg(t_f: float, n: int = N_INTERVALS) -> np.ndarray:
    """The tilt from the vertical each of the ``n`` intervals of a plan of final time
    ``t_f`` [s] may fly [deg]: ``UPRIGHT_TILT_DEG`` in the intervals that end within the
    last ``UPRIGHT_S``, growing by ``UPRIGHT_RATE_DEG_S`` per second further back (no bound
    from ``TILT_FREE_DEG`` on)."""
    to_go = t_f - (np.arange(n) + 1) * (t_f / n)  # from each interval's end
    grow = UPRIGHT_RATE_DEG_S * np.maximum(to_go - UPRIGHT_S, 0.0)
    deg = np.where(to_go < UPRIGHT_S, UPRIGHT_TILT_DEG, UPRIGHT_TILT_DEG + grow)
    return np.minimum(deg, TILT_FREE_DEG)


def solve_fixed_time(t_f: float, height: float, v_across: float, v_up: float,
                     gate_speed: float, g: float, accel0: float, mdot_over_m: float,
                     n: int = N_INTERVALS, margin_m: float | None = None):
    """The braking of final time ``t_f`` [s] that meets the gate plane (height 0) at the
    gate velocity, or as near it as the thrust allows, never below the plane before (nor
    within ``margin_m``, default ``PLANE_MARGIN_M``, of it before a descent at the gate
    speed would reach it), within :func:`tilt_bounds_deg` (its last ``UPRIGHT_S``
    upright); among equals the one of least propellant.

    Returns ``(cost, (n, 2) accelerations, velocity error at the gate [m/s])``, or None
    when no history stays above the plane that long."""
    import clarabel

    dt = t_f / n
    margin = PLANE_MARGIN_M if margin_m is None else margin_m
    r = _radii(t_f, n, accel0, mdot_over_m)
    k = np.arange(n)
    # Variables: a (2n: across, up per interval), sigma (n: |a_k|), e, ev (2): the gate
    # velocity's error and its bound.
    na = 2 * n
    isg = na
    ie, iev = na + n, na + n + 1
    nx = na + n + 3
    q = np.zeros(nx)
    q[ie] = 1.0
    q[isg:isg + n] = FUEL_WEIGHT * dt
    rows, cols, vals, b, cones = [], [], [], [], []

    def row(entries, rhs):
        i = len(b)
        for c, v in entries:
            rows.append(i)
            cols.append(c)
            vals.append(v)
        b.append(rhs)

    # Zero cone: the velocity error's definition and the gate plane at t_f.
    row([(2 * j, dt) for j in k] + [(iev, -1.0)], -v_across)
    row([(2 * j + 1, dt) for j in k] + [(iev + 1, -1.0)], -v_up + g * t_f - gate_speed)
    w = dt * dt * (n - k - 0.5)
    row([(2 * j + 1, w[j]) for j in k], -height - v_up * t_f + 0.5 * g * t_f * t_f)
    cones.append(clarabel.ZeroConeT(3))
    # Nonnegative (s = b - A x >= 0): the height at each inner node above its floor (see
    # PLANE_MARGIN_M), the last seconds upright, sigma_k <= r_k.
    for m in range(1, n):
        t_m = m * dt
        floor = min(margin, gate_speed * (t_f - t_m), max(height, 0.0))
        row([(2 * j + 1, -dt * dt * (m - j - 0.5)) for j in range(m)],
            height + v_up * t_m - 0.5 * g * t_m * t_m - floor)
    tilts = tilt_bounds_deg(t_f, n)
    upright = [j for j in k if tilts[j] < TILT_FREE_DEG]
    for j in upright:  # |a_across| <= tan(tilt) a_up
        tilt = math.tan(math.radians(tilts[j]))
        row([(2 * j, 1.0), (2 * j + 1, -tilt)], 0.0)
        row([(2 * j, -1.0), (2 * j + 1, -tilt)], 0.0)
    for j in k:  # sigma_k <= r_k
        row([(isg + j, 1.0)], float(r[j]))
    cones.append(clarabel.NonnegativeConeT(2 * n - 1 + 2 * len(upright)))
    # Second-order cones: |ev| <= e and |a_k| <= sigma_k.
    row([(ie, -1.0)], 0.0)
    row([(iev, -1.0)], 0.0)
    row([(iev + 1, -1.0)], 0.0)
    cones.append(clarabel.SecondOrderConeT(3))
    for j in k:
        row([(isg + j, -1.0)], 0.0)
        row([(2 * j, -1.0)], 0.0)
        row([(2 * j + 1, -1.0)], 0.0)
        cones.append(clarabel.SecondOrderConeT(3))
    a = sp.csc_matrix((vals, (rows, cols)), shape=(len(b), nx))
    sol = solve_cone_program(q, a, np.array(b), cones)
    if sol is None:
        return None
    x = np.asarray(sol.x)
    return float(sol.obj_val), x[:na].reshape(n, 2), float(x[ie])


def solve_cone_program(q, a, b, cones):
    """Clarabel on ``min q x`` s.t. ``b - A x`` in ``cones`` (a linear objective, no
    quadratic term), quietly: its solution, or None unless it is solved (or almost)."""
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    nx = len(q)
    sol = clarabel.DefaultSolver(sp.csc_matrix((nx, nx)), q, a, b, cones, settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    return sol


def plan_braking(height: float, v_across: float, v_up: float, gate_speed: float, g: float,
                 accel0: float, mdot_over_m: float, t_guess_s: float | None = None,
                 n: int = N_INTERVALS, span_s: float = 60.0,
                 margin_m: float | None = None) -> BrakingPlan | None:
    """The braking to the gate velocity at the gate plane (see the module docstring).

    Parameters
    ----------
    height : float
        Height above the gate altitude [m].
    v_across, v_up : float
        Relative velocity along the plan's horizontal and up [m/s].
    gate_speed : float
        Descent speed to reach [m/s].
    g : float
        Gravity [m/s^2].
    accel0 : float
        Largest thrust acceleration now [m/s^2].
    mdot_over_m : float
        Full mass flow over the mass now [1/s].
    t_guess_s : float, optional
        The last plan's final time less the time since: the search looks near it.
    margin_m : float, optional
        Height kept above the gate plane before the last seconds [m] (default
        ``PLANE_MARGIN_M``).

    Returns
    -------
    BrakingPlan, or None when no final time keeps the vehicle above the gate plane.
    """
    cache: dict[float, tuple | None] = {}

    def cost(t):
        if t not in cache:
            cache[t] = solve_fixed_time(t, height, v_across, v_up, gate_speed, g, accel0,
                                        mdot_over_m, n, margin_m)
        got = cache[t]
        return math.inf if got is None else got[0]

    if t_guess_s is not None and t_guess_s > 1.0:
        lo, hi, iters = max(0.5, t_guess_s - 2.0), t_guess_s + 2.0, 6
    else:
        # Geometric: the times that work may be a narrow window a few seconds long (a
        # vehicle too fast to stop above the gate plane meets it between no thrust and
        # full thrust), or tens of seconds (one that can stop).
        grid = np.geomspace(0.3, span_s, 20)
        costs = [cost(float(t)) for t in grid]
        i = int(np.argmin(costs))
        if not math.isfinite(costs[i]):
            return None
        lo, hi, iters = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, len(grid) - 1)]), 10
    x1, x2 = hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)
    f1, f2 = cost(x1), cost(x2)
    for _ in range(iters):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - GOLDEN * (hi - lo)
            f1 = cost(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + GOLDEN * (hi - lo)
            f2 = cost(x2)
    best = min((t for t, v in cache.items() if v is not None), key=lambda t: cache[t][0],
               default=None)
    if best is None:
        return None
    _, acc, err = cache[best]
    return BrakingPlan(best, err, acc)


def least_share_plan(full: BrakingPlan, height: float, v_across: float, v_up: float,
                     gate_speed: float, g: float, accel0: float, mdot_over_m: float,
                     lo_share: float, steps: int, miss_mps: float) -> tuple[BrakingPlan, float]:
    """The plan on the least share of the thrust that still meets the gate velocity
    (within ``miss_mps``), and that share, by ``steps`` bisections of
    ``[lo_share, 1]``; ``full``, the plan on all of it (``accel0``), meets it.

    The least-propellant plan on all the thrust flies all of it; on the least share that
    meets, what is left is the margin for what the engines fall short of. The share
    returned meets; ``(1 - lo_share) / 2**steps`` less may not."""
    lo, hi, best = lo_share, 1.0, full
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        got = plan_braking(height, v_across, v_up, gate_speed, g, accel0 * mid, mdot_over_m)
        if got is not None and got.gate_error_mps <= miss_mps:
            hi, best = mid, got
        else:
            lo = mid
    return best, hi
