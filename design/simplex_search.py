"""Nelder-Mead simplex search in the form GNU Octave's ``fminsearch`` runs it.

SIDPAC's ``mkmsswp`` (the paper's multisine design route) calls ``fminsearch`` with its
default options, and the figures it is quoted by were produced in GNU Octave. Octave's
``fminsearch`` is Higham's ``nmsmax``, which differs from MATLAB's and SciPy's Nelder-Mead
in ways that change where a 50-restart chain ends (measured: SciPy's Nelder-Mead in the same
chain leaves the worst of 8 inputs at RPF 1.388 where Octave gives 1.416). So the baseline
uses this search, not ``scipy.optimize.minimize``:

- the initial simplex is regular (all edges equal), its edge scaled by ``max(|x0|_inf, 1)``;
- reflection 1, expansion 2, contraction 1/2, shrink 1/2 toward the best vertex;
- an expansion is kept only if it beats the best vertex (otherwise the reflection is);
- when the reflection does not beat the second-worst vertex, one contraction is tried
  between the centroid and the better of the worst vertex and the reflection; if it too
  fails to beat the second-worst, the simplex shrinks;
- it stops when the simplex's size relative to the best vertex (matrix 1-norm of the edges
  over ``max(1, |v1|_1)``) is at most ``tol_x`` and the spread of the function values at
  most ``tol_f``, or after ``max_iter`` iterations or ``max_fev`` evaluations (both
  ``200 n`` by default, as in Octave).

Ties in the ordering are broken as Octave's stable sort of the negated values, reversed,
breaks them, so the same arithmetic gives the same path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SimplexResult:
    """Result of :func:`simplex_search`.

    Attributes
    ----------
    x : numpy.ndarray
        Best vertex found.
    fun : float
        Cost at ``x``.
    nfev : int
        Cost evaluations used.
    nit : int
        Iterations used.
    status : str
        ``"converged"``, ``"max_fev"`` or ``"max_iter"``.
    """

    x: np.ndarray
    fun: float
    nfev: int
    nit: int
    status: str


def _order(neg: np.ndarray) -> np.ndarray:
    """Indices putting the negated costs in descending order, ties as Octave's
    ``sort`` (stable, ascending) followed by reversal leaves them."""
    return np.argsort(neg, kind="stable")[::-1]


def simplex_search(cost: Callable[[np.ndarray], float], x0, tol_x: float = 1e-4,
                   tol_f: float = 1e-4, max_iter: int | None = None,
                   max_fev: int | None = None) -> SimplexResult:
    """Minimise ``cost`` from ``x0`` by Octave ``fminsearch``'s Nelder-Mead (see the module).

    Parameters
    ----------
    cost : callable
        ``cost(x) -> float`` for a 1-D array ``x``.
    x0 : array_like
        Start (1-D, at least one element).
    tol_x, tol_f : float
        Octave's ``TolX`` (relative simplex size) and ``TolFun`` (spread of values).
    max_iter, max_fev : int, optional
        Iteration and evaluation limits; ``200 * len(x0)`` each by default.

    Returns
    -------
    SimplexResult
    """
    x0 = np.asarray(x0, float).ravel().copy()
    n = x0.size
    if n < 1:
        raise ValueError("x0: needs at least one element")
    max_iter = 200 * n if max_iter is None else int(max_iter)
    max_fev = 200 * n if max_fev is None else int(max_fev)

    # The search maximises -cost, as Octave's does: the orderings and ties match it.
    def f(x):
        return -float(cost(x))

    V = np.empty((n, n + 1))
    fv = np.empty(n + 1)
    V[:, 0] = x0
    fv[0] = f(x0)
    scale = max(float(np.abs(x0).max()), 1.0)
    root = math.sqrt(n + 1.0)
    edge_on = scale / (n * math.sqrt(2.0)) * (root - 1.0 + n)
    edge_off = scale / (n * math.sqrt(2.0)) * (root - 1.0)
    for j in range(1, n + 1):
        V[:, j] = x0 + edge_off
        V[j - 1, j] = x0[j - 1] + edge_on
        fv[j] = f(V[:, j])
    nf = n + 1
    idx = _order(fv)
    fv, V = fv[idx], V[:, idx]

    k = 0
    status = "max_iter"
    while True:
        k += 1
        if k > max_iter:
            status = "max_iter"
            break
        if nf >= max_fev:
            status = "max_fev"
            break
        v1 = V[:, 0]
        size = np.abs(V[:, 1:] - v1[:, None]).sum(axis=0).max() / max(1.0, np.abs(v1).sum())
        spread = np.abs(fv[0] - fv[1:]).max()
        if size <= tol_x and spread <= tol_f:
            status = "converged"
            break
        vbar = V[:, :n].sum(axis=1) / n
        vr = 2.0 * vbar - V[:, n]
        fr = f(vr)
        nf += 1
        vk, fk = vr, fr
        if fr > fv[n - 1]:
            if fr > fv[0]:
                ve = 2.0 * vr - vbar
                fe = f(ve)
                nf += 1
                if fe > fv[0]:
                    vk, fk = ve, fe
        else:
            vt, ft = V[:, n], fv[n]
            if fr > ft:
                vt = vr
            vc = 0.5 * vt + 0.5 * vbar
            fc = f(vc)
            nf += 1
            if fc > fv[n - 1]:
                vk, fk = vc, fc
            else:
                for j in range(1, n):
                    V[:, j] = (V[:, 0] + V[:, j]) / 2.0
                    fv[j] = f(V[:, j])
                vk = (V[:, 0] + V[:, n]) / 2.0
                fk = f(vk)
                nf += n
        V[:, n] = vk
        fv[n] = fk
        idx = _order(fv)
        fv, V = fv[idx], V[:, idx]
    return SimplexResult(V[:, 0].copy(), -float(fv[0]), nf, min(k, max_iter), status)
