"""Control allocation: throttles that make force and moments ``Q t + b`` meet a command.

One interface, several backends, chosen by name (``[allocation] backend = "osqp"``)::

    result = allocate(Q, command, lower, upper, bias=b, weights=w, backend="osqp")

Backends register themselves with :func:`register`; each is a small class with
``solve(problem) -> AllocationResult`` that keeps its own workspace between calls, so the
stateful :class:`Allocator` used in the control loop sets a solver up once and then only
updates it. The front end here does what is common to all backends: it fixes locked engines
(``upper <= 0``) at zero and takes them out of the problem, rejects non-finite input, checks
the answer, and falls back safely (previous solution, else the clipped pseudo-inverse) when
a backend fails, saying which.

No backend's word is taken for "solved": every bounded answer is polished in the front end
by an exact active-set method started from it and checked against the QP's optimality (KKT)
conditions; an answer that still misses them is a fallback, never "solved". With
``Allocator(compiled=True)`` (the flight software's) the same front end runs compiled
(:mod:`gnc.allocation.kernels`; with DAQP the whole allocation is one call into its C
library, :mod:`gnc.allocation.daqp_c`).

What is a safe fallback? In the control loop the stateful :class:`Allocator` holds its
previous solution (clipped to today's bounds) when the input is not finite or a backend
fails: the vehicle keeps the attitude and thrust it had a step ago, which the closed-loop
test holds to a landing. A one-shot :func:`allocate` has no previous solution; on invalid
input it returns the preferred (mid-range) throttles with status ``"invalid_input"``,
which is not an answer to fly, only a finite placeholder.
"""

from __future__ import annotations

import enum
import importlib
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

__all__ = ["AllocationProblem", "AllocationResult", "AllocationStatus", "Allocator",
           "AllocationBackend", "BackendSolution", "BackendStatus", "BACKENDS", "allocate",
           "register", "available_backends", "UnknownBackendError", "kkt_residual", "polish",
           "reduced_solve",
           "PINV_MIN_SINGULAR"]


@dataclass(frozen=True)
class AllocationProblem:
    """One allocation problem over the engines that take part.

    ``min || W S^-1 (Q t + b - c) ||^2 + eps || t - t_pref ||^2,  lower <= t <= upper``

    Attributes
    ----------
    effectiveness : (3, n) Q, rows [F_x, M_y, M_z] per unit throttle [N, N m]
    command : (3,) c [N, N m]
    lower, upper : (n,) throttle bounds [-]
    bias : (3,) b [N, N m]
    weights : (3,) W, on the scaled rows
    scales : (3,) S, row scales [N, N m] (force by T_max, moments by T_max D_noz)
    regularization : float eps
    preferred : (n,) t_pref
    """

    effectiveness: np.ndarray
    command: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    bias: np.ndarray
    weights: np.ndarray
    scales: np.ndarray
    regularization: float
    preferred: np.ndarray

    @property
    def n(self) -> int:
        return self.effectiveness.shape[1]


class BackendStatus(enum.StrEnum):
    """What a backend says of one solve."""

    SOLVED = "solved"  # an answer (the front end still checks it)
    FAILED = "failed"  # the solver ran and has no answer (iteration limit, numerics)
    REFUSED = "refused"  # the solver would not take the data (setup or update rejected)


@dataclass(frozen=True)
class BackendSolution:
    """A backend's answer to one :class:`AllocationProblem`.

    Attributes
    ----------
    status : BackendStatus
    x : (n,) throttles of the engines in the problem [-], or None without an answer
    detail : str
        The solver's own words (its status text or exit flag).
    """

    status: BackendStatus
    x: np.ndarray | None = None
    detail: str = ""

    @property
    def found(self) -> bool:
        return self.status == BackendStatus.SOLVED and self.x is not None


class AllocationBackend(Protocol):
    """The contract of an allocation backend (one module each, see :data:`BACKENDS`).

    A backend keeps its own workspace between calls (set up once, then updated), solves
    the problem it is given over the engines that take part, and says honestly whether it
    has an answer. Bounds, KKT optimality and fallbacks are the front end's
    (:class:`Allocator`), so a backend stays small.

    Attributes
    ----------
    name : str
        Registered name (set by :func:`register`).
    bounded : bool
        Whether answers respect the throttle bounds (the pseudo-inverse does not).
    exact : bool
        Whether answers are exact (an active-set method) and need no polish.
    """

    name: str
    bounded: bool
    exact: bool

    def solve(self, problem: AllocationProblem) -> BackendSolution: ...


class AllocationStatus(enum.StrEnum):
    """Status of an allocation; compares equal to its string value."""

    SOLVED = "solved"
    FALLBACK_PREVIOUS = "fallback_previous"  # the previous solution, clipped to the bounds
    FALLBACK_PINV = "fallback_pinv"  # the clipped pseudo-inverse (no previous solution)
    INVALID_INPUT = "invalid_input"  # non-finite input or lower > upper: refused


