"""What a stuck engine that cannot shut down leaves the vehicle: the balanced thrust range.

An engine stuck at full thrust keeps pushing and turning the vehicle. The others must cancel
its pitch and yaw moment, and every lit engine runs at least at its minimum throttle, so
there is a smallest total thrust with zero moment. If that exceeds the weight, the vehicle
cannot hover or descend at constant speed: it can only decelerate, and the only landing is
a terminal burn timed so that the speed reaches the touchdown speed at the ground. For each
subset of the other engines lit, the smallest and largest balanced thrust is a linear
program (scipy HiGHS); the subset with the smallest is reported.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from gnc.vehicle import EngineGeometry


@dataclass(frozen=True)
class BalancedThrust:
    """Balanced (zero pitch and yaw moment) thrust with engine ``stuck`` at full thrust.

    Attributes
    ----------
    stuck : int
        The stuck engine (1-based).
    min_thrust_n, max_thrust_n : float
        Smallest and largest total thrust along body +x with zero moment [N] (NaN: none).
    min_lit, max_lit : tuple of int
        The other engines lit (1-based) for each.
    """

    stuck: int
    min_thrust_n: float
    max_thrust_n: float
    min_lit: tuple
    max_lit: tuple

    def hover_mass_limit_kg(self, gravity_mps2: float) -> float:
        """Mass [kg] above which the vehicle can hover (below it, it can only decelerate)."""
        return self.min_thrust_n / gravity_mps2


def balanced_range(q: np.ndarray, lit, lower, upper, moment_nm=None,
                   lowest: bool = True) -> tuple[float, float]:
    """Smallest and largest total thrust [N] of the engines ``lit`` (0-based indices)
    with zero pitch and yaw moment (or ``moment_nm``), each throttle in ``[lower, upper]``.

    Parameters
    ----------
    q : (3, n)
        Thrust [N] and pitch/yaw moment [N m] per unit throttle of each engine.
    lit : sequence of int
    lower, upper : (n,)
        Throttle bounds (a stuck engine: both at its throttle).
    moment_nm : (2,), optional
        Pitch and yaw moment [N m] the engines give instead of zero.
    lowest : bool
        Solve for the smallest thrust too (False: NaN in its place, one LP fewer).

    Returns
    -------
    (lo, hi) : NaN where no throttles balance.
    """
    idx = list(lit)
    if not idx:
        return float("nan"), float("nan")
    q_lit = np.asarray(q, float)[:, idx]
    lo_lit, hi_lit = np.asarray(lower, float)[idx], np.asarray(upper, float)[idx]
    # Solved once per problem: a flight asks again for the same model (every flight of a
    # study starts on the nominal one), and each LP costs milliseconds.
    # A given moment (the attitude loop's, which moves each time) is not kept.
    b_eq = np.zeros(2) if moment_nm is None else np.asarray(moment_nm, float)
    key = None if moment_nm is not None else (q_lit.tobytes(), lo_lit.tobytes(),
                                              hi_lit.tobytes())
    known = _BALANCED.get(key) if key is not None else None
    if known is not None:
        return known
    # linprog minimises: +1 gives the least thrust, -1 the most.
    out = [float("nan"), float("nan")]
    for k, sign in ((0, 1.0), (1, -1.0)) if lowest else ((1, -1.0),):
        res = linprog(sign * q_lit[0], A_eq=q_lit[1:], b_eq=b_eq,
                      bounds=list(zip(lo_lit.tolist(), hi_lit.tolist(), strict=True)),
                      method="highs")
        out[k] = float(q_lit[0] @ res.x) if res.status == 0 else float("nan")
    known = (out[0], out[1])
    if key is not None and lowest:
        if len(_BALANCED) >= _BALANCED_MAX:
            _BALANCED.clear()
        _BALANCED[key] = known
    return known


_BALANCED: dict[tuple, tuple[float, float]] = {}  # balanced_range's answers by problem
_BALANCED_MAX = 4096


# Eight unit axes 45 deg apart in the body's pitch-yaw plane (rows: y, z components).
AXES_ACROSS = np.array([(math.cos(a), math.sin(a))
                        for a in np.radians(np.arange(0.0, 360.0, 45.0))])


def least_turn_moment(q, lit, lower, upper) -> float:
    """The moment [N m] the engines ``lit`` give about their weakest axis across the thrust:
    the least, over eight axes 45 deg apart in the body's y-z plane (:data:`AXES_ACROSS`),
    of the largest moment their throttles (``lower``..``upper``, (n,)) make about it
    (each engine at whichever end turns that way); 0 with none lit or none that turns.

    Parameters
    ----------
    q : (3, n) effectiveness, rows [Fx, My, Mz] per unit throttle [N, N m]
    lit : (n,) bool
    lower, upper : (n,) throttle range of each engine (a stuck one: both at full)
    """
    lit = np.asarray(lit, bool)
    if not lit.any():
        return 0.0
    m = AXES_ACROSS @ np.asarray(q, float)[1:3, lit]  # (8, lit) about each axis, throttle 1
    most = np.maximum(m * np.asarray(upper, float)[lit], m * np.asarray(lower, float)[lit])
    return max(float(most.sum(axis=1).min()), 0.0)


def subset_thrust_range(geom: EngineGeometry, stuck: int, lit) -> tuple[float, float]:
    """Smallest and largest balanced thrust [N] with engine ``stuck`` (1-based) at full and
    the engines ``lit`` (0-based indices, without it) in their range; NaN if none."""
    i = stuck - 1
    lower = np.array(geom.throttle_min, float)
    lower[i] = geom.throttle_max[i]  # stuck: pinned at full
    return balanced_range(geom.arms * geom.max_thrust_n, [i, *lit], lower, geom.throttle_max)


def _balancing_sets(geom: EngineGeometry, stuck: int, controllable: bool,
                    min_range_ratio: float, out=()):
    """``(lit, lo, hi)`` for every subset ``lit`` (0-based) of the other engines (none of
    ``out``, 0-based: engines already lost or shut), with its balanced thrust range
    (:func:`subset_thrust_range`); ``controllable`` keeps only the sets that can turn the
    vehicle about both axes (moment columns of rank 2) and whose balanced thrust can rise
    to ``min_range_ratio`` times its minimum."""
    q = geom.arms * geom.max_thrust_n
    tol = 1e-6 * np.abs(q[1:]).max()
    others = [k for k in range(geom.n) if k != stuck - 1 and k not in set(out)]
    for r in range(1, len(others) + 1):
        for lit in itertools.combinations(others, r):
            if controllable and np.linalg.matrix_rank(q[1:, list(lit)], tol=tol) < 2:
                continue
            lo, hi = subset_thrust_range(geom, stuck, lit)
            if controllable and not hi >= min_range_ratio * lo:
                continue
            yield lit, lo, hi


def balanced_thrust(geom: EngineGeometry, stuck: int, controllable: bool = False,
                    min_range_ratio: float = 1.0) -> BalancedThrust:
    """The balanced thrust range of :class:`BalancedThrust` for engine ``stuck`` (1-based).

    ``controllable``: only sets whose lit engines (the stuck one aside) can turn the vehicle
    about both pitch and yaw (their moment columns have rank 2) and whose balanced thrust
    can rise to at least ``min_range_ratio`` times its minimum: the set to fly a descent
    with, not just to balance the stuck engine.
    """
    best_min = (np.inf, ())
    best_max = (-np.inf, ())
    for lit, lo, hi in _balancing_sets(geom, stuck, controllable, min_range_ratio):
        if np.isfinite(lo) and lo < best_min[0]:
            best_min = (lo, tuple(k + 1 for k in lit))
        if np.isfinite(hi) and hi > best_max[0]:
            best_max = (hi, tuple(k + 1 for k in lit))
    nan = float("nan")
    return BalancedThrust(stuck, best_min[0] if np.isfinite(best_min[0]) else nan,
                          best_max[0] if np.isfinite(best_max[0]) else nan,
                          best_min[1], best_max[1])


def terminal_leg_set(geom: EngineGeometry, stuck: int, min_range_ratio: float = 1.5,
                     slack: float = 1.1, out=()) -> tuple[tuple[int, ...], float]:
    """The engines (1-based, the stuck one aside, none of ``out``, 0-based: engines lost
    before) a terminal burn's last leg flies on, and their least balanced thrust [N].

    Among the controllable sets (:func:`balanced_thrust`), those whose least balanced
    thrust is within ``slack`` of the smallest; of them the one with the most engines (then
    the least thrust). Why not simply the smallest: it balances the stuck engine with the
    opposite one at full throttle, so along that axis it can turn the vehicle one way only
    and cannot right a tilt the other way; the opposite engine's neighbours share that
    load for a little more thrust and give back both signs.
    """
    cands = [(lo, lit) for lit, lo, _ in _balancing_sets(geom, stuck, True, min_range_ratio,
                                                         out) if np.isfinite(lo)]
    if not cands:
        return (), float("nan")
    least = min(lo for lo, _ in cands)
    lo, lit = min(((lo, lit) for lo, lit in cands if lo <= slack * least),
                  key=lambda c: (-len(c[1]), c[0]))
    return tuple(k + 1 for k in lit), float(lo)


STEER_MARGIN = 0.05  # of the largest single-engine moment: the authority kept both ways


def steering_margin_nm(geom: EngineGeometry) -> float:
    """The pitch and yaw moment [N m] a set must still add both ways to count as steering:
    ``STEER_MARGIN`` of the largest moment one engine gives at full throttle."""
    return STEER_MARGIN * float(np.abs((geom.arms * geom.max_thrust_n)[1:]).max())


def steering_range(geom: EngineGeometry, stuck: int, lit, moment_margin_nm: float
                   ) -> tuple[float, float]:
    """Least and largest total thrust [N] at which the engines ``lit`` (0-based, without
    the stuck one) hold engine ``stuck`` (1-based) at full and can still add
    ``moment_margin_nm`` of either sign about pitch and about yaw; NaN if none.

    Zero moment alone is not steering: the least balanced thrust often holds an engine at
    full against the stuck one, and from there the vehicle turns one way only. The
    attainable (thrust, moment) set is convex, so a thrust at which the four corner moments
    are attainable has the whole diamond between them, zero among them: the range is the
    intersection of the four corners' thrust ranges (eight linear programs).
    """
    i = stuck - 1
    lower = np.array(geom.throttle_min, float)
    lower[i] = geom.throttle_max[i]
    return steering_thrust_range(geom.arms * geom.max_thrust_n, [i, *lit], lower, geom.throttle_max,
                         moment_margin_nm)


def steering_thrust_range(q, idx, lower, upper, moment_margin_nm: float,
                          lowest: bool = True) -> tuple[float, float]:
    """Least and largest total thrust [N] at which the engines ``idx`` (0-based) of ``q``
    (3, n), throttles in ``[lower, upper]``, can add ``moment_margin_nm`` of either sign
    about pitch and yaw (:func:`steering_range`'s intersection of the four corner
    moments' thrust ranges, zero moment among them); NaN if none. ``lowest=False``: the
    largest only (four linear programs, not eight; NaN for the least)."""
    bounds = [(lower[k], upper[k]) for k in idx]
    lo, hi = -np.inf, np.inf
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            m = np.zeros(2)
            m[axis] = sign * moment_margin_nm
            for cost_sign in (1.0, -1.0) if lowest else (-1.0,):
                res = linprog(cost_sign * q[0, idx], A_eq=q[1:, idx], b_eq=m, bounds=bounds,
                              method="highs")
                if res.status != 0:
                    return float("nan"), float("nan")
                t = float(q[0, idx] @ res.x)
                lo, hi = (max(lo, t), hi) if cost_sign > 0 else (lo, min(hi, t))
    if not lowest:
        return float("nan"), hi
    return (lo, hi) if lo <= hi else (float("nan"), float("nan"))


def steering_sets(geom: EngineGeometry, stuck: int, moment_margin_nm: float | None = None,
                  out=()) -> list[tuple[tuple[int, ...], float, float]]:
    """The sets that can fly engine ``stuck`` (1-based) held at full, as ``(lit, lo, hi)``
    (1-based engines besides it and besides ``out``, 0-based engines lost before;
    :func:`steering_range` in N): the Pareto front, by least thrust, each set reaching
    higher than every set below it. A terminal leg picks from it the set whose range best
    holds the thrust it needs (:func:`leg_set_for`)."""
    margin = steering_margin_nm(geom) if moment_margin_nm is None else moment_margin_nm
    out = tuple(sorted(set(out)))
    key = (stuck, margin, out, geom.arms.tobytes(), np.asarray(geom.max_thrust_n).tobytes(),
           np.asarray(geom.throttle_min).tobytes(), np.asarray(geom.throttle_max).tobytes())
    if key not in _FRONTS:  # some 600 linear programs: once per vehicle and engine
        _FRONTS[key] = _steering_front(geom, stuck, margin, out)
    return list(_FRONTS[key])


_FRONTS: dict = {}


def steerable_set(geom: EngineGeometry, out, efficiency=None) -> tuple[int, ...] | None:
    """A set of the engines not in ``out`` (0-based) that balances and can still add the
    steering margin (:func:`steering_margin_nm`) both ways about both axes at some thrust,
    as 0-based indices (the largest such set first); None if there is none, and then no
    flight is controlled: on the six-engine layout two adjacent engines lost leave four on
    one side of the centre, and the one pair of them that balances lies on a line through
    it, with no moment about that line. ``efficiency`` (n,): the engines' thrust shares
    (a partial failure), 1 by default."""
    eff = np.ones(geom.n) if efficiency is None else np.asarray(efficiency, float)
    margin = steering_margin_nm(geom)
    rest = [k for k in range(geom.n) if k not in set(out)]
    key = (tuple(rest), eff.tobytes(), margin, geom.arms.tobytes(),
           np.asarray(geom.max_thrust_n).tobytes(), np.asarray(geom.throttle_min).tobytes(),
           np.asarray(geom.throttle_max).tobytes())
    if key not in _STEERABLE:
        q = geom.arms * geom.max_thrust_n * eff
        found = None
        for r in range(len(rest), 1, -1):  # all of them first: nearly always the answer
            for lit in itertools.combinations(rest, r):
                lo, _ = steering_thrust_range(q, list(lit), geom.throttle_min, geom.throttle_max,
                                      margin)
                if np.isfinite(lo):
                    found = lit
                    break
            if found is not None:
                break
        _STEERABLE[key] = found
    return _STEERABLE[key]


_STEERABLE: dict = {}


def most_thrust_set(q, healthy, lower, upper, margin_nm: float, gain: float,
                    max_off: int = 2) -> tuple[int, ...]:
    """The engines of ``healthy`` (0-based) to fly with for the most steering thrust:
    the set, ``healthy`` itself or it less up to ``max_off`` engines, whose largest
    thrust that can still add ``margin_nm`` both ways about both axes
    (:func:`steering_thrust_range`, engines of ``q`` (3, n) in ``[lower, upper]``) is
    highest, if that is at least ``1 + gain`` times the whole set's; else ``healthy``.

    A lit engine runs at least at its least throttle, and one across from a gap in the
    ring, with no partner opposite, must be balanced by throttling the others down: two
    engines lost side by side on the eight-engine ring leave six whose steering thrust
    is 335 kN, while the four of them opposite in pairs (the two across the gap shut)
    reach 391 kN. Elsewhere a set less one engine gains at most
    7 % (one engine lost: 1.4 % on eight, 5.4 % on six). The answer is kept per problem.
    """
    healthy = tuple(int(k) for k in healthy)
    q = np.asarray(q, float)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    key = (healthy, q.tobytes(), lower.tobytes(), upper.tobytes(), float(margin_nm),
           float(gain), int(max_off))
    if key not in _MOST_THRUST:
        if len(_MOST_THRUST) >= _BALANCED_MAX:
            _MOST_THRUST.clear()
        _MOST_THRUST[key] = _most_thrust_search(q, healthy, lower, upper, margin_nm, gain,
                                                max_off)
    return _MOST_THRUST[key]


_MOST_THRUST: dict = {}


def _most_thrust_search(q, healthy, lower, upper, margin_nm, gain, max_off):
    """:func:`most_thrust_set`'s answer, worked out. The candidates are ranked by their
    largest steering thrust alone (four linear programs each, not eight); the one chosen
    is then checked to steer at all (its whole range: at some thrust all four corner
    moments at once)."""
    def top(idx):
        return steering_thrust_range(q, list(idx), lower, upper, margin_nm, lowest=False)[1]

    whole = top(healthy)
    # No set less an engine steers more than its engines' full thrust: where that cannot
    # reach the gain the search is not needed (one engine lost on eight: 600 kN at most
    # against 1.1 x 586). It would cost some 100 linear programs, and an IMU study's
    # estimates round to a new problem one flight in five. (Tested on the largest thrust
    # alone, a whole set whose corners cannot all be met at one thrust is kept here, as
    # every flight before the search kept it.)
    full = q[0, list(healthy)] * upper[list(healthy)]
    if np.isfinite(whole) and float(full.sum() - full.min()) < (1.0 + gain) * whole:
        return healthy
    ranked = []
    for r in range(1, min(max_off, len(healthy) - 3) + 1):
        for off in itertools.combinations(healthy, r):
            sub = tuple(k for k in healthy if k not in off)
            hi = top(sub)
            if np.isfinite(hi):
                ranked.append((-hi, sub))
    _, whole_hi = steering_thrust_range(q, list(healthy), lower, upper, margin_nm)
    for neg_hi, sub in sorted(ranked):
        if np.isfinite(whole_hi) and -neg_hi < (1.0 + gain) * whole_hi:
            break
        if np.isfinite(steering_thrust_range(q, list(sub), lower, upper, margin_nm)[1]):
            return sub
    return healthy


def _steering_front(geom: EngineGeometry, stuck: int, margin: float, out=()):
    rows = []
    for lit, lo, hi in _balancing_sets(geom, stuck, True, 1.0, out):
        if not (np.isfinite(lo) and hi > lo):
            continue
        s_lo, s_hi = steering_range(geom, stuck, lit, margin)
        if np.isfinite(s_lo):
            rows.append((s_lo, -s_hi, -len(lit), lit))
    front, top = [], -np.inf
    for s_lo, neg_hi, _, lit in sorted(rows):
        if -neg_hi > top:
            front.append((tuple(k + 1 for k in lit), s_lo, -neg_hi))
            top = -neg_hi
    return front


def leg_set_for(front, thrust_n: float) -> tuple[tuple[int, ...], float, float]:
    """The set of a :func:`steering_sets` front whose range best holds ``thrust_n`` [N]:
    the largest of ``min(thrust / lo, hi / thrust)`` (the nearer edge, as a ratio), so the
    thrust can move both ways; a thrust outside every range gets the nearest edge."""
    return max(front, key=lambda row: (min(thrust_n / row[1], row[2] / thrust_n),
                                       len(row[0])))
