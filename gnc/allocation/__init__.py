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
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

import numpy as np

__all__ = ["AllocationProblem", "AllocationResult", "Allocator", "allocate", "register",
           "available_backends", "UnknownBackendError", "attainable_error"]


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


@dataclass(frozen=True)
class AllocationResult:
    """Throttles and what they achieve.

    Attributes
    ----------
    throttle : (n,) throttles for all engines (locked ones at 0) [-]
    achieved : (3,) Q t + b [N, N m]
    status : str
        ``"solved"``, or why the answer is a fallback (``"fallback_previous"``,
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
    status: str
    locked: tuple = ()
    backend: str = ""
    unmet_axes: tuple = ()
    detail: str = ""

    @property
    def fallback(self) -> bool:
        return self.status != "solved"


class UnknownBackendError(ValueError):
    """An allocation backend name that is not registered."""


_REGISTRY: dict[str, type] = {}
# Backends living in their own modules, imported on first use so that a missing optional
# solver only matters to whoever asks for it.
_MODULES = {"pinv": "gnc.allocation.pinv", "osqp": "gnc.allocation.qp_osqp",
            "daqp": "gnc.allocation.qp_daqp", "cvxpy": "gnc.allocation.qp_cvxpy"}
_INSTALL = {"osqp": "pip install osqp", "daqp": "pip install daqp",
            "cvxpy": "pip install cvxpy clarabel"}
BACKEND_NAMES = tuple(_MODULES)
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
    for name in _MODULES:
        try:
            _backend_class(name)
        except UnknownBackendError:
            continue
        out.append(name)
    return out


def _backend_class(name: str) -> type:
    if name not in _REGISTRY and name in _MODULES:
        try:
            importlib.import_module(_MODULES[name])
        except ImportError as exc:
            raise UnknownBackendError(f"allocation backend {name!r} needs a missing package "
                                      f"({exc.name}); install it with: {_INSTALL[name]}"
                                      ) from None
    if name not in _REGISTRY:
        raise UnknownBackendError(f"unknown allocation backend {name!r}; registered: "
                                  f"{', '.join(sorted(_MODULES))}")
    return _REGISTRY[name]


def attainable_error(problem: AllocationProblem, throttle: np.ndarray) -> np.ndarray:
    """Scaled, weighted residual ``W S^-1 (Q t + b - c)`` of a throttle vector."""
    res = problem.effectiveness @ throttle + problem.bias - problem.command
    return problem.weights * res / problem.scales


def scaled_rows(problem: AllocationProblem) -> tuple[np.ndarray, np.ndarray]:
    """``(A, y)`` with ``A = W S^-1 Q`` and ``y = W S^-1 (c - b)``: the residual is A t - y."""
    w = problem.weights / problem.scales
    return problem.effectiveness * w[:, None], (problem.command - problem.bias) * w


def pinv_solution(problem: AllocationProblem) -> np.ndarray:
    """The paper's Eq. 11, ``t = Q^T (Q Q^T)^-1 (c - b)``, by a truncated SVD.

    The truncation (relative 1e-6) keeps a near-singular Q, as with too few engines, from
    producing runaway throttles.
    """
    q = problem.effectiveness / problem.scales[:, None]
    rhs = (problem.command - problem.bias) / problem.scales
    return np.linalg.pinv(q, rcond=1e-6) @ rhs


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
    """

    backend: str = "osqp"
    scales: np.ndarray = field(default_factory=lambda: np.ones(3))
    weights: np.ndarray = field(default_factory=lambda: np.ones(3))
    regularization: float = 1e-6
    rate_limit_per_s: float = 0.0
    dt_s: float = 0.02

    def __post_init__(self):
        self._solver = _backend_class(self.backend)()
        self.bounded = getattr(self._solver, "bounded", True)
        self.previous: np.ndarray | None = None
        self.fallbacks = 0
        self._interior_key = None  # (A, eps, A^T (A A^T + eps I)^-1) of the last problem

    def solve(self, effectiveness, command, lower, upper, bias=None,
              preferred=None) -> AllocationResult:
        """Allocate; see :func:`allocate` for the arguments."""
        q = np.asarray(effectiveness, float)
        n = q.shape[1]
        c = np.asarray(command, float)
        lo = np.asarray(lower, float).copy()
        hi = np.asarray(upper, float).copy()
        b = np.zeros(3) if bias is None else np.asarray(bias, float)
        locked_mask = hi <= 0.0
        locked = tuple(int(i) for i in np.nonzero(locked_mask)[0])
        if self.rate_limit_per_s > 0.0 and self.previous is not None:
            step = self.rate_limit_per_s * self.dt_s
            lo = np.maximum(lo, np.minimum(self.previous - step, hi))
            hi = np.minimum(hi, np.maximum(self.previous + step, lo))
        if not np.isfinite(np.concatenate((c, q.ravel(), b, lo, hi))).all():
            return self._fallback(q, b, lo, hi, locked, "invalid_input", n)
        active = ~locked_mask
        t_pref = (0.5 * (lo + hi) if preferred is None else np.asarray(preferred, float))
        prob = AllocationProblem(q[:, active], c, np.maximum(lo[active], 0.0),
                                 hi[active], b, np.asarray(self.weights, float),
                                 np.asarray(self.scales, float), float(self.regularization),
                                 t_pref[active])
        throttle = np.zeros(n)
        detail = ""
        t_act = self._interior(prob) if self.bounded else None
        if t_act is not None:
            detail = "interior"
        else:
            try:
                t_act, detail = self._solver.solve(prob)
            except Exception as exc:  # a solver crash must not take the vehicle down
                t_act, detail = None, f"{type(exc).__name__}: {exc}"
        ok = t_act is not None and bool(np.isfinite(t_act).all())
        if ok and self.bounded:
            ok = bool((t_act >= prob.lower - 1e-6).all() and (t_act <= prob.upper + 1e-6).all())
            t_act = np.clip(t_act, prob.lower, prob.upper) if ok else t_act
        if not ok:
            return self._fallback(q, b, lo, hi, locked, None, n, detail, prob, active)
        throttle[active] = t_act
        if not np.isfinite(q @ throttle + b).all():
            # Finite throttles whose Q t still overflows (absurd commands into pinv).
            return self._fallback(q, b, lo, hi, locked, None, n, "overflow", prob, active)
        self.previous = throttle
        return self._result(q, b, c, throttle, "solved", locked, detail)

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

    def _result(self, q, b, c, throttle, status, locked, detail=""):
        achieved = q @ throttle + b
        err = np.abs(achieved - c) / self.scales if np.isfinite(c).all() else np.full(3, 1.0)
        unmet = tuple(AXES[i] for i in range(3) if err[i] > 1e-3)
        return AllocationResult(throttle, achieved, status, locked, self.backend, unmet, detail)

    def _fallback(self, q, b, lo, hi, locked, status, n, detail="", prob=None, active=None):
        self.fallbacks += 1
        if self.previous is not None and self.previous.shape == (n,):
            t = np.clip(self.previous, np.minimum(lo, hi), hi)
            status = status or "fallback_previous"
        else:
            t = np.zeros(n)
            if prob is not None:
                t[active] = np.clip(np.nan_to_num(pinv_solution(prob)), prob.lower, prob.upper)
            else:
                t = np.clip(np.where(np.isfinite(lo), lo, 0.0), 0.0, None)
            t[list(locked)] = 0.0
            status = status or "fallback_pinv"
        c = prob.command if prob is not None else np.full(3, np.nan)
        return self._result(q, np.nan_to_num(b), c, t, status, locked, detail)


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
    if scales is None:
        scales = np.maximum(np.nan_to_num(np.abs(q)).max(axis=1), 1e-9)
    w = np.array([1.0, 10.0, 10.0]) if weights is None else np.asarray(weights, float)
    alloc = Allocator(backend=backend, scales=np.asarray(scales, float), weights=w,
                      regularization=regularization)
    return alloc.solve(q, command, lower, upper, bias=bias, preferred=preferred)