class AllocationResult(NamedTuple):
    """Throttles and what they achieve (immutable; a named tuple, not a frozen dataclass,
    because one is made every control step and a dataclass's field-by-field frozen set-up
    cost a ninth of the compiled allocation, 0.8 of 7 us).

    Attributes
    ----------
    throttle : (n,) throttles for all engines (locked ones at 0) [-]
    achieved : (3,) Q t + b [N, N m]
    status : AllocationStatus
        ``SOLVED`` (``"solved"``), or why the answer is a fallback (``"fallback_previous"``,
        ``"fallback_pinv"``) or the input was refused (``"invalid_input"``).
    locked : tuple of int
        0-based indices of engines held at 0.
    backend : str
    unmet_axes : tuple of str
        Axes (``"Fx"``, ``"My"``, ``"Mz"``) whose scaled error exceeds 1e-3.
    detail : str
        The backend's own status text, if any.
    """

    throttle: np.ndarray
    achieved: np.ndarray
    status: AllocationStatus
    locked: tuple = ()
    backend: str = ""
    unmet_axes: tuple = ()
    detail: str = ""

    @property
    def fallback(self) -> bool:
        return self.status != AllocationStatus.SOLVED


class UnknownBackendError(ValueError):
    """An allocation backend name that is not registered."""


_REGISTRY: dict[str, type] = {}
# name -> (module, install hint): each backend lives in its own module, imported on first
# use, so that a missing optional solver only matters to whoever asks for it.
BACKENDS = {
    "pinv": ("gnc.allocation.pinv", ""),
    "osqp": ("gnc.allocation.qp_osqp", "pip install osqp"),
    "daqp": ("gnc.allocation.qp_daqp", "pip install daqp"),
    "cvxpy": ("gnc.allocation.qp_cvxpy", "pip install cvxpy clarabel"),
}
BACKEND_NAMES = tuple(BACKENDS)
AXES = ("Fx", "My", "Mz")


def register(name: str):
    """Class decorator adding an allocation backend under ``name``."""
    def deco(cls):
        cls.name = name
        _REGISTRY[name] = cls
        return cls
    return deco


def available_backends() -> list[str]:
    """Names of the backends that can be used on this machine."""
    out = []
    for name in BACKENDS:
        try:
            _backend_class(name)
        except UnknownBackendError:
            continue
        out.append(name)
    return out


def _backend_class(name: str) -> type:
    if name not in _REGISTRY and name in BACKENDS:
        module, hint = BACKENDS[name]
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise UnknownBackendError(f"allocation backend {name!r} needs a missing package "
                                      f"({exc.name}); install it with: {hint}") from None
    if name not in _REGISTRY:
        raise UnknownBackendError(f"unknown allocation backend {name!r}; registered: "
                                  f"{', '.join(sorted(BACKENDS))}")
    return _REGISTRY[name]


def scaled_rows(problem: AllocationProblem) -> tuple[np.ndarray, np.ndarray]:
    """``(A, y)`` with ``A = W S^-1 Q`` and ``y = W S^-1 (c - b)``: the residual is A t - y."""
    w = problem.weights / problem.scales
    return problem.effectiveness * w[:, None], (problem.command - problem.bias) * w


# Smallest singular value of the scaled Q that the pseudo-inverse inverts. Scaled, one
# engine's column has norm ~1-3, and every healthy lit set of the reference vehicle has a
# smallest singular value >= 0.26; a relative cutoff alone let an engine at efficiency
# 1e-5 (three lit) through with a gain of ~9000 throttle per unit command (PX4's allocator
# after two motor losses). With this floor no gain exceeds 1 / 0.02 = 50.
PINV_MIN_SINGULAR = 0.02


def guarded_pinv(q_scaled: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of the scaled effectiveness with singular values below
    ``max(1e-6 s_max, PINV_MIN_SINGULAR)`` truncated (relative and absolute guard)."""
    u, s, vt = np.linalg.svd(q_scaled, full_matrices=False)
    keep = s > max(1e-6 * (s[0] if s.size else 0.0), PINV_MIN_SINGULAR)
    return (vt[keep].T / s[keep]) @ u[:, keep].T


def pinv_solution(problem: AllocationProblem) -> np.ndarray:
    """The paper's Eq. 11, ``t = Q^T (Q Q^T)^-1 (c - b)``, by a guarded truncated SVD.

    The truncation (:func:`guarded_pinv`) keeps a near-singular Q, as with too few or too
    weak engines, from producing runaway throttles.
    """
    q = problem.effectiveness / problem.scales[:, None]
    rhs = (problem.command - problem.bias) / problem.scales
    return guarded_pinv(q) @ rhs


def kkt_residual(problem: AllocationProblem, t: np.ndarray, a=None, y=None) -> float:
    """Largest violation of the bounded QP's optimality conditions at ``t``.

    With ``g = A^T (A t - y) + eps (t - t_pref)`` (half the gradient), an optimum has
    ``g_i = 0`` for a free engine, ``g_i >= 0`` at its lower and ``g_i <= 0`` at its upper
    bound. Returned relative to ``1 + |A^T y|_inf``, so 1e-7 means optimal to solver
    precision whatever the command's size.
    """
    if a is None:
        a, y = scaled_rows(problem)
    g = a.T @ (a @ t - y) + problem.regularization * (t - problem.preferred)
    tol = 1e-9 * (1.0 + np.abs(problem.upper - problem.lower))
    at_lo = t <= problem.lower + tol
    at_hi = t >= problem.upper - tol
    viol = np.where(at_lo & at_hi, 0.0,
                    np.where(at_lo, np.maximum(-g, 0.0),
                             np.where(at_hi, np.maximum(g, 0.0), np.abs(g))))
    return float(viol.max(initial=0.0)) / (1.0 + float(np.abs(a.T @ y).max(initial=0.0)))


def reduced_solve(a_free: np.ndarray, rest: np.ndarray, preferred: np.ndarray,
                  reg: float) -> np.ndarray:
    """``argmin |A_F t - rest|^2 + reg |t - t_pref|^2`` over the free engines.

    The primal normal equations ``(A_F^T A_F + reg I) t = A_F^T rest + reg t_pref`` have a
    condition number of about ``|A|^2 / reg`` (1e6-1e7 here) once more engines are free
    than there are rows; the equal dual form ``t = t_pref + A_F^T (A_F A_F^T + reg I)^-1
    (rest - A_F t_pref)`` is then as well conditioned as A_F itself, and is used. With as
    many rows as free engines or more, the primal one is the well-conditioned one.
    """
    rows, nf = a_free.shape
    if nf > rows:
        mat = a_free @ a_free.T + reg * np.eye(rows)
        return preferred + a_free.T @ np.linalg.solve(mat, rest - a_free @ preferred)
    mat = a_free.T @ a_free + reg * np.eye(nf)
    return np.linalg.solve(mat, a_free.T @ rest + reg * preferred)


def polish(problem: AllocationProblem, t: np.ndarray, iterations: int | None = None,
           a=None, y=None) -> np.ndarray:
    """Exact answer from an approximate one: a primal active-set method started there.

    The working set starts as the engines the (clipped) guess holds at a bound. Each
    iteration solves the reduced problem (:func:`reduced_solve`) on the free engines with
    the others at their bounds; a step that would leave the box stops at the first bound
    met and adds that engine to the working set; a feasible step that leaves a fixed
    engine's gradient pointing into the box releases the one that points most (the
    standard method, finite for the strictly convex problem ``eps > 0``). Re-deriving the
    set from gradient signs at every step instead cycles: an engine just stopped at a bound
    is released by a gradient that pushes through it, and the same step is taken again.
    Returns the refined throttles after at most ``iterations`` (default ``4 n + 4``); the
    caller checks them with :func:`kkt_residual`.
    """
    if a is None:
        a, y = scaled_rows(problem)
    lo, hi, eps = problem.lower, problem.upper, problem.regularization
    n = lo.shape[0]
    t = np.clip(np.asarray(t, float), lo, hi)
    tol = 1e-9 * (1.0 + np.abs(hi - lo))
    # side: -1 held at the lower bound, +1 at the upper, 0 free.
    side = np.where(hi - lo <= 0, -1, np.where(t <= lo + tol, -1, np.where(t >= hi - tol, 1, 0)))
    t = np.where(side < 0, lo, np.where(side > 0, hi, t))
    reg = max(eps, 1e-12)
    for _ in range(4 * n + 4 if iterations is None else iterations):
        free = side == 0
        if free.any():
            rest = y - a[:, ~free] @ t[~free]
            target = t.copy()
            target[free] = reduced_solve(a[:, free], rest, problem.preferred[free], reg)
            d = target - t
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(free & (d < 0), (lo - t) / d,
                                 np.where(free & (d > 0), (hi - t) / d, np.inf))
            k = int(np.argmin(ratio))
            if ratio[k] < 1.0:
                t = np.clip(t + max(ratio[k], 0.0) * d, lo, hi)
                side[k] = -1 if d[k] < 0 else 1
                t[k] = lo[k] if d[k] < 0 else hi[k]
                continue
            t = np.clip(target, lo, hi)
        g = a.T @ (a @ t - y) + eps * (t - problem.preferred)
        # A held engine whose gradient points into the box wants to move off its bound.
        pull = np.where((side < 0) & (hi - lo > 0), -g, np.where(side > 0, g, 0.0))
        k = int(np.argmax(pull))
        if pull[k] <= 0.0:
            return t
        side[k] = 0
    return t


@dataclass
class Allocator:
    """Stateful allocator for the control loop: one backend workspace, reused every step.

    Parameters
    ----------
    backend : str
        Registered backend name.
    scales : (3,)
        Row scales [N, N m].
    weights : (3,)
        Row weights on the scaled residual.
    regularization : float
        eps of the throttle regulariser.
    rate_limit_per_s, dt_s : float
        Optional throttle rate limit (0 = off) and the step that it applies over.
    compiled : bool
        Run the front end's numerics in the compiled kernels (:mod:`gnc.allocation.kernels`)
        instead of the numpy reference; the same answers (held together by the tests).
    """

    backend: str = "osqp"
    scales: np.ndarray = field(default_factory=lambda: np.ones(3))
    weights: np.ndarray = field(default_factory=lambda: np.ones(3))
    regularization: float = 1e-6
    rate_limit_per_s: float = 0.0
    dt_s: float = 0.02
    compiled: bool = False

    def __post_init__(self):
        self.scales = _positive_vector("scales", self.scales)
        self.weights = _positive_vector("weights", self.weights)
        if not (math.isfinite(self.regularization) and self.regularization >= 0.0):
            raise ValueError(f"regularization = {self.regularization!r}: must be finite and "
                             ">= 0")
        if not (math.isfinite(self.rate_limit_per_s) and self.rate_limit_per_s >= 0.0):
            raise ValueError(f"rate_limit_per_s = {self.rate_limit_per_s!r}: must be finite "
                             "and >= 0 1/s")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ValueError(f"dt_s = {self.dt_s!r}: must be finite and > 0 s")
        self._solver = _backend_class(self.backend)()
        self.bounded = getattr(self._solver, "bounded", True)
        self.exact = getattr(self._solver, "exact", False)
        self.previous: np.ndarray | None = None
        self.fallbacks = 0
        self._interior_key = None  # (A, eps, A^T (A A^T + eps I)^-1) of the last problem
        self._locked_names: dict = {}  # locked-out engines by mask (bytes or int)
        # (effectiveness, lower, upper, bias, workspace, bias used) of the last compiled
        # call whose arrays passed the shape checks, or None.
        self._checked = None
        if self.compiled:
            from gnc.allocation import kernels
            self._kernels = kernels
            self._workspace: dict[int, _Workspace] = {}
            self._fast = getattr(self._solver, "solve_arrays", None)
            # A backend whose solver compiled code can call does the whole allocation in
            # one compiled call (daqp: gnc.allocation.daqp_c.allocate).
            whole = getattr(self._solver, "compiled_allocate", None)
            self._whole, self._whole_max_n = whole() if whole is not None else (None, 0)
            self._solve_one = self._solve_compiled
        else:
            self._solve_one = self._solve

    def solve(self, effectiveness, command, lower, upper, bias=None, preferred=None,
              room: float = 0.0) -> AllocationResult:
        """Allocate; see :func:`allocate` for the arguments.

        ``room`` [-] is the excitation-room policy of the maneuver: the throttles are first
        allocated inside ``[lower + room, upper - room]``, so that a maneuver of that
        amplitude added on top stays in range; room is a preference, control is not, so
        when that leaves pitch or yaw unmet the full range is used (the engines then clip
        the excitation). Either way the allocator's state (the previous solution the rate
        limit and the fallback use, the fallback count) is committed once per call.

        Raises
        ------
        ValueError
            On arrays of the wrong shape (naming the argument). Non-finite values and
            ``lower > upper`` are data, not programming errors: they give an
            ``"invalid_input"`` result holding the previous solution.
        """
        if room > 0.0:
            lo = np.asarray(lower, float)
            hi = np.asarray(upper, float)
            lit = hi > 0.0
            lo_a = np.where(lit, lo + room, 0.0)
            hi_a = np.where(lit, np.maximum(hi - room, lo_a), 0.0)
            res = self._solve_one(effectiveness, command, lo_a, hi_a, bias, preferred)
            if self.bounded and {"My", "Mz"} & set(res.unmet_axes):
                res = self._solve_one(effectiveness, command, lower, upper, bias, preferred)
        else:
            res = self._solve_one(effectiveness, command, lower, upper, bias, preferred)
        if res.fallback:
            self.fallbacks += 1
        else:
            self.previous = res.throttle
        return res

    def _solve(self, effectiveness, command, lower, upper, bias, preferred
               ) -> AllocationResult:
        q = np.asarray(effectiveness, float)
        if q.ndim != 2 or q.shape[0] != 3 or q.shape[1] < 1:
            raise ValueError(f"effectiveness has shape {q.shape}: expected (3, n)")
        n = q.shape[1]
        c = _vector("command", command, 3)
        lo = _vector("lower", lower, n).copy()
        hi = _vector("upper", upper, n).copy()
        b = np.zeros(3) if bias is None else _vector("bias", bias, 3)
        pref_in = None if preferred is None else _vector("preferred", preferred, n)
        locked_mask = hi <= 0.0
        locked = tuple(int(i) for i in np.nonzero(locked_mask)[0])
        if not np.isfinite(np.concatenate((c, q.ravel(), b, lo, hi))).all() or \
                (lo > hi).any() or (pref_in is not None and not np.isfinite(pref_in).all()):
            return self._fallback(q, b, lo, hi, locked, AllocationStatus.INVALID_INPUT, n,
                                  preferred=pref_in)
        if self.rate_limit_per_s > 0.0 and self.previous is not None:
            step = self.rate_limit_per_s * self.dt_s
            lo = np.maximum(lo, np.minimum(self.previous - step, hi))
            hi = np.minimum(hi, np.maximum(self.previous + step, lo))
        active = ~locked_mask
        t_pref = (0.5 * (lo + hi) if pref_in is None else pref_in)
        prob = AllocationProblem(q[:, active], c, np.maximum(lo[active], 0.0),
                                 hi[active], b, self.weights, self.scales,
                                 float(self.regularization), t_pref[active])
        throttle = np.zeros(n)
        detail = ""
        t_act = self._interior(prob) if self.bounded else None
        if t_act is not None:
            detail = "interior"
        else:
            try:
                sol = self._solver.solve(prob)
                t_act = sol.x if sol.found else None
                detail = sol.detail or sol.status.value
            except Exception as exc:  # a solver crash must not take the vehicle down
                t_act, detail = None, f"{type(exc).__name__}: {exc}"
        ok = t_act is not None and bool(np.isfinite(t_act).all()) and t_act.shape == (
            prob.n,)
        if ok and self.bounded and detail != "interior":
            t_act, ok, detail = self._certify(prob, t_act, detail)
        if not ok:
            return self._fallback(q, b, lo, hi, locked, None, n, detail, prob, active)
        throttle[active] = t_act
        if not np.isfinite(q @ throttle + b).all():
            # Finite throttles whose Q t still overflows (absurd commands into pinv).
            return self._fallback(q, b, lo, hi, locked, None, n, "overflow", prob, active)
        return self._result(q, b, c, throttle, AllocationStatus.SOLVED, locked, detail, lo, hi)

    def _solve_compiled(self, effectiveness, command, lower, upper, bias, preferred
                        ) -> AllocationResult:
        """:meth:`_solve` with its numerics compiled: one call for the whole allocation
        when the backend has a compiled box-QP solver (DAQP's C library), otherwise two
        around the backend's own. Anything out of the ordinary (a wrong shape, invalid
        input, a backend without an answer, an answer that is not optimal, an overflow)
        is answered by the reference path or by the same fallbacks, so the two say the
        same thing."""
        k = self._kernels
        c = np.asarray(command, float)
        seen = self._checked
        if seen is not None and preferred is None and seen[0] is effectiveness and \
                seen[1] is lower and seen[2] is upper and seen[3] is bias and \
                c.shape == (3,) and seen[4].current(self):
            # The arrays of the last call that passed the checks below (a flight's step
            # passes its model's and its lit set's arrays until either changes): an
            # array's shape and type do not change in place, so they pass again.
            q, b, pref, ws = effectiveness, seen[5], lower, seen[4]
            n = q.shape[1]
        else:
            lower_in, upper_in = lower, upper
            q = np.asarray(effectiveness, float)
            lower = np.asarray(lower, float)
            upper = np.asarray(upper, float)
            b = _ZERO3 if bias is None else np.asarray(bias, float)
            pref = lower if preferred is None else np.asarray(preferred, float)
            n = q.shape[1] if q.ndim == 2 else -1
            if q.ndim != 2 or q.shape[0] != 3 or n < 1 or c.shape != (3,) or \
                    b.shape != (3,) or lower.shape != (n,) or upper.shape != (n,) or \
                    pref.shape != (n,):
                self._checked = None
                return self._solve(effectiveness, command, lower, upper, bias, preferred)
            ws = self._workspace.get(n)
            if ws is None or not ws.current(self):
                # New weights (the vertical descent's, assigned by the flight software),
                # scales or regularisation: the workspace's constants are built from them.
                ws = self._workspace[n] = _Workspace(n, self)
            # Kept for the next call only if nothing was converted (the same objects).
            same = q is effectiveness and lower is lower_in and upper is upper_in and \
                (bias is None or b is bias)
            self._checked = (q, lower, upper, bias, ws, b) if same and preferred is None \
                else None
        prev = self.previous if self.previous is not None else _EMPTY
        eps = float(self.regularization)
        step = self.rate_limit_per_s * self.dt_s
        throttle, achieved = np.empty(n), np.empty(3)
        if self._whole is not None and n <= self._whole_max_n:
            if ws.step != step:
                ws.consts[2] = ws.step = step
            verdict, m, code, bits, mask = k.unpack(self._whole(
                q, c, lower, upper, b, _EMPTY if preferred is None else pref, prev, ws.work,
                throttle, achieved))
            if verdict == k.INVALID:
                return self._solve(q, c, lower, upper, b, preferred)
            locked = self._locked_names.get(mask)
            if locked is None:
                locked = self._locked_names[mask] = tuple(
                    j for j in range(n) if mask >> j & 1)
            detail = "interior" if verdict == k.INTERIOR else "solved"
            if code != k.OK:
                ws.active[:] = [j not in locked for j in range(n)]
        else:
            verdict, m = k.prepare(q, c, lower, upper, b, pref, preferred is not None, prev,
                                   step, ws.consts[3:6], eps, self.bounded, ws.buf, ws.active)
            if verdict == k.INVALID:
                return self._solve(q, c, lower, upper, b, preferred)
            v = ws.views(m)
            if verdict == k.INTERIOR:
                x, detail = v.t, "interior"
            else:
                try:
                    if self._fast is not None:
                        sol = self._fast(v.a, v.y, v.lo_a, v.hi_a, v.pref_a, eps, v.h, v.f)
                    else:
                        sol = self._solver.solve(ws.problem(m, q, c, b, self, v))
                    x = sol.x if sol.found else None
                    detail = sol.detail or sol.status.value
                except Exception as exc:  # a solver crash must not take the vehicle down
                    x, detail = None, f"{type(exc).__name__}: {exc}"
                if x is None or x.shape != (m,):
                    return self._fallback_compiled(ws, m, q, c, b, detail)
            code, bits, ws.consts[10] = k.conclude(
                q, b, c, x, ws.buf, ws.active, m, eps, self.exact, KKT_TOL, self.bounded,
                self.bounded and verdict == k.BACKEND, self.scales, throttle, achieved)
            locked = None
        if code == k.OK:
            return AllocationResult(throttle, achieved, AllocationStatus.SOLVED,
                                    self._locked(ws.active) if locked is None else locked,
                                    self.backend, _UNMET[bits], detail)
        return self._fallback_compiled(ws, m, q, c, b, self._why(code, detail, ws))

    def _why(self, code: int, detail: str, ws) -> str:
        """The fallback's detail for a compiled front end's failure code (as the reference
        words it)."""
        k = self._kernels
        if code == k.OUT_OF_BOUNDS:
            return f"{detail}; out of bounds"
        if code == k.NOT_OPTIMAL:
            return f"{detail}; not optimal (KKT residual {float(ws.consts[10]):.2g})"
        if code == k.OVERFLOW:
            return "overflow"
        if code == k.NO_ANSWER:
            return f"{self.backend} exitflag {int(ws.consts[9])}"
        return detail  # NOT_FINITE: the solver's own words, as the reference keeps them

    def _fallback_compiled(self, ws, m, q, c, b, detail):
        prob = ws.problem(m, q, c, b, self, ws.views(m))
        active = ws.active.copy()
        return self._fallback(q, b, ws.lo.copy(), ws.hi.copy(), self._locked(active), None,
                              q.shape[1], detail, prob, active)

    def _locked(self, active: np.ndarray) -> tuple:
        key = active.tobytes()
        names = self._locked_names.get(key)
        if names is None:
            names = self._locked_names[key] = tuple(int(i) for i in np.nonzero(~active)[0])
        return names

    def _certify(self, prob: AllocationProblem, t: np.ndarray, detail: str):
        """Hold a backend's answer to the bounds and the KKT conditions.

        Every answer is polished by the exact active-set method (:func:`polish`) started
        from it and the result checked (:func:`kkt_residual`): OSQP's answer is only a
        start (1e-6), and even DAQP's leaves up to 4e-7 in throttle along the nearly flat
        direction that only ``eps`` curves. Returns ``(throttles, ok, detail)``; ``ok`` is
        False when the polished answer is not optimal, so that no wrong answer is marked
        solved. :func:`gnc.allocation.kernels.certify` is the compiled twin.
        """
        # An exact backend's answer outside the box is wrong; an iterative one's is only
        # unconverged, and the polish below makes any feasible start the exact optimum.
        if self.exact and not ((t >= prob.lower - 1e-6).all() and
                               (t <= prob.upper + 1e-6).all()):
            return t, False, f"{detail}; out of bounds"
        t = np.clip(t, prob.lower, prob.upper)
        a, y = scaled_rows(prob)  # once for the polish and the check
        # Polished always, even an active-set solver's KKT-optimal answer: along the
        # near-flat direction only eps curves, optimal to 1e-14 still leaves 1e-7 in
        # throttle that differs from solver to solver; the polish's well-conditioned
        # reduced solve on the same active set gives one answer to rounding.
        tp = polish(prob, t, a=a, y=y)
        r = kkt_residual(prob, tp, a, y)
        if r <= KKT_TOL:
            return tp, True, detail
        return t, False, f"{detail}; not optimal (KKT residual {r:.2g})"

    def _interior(self, prob: AllocationProblem) -> np.ndarray | None:
        """The QP's exact solution when no bound is active, else None.

        With ``eps > 0`` the objective is strictly convex; its unconstrained minimiser
        ``t_pref + A^T (A A^T + eps I)^-1 (y - A t_pref)`` is the constrained one whenever it
        lies inside the bounds, which is most steps of a flight. The 3 x 3 factor is kept
        until A changes. Saturated steps go to the backend.
        """
        eps = prob.regularization
        if eps <= 0.0:
            return None
        a, y = scaled_rows(prob)
        key = self._interior_key
        if key is None or key[1] != eps or key[0].shape != a.shape or \
                not np.array_equal(key[0], a):
            gain = a.T @ np.linalg.inv(a @ a.T + eps * np.eye(3))
            self._interior_key = key = (a.copy(), eps, gain)
        t = prob.preferred + key[2] @ (y - a @ prob.preferred)
        if (t >= prob.lower).all() and (t <= prob.upper).all():
            return t
        return None

    def _result(self, q, b, c, throttle, status, locked, detail="", lo=None, hi=None):
        # What the engines will fly: an unbounded backend's (pinv's) throttles are clipped
        # by the engines, so what is achieved, and what is unmet, is that of the clipped
        # ones (the throttles themselves stay the paper's command).
        flown = throttle if lo is None or self.bounded else np.clip(
            throttle, np.where(hi > 0, np.maximum(lo, 0.0), 0.0), np.maximum(hi, 0.0))
        achieved = q @ flown + b
        err = np.abs(achieved - c) / self.scales if np.isfinite(c).all() else np.full(3, 1.0)
        unmet = tuple(AXES[i] for i in range(3) if err[i] > 1e-3)
        return AllocationResult(throttle, achieved, status, locked, self.backend, unmet, detail)

    def _fallback(self, q, b, lo, hi, locked, status, n, detail="", prob=None, active=None,
                  preferred=None):
        lo_f = np.where(np.isfinite(lo), lo, 0.0)
        hi_f = np.where(np.isfinite(hi), hi, 0.0)
        hi_f = np.maximum(hi_f, 0.0)
        lo_f = np.clip(lo_f, 0.0, hi_f)
        if self.previous is not None and self.previous.shape == (n,):
            t = np.clip(self.previous, lo_f, hi_f)
            status = status or AllocationStatus.FALLBACK_PREVIOUS
        elif prob is not None:
            t = np.zeros(n)
            t[active] = np.clip(np.nan_to_num(pinv_solution(prob)), prob.lower, prob.upper)
            status = status or AllocationStatus.FALLBACK_PINV
        else:
            # No history and no usable problem: the preferred (mid-range) throttles; see
            # the module docstring on why this is a placeholder, not a safe answer.
            pref = preferred if preferred is not None else 0.5 * (lo_f + hi_f)
            t = np.clip(np.nan_to_num(pref), lo_f, hi_f)
            status = status or AllocationStatus.FALLBACK_PINV
        t[list(locked)] = 0.0
        c = prob.command if prob is not None else np.full(3, np.nan)
        qf = np.nan_to_num(q)
        return self._result(qf, np.nan_to_num(b), c, t, status, locked, detail)


KKT_TOL = 1e-10  # relative, see kkt_residual


class _Workspace:
    """The compiled front end's buffers for n engines and their views per active count m."""

    def __init__(self, n: int, alloc: Allocator):
        from gnc.allocation.kernels import layout
        self.n = n
        # What the constants were built from; a new weights or scales array (or an eps)
        # on the allocator means a new workspace. The arrays are read-only (_positive_vector)
        # so that they cannot change in place behind this.
        alloc.weights = _positive_vector("weights", alloc.weights)
        alloc.scales = _positive_vector("scales", alloc.scales)
        self.weights, self.scales = alloc.weights, alloc.scales
        self.eps = alloc.regularization
        self.off = layout(n)
        # One float64 array for a compiled whole allocation (gnc.allocation.daqp_c.allocate):
        # constants, then the buffer, then int64 scratch; the buffer alone for the others.
        from gnc.allocation.daqp_c import scratch_words
        from gnc.allocation.kernels import N_CONSTS as n_consts
        from gnc.allocation.kernels import pinv_cache_words
        self.work = np.zeros(n_consts + self.off["size"] +
                             max(scratch_words(n), pinv_cache_words(n)))
        self.consts = self.work[:n_consts]
        self.step = 0.0  # the rate limit's step in consts[2]
        self.consts[:9] = np.concatenate(([float(alloc.regularization), KKT_TOL, 0.0],
                                          alloc.weights / alloc.scales, alloc.scales))
        self.buf = self.work[n_consts:n_consts + self.off["size"]]
        self.active = np.zeros(n, bool)
        self.lo = self.buf[:n]
        self.hi = self.buf[n:2 * n]
        self._views: dict[int, _Views] = {}

    def current(self, alloc: Allocator) -> bool:
        """Whether ``alloc``'s weights, scales and regularisation are still this
        workspace's."""
        return self.weights is alloc.weights and self.scales is alloc.scales and \
            self.eps == alloc.regularization

    def views(self, m: int) -> _Views:
        v = self._views.get(m)
        if v is None:
            o, buf = self.off, self.buf
            v = self._views[m] = _Views(
                a=buf[o["a"]:o["a"] + 3 * m].reshape(3, m), y=buf[o["y"]:o["y"] + 3],
                lo_a=buf[o["lo_a"]:o["lo_a"] + m], hi_a=buf[o["hi_a"]:o["hi_a"] + m],
                pref_a=buf[o["pref_a"]:o["pref_a"] + m], t=buf[o["t"]:o["t"] + m],
                h=buf[o["h"]:o["h"] + m * m].reshape(m, m), f=buf[o["f"]:o["f"] + m])
        return v

    def problem(self, m, q, c, b, alloc, v) -> AllocationProblem:
        """The :class:`AllocationProblem` the reference path would have built (copies)."""
        return AllocationProblem(q[:, self.active], c, v.lo_a.copy(), v.hi_a.copy(), b,
                                 alloc.weights, alloc.scales, float(alloc.regularization),
                                 v.pref_a.copy())


@dataclass(frozen=True)
class _Views:
    a: np.ndarray
    y: np.ndarray
    lo_a: np.ndarray
    hi_a: np.ndarray
    pref_a: np.ndarray
    t: np.ndarray
    h: np.ndarray
    f: np.ndarray

_ZERO3 = np.zeros(3)
_EMPTY = np.zeros(0)
# Unmet axes by bit mask (bit i: AXES[i]), as the compiled finish() reports them.
_UNMET = tuple(tuple(AXES[i] for i in range(3) if bits >> i & 1) for bits in range(8))


def _vector(name: str, value, size: int) -> np.ndarray:
    v = np.asarray(value, float)
    if v.shape != (size,):
        raise ValueError(f"{name} has shape {v.shape}: expected ({size},)")
    return v


def _positive_vector(name: str, value) -> np.ndarray:
    """3 finite values > 0 as a read-only array (a read-only one is not copied)."""
    v = value if isinstance(value, np.ndarray) and not value.flags.writeable and \
        value.dtype == float else np.array(value, float)
    if v.shape != (3,) or not np.isfinite(v).all() or (v <= 0).any():
        raise ValueError(f"{name} = {v.tolist()}: expected 3 finite values > 0")
    v.flags.writeable = False
    return v


def allocate(effectiveness, command, lower, upper, *, bias=None, weights=None,
             backend: str = "osqp", scales=None, regularization: float = 1e-6,
             preferred=None) -> AllocationResult:
    """Allocate throttles for one command (a one-shot :class:`Allocator`).

    Parameters
    ----------
    effectiveness : (3, n)
        Q: [F_x, M_y, M_z] per unit throttle of each engine [N, N m].
    command : (3,)
        Commanded [F_x, M_y, M_z] [N, N m].
    lower, upper : (n,)
        Throttle bounds; an engine with ``upper <= 0`` is locked out at 0.
    bias : (3,), optional
        Bias b [N, N m] of the plant model (Eq. 10e).
    weights : (3,), optional
        Row weights on the scaled residual (default 1, 10, 10: attitude first).
    backend : str
        ``"pinv"`` (the paper's Eq. 11), ``"osqp"``, ``"daqp"`` or ``"cvxpy"``.
    scales : (3,), optional
        Row scales; default: the largest |Q| entry of each row.
    regularization : float
        eps on ``||t - t_pref||^2``.
    preferred : (n,), optional
        t_pref, default mid-range.

    Returns
    -------
    AllocationResult
    """
    q = np.asarray(effectiveness, float)
    if q.ndim != 2 or q.shape[0] != 3:
        raise ValueError(f"effectiveness has shape {q.shape}: expected (3, n)")
    if scales is None:
        big = np.nan_to_num(np.abs(q), nan=0.0, posinf=0.0).max(axis=1)
        scales = np.where(big > 0, big, 1.0)
    w = np.array([1.0, 10.0, 10.0]) if weights is None else np.asarray(weights, float)
    alloc = Allocator(backend=backend, scales=np.asarray(scales, float), weights=w,
                      regularization=regularization)
    return alloc.solve(q, command, lower, upper, bias=bias, preferred=preferred)
