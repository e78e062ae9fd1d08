"""DAQP's C solver called from compiled code, so that a whole allocation is one compiled call.

The Python ``daqp.Model`` costs about 3.5 us per update and solve on the allocation QP,
most of it the Python call, and the front end around it another 10 us of Python glue.
DAQP's own library (the extension module ``daqp`` ships it, symbols exported) has
``daqp_quadprog(result, problem, settings)``: set up, solve and free in one call, with
default settings for ``settings = NULL``. The compiled front end
(:func:`gnc.allocation.kernels.allocate_with`) calls it directly through this binding.

The binding writes DAQP's ``DAQPProblem`` and ``DAQPResult`` structs by hand, so it is
bound to their layout: that of daqp 0.11 (``csrc/include/types.h`` and ``api.h`` of the
0.11.0 sources, x86-64 / aarch64 LP64, double precision). :data:`AVAILABLE` is True only
for that version and once a self-test has solved a known QP to the Python interface's
answer; otherwise the compiled front end calls the Python model, as the reference does.
"""

from __future__ import annotations

import ctypes
import importlib.metadata

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from gnc.allocation.kernels import (
    BACKEND,
    INTERIOR,
    INVALID,
    N_CONSTS,
    NO_ANSWER,
    OK,
    conclude,
    locked_mask,
    offsets,
    pack,
    prepare,
)

LAYOUT_VERSION = "0.11."  # the daqp release whose structs the layout below matches

# DAQPProblem: int n, m, ms; (pad); double *H, *f, *A, *bupper, *blower; int *sense;
# int *break_points; int nh, problem_type. As int64 words: 0 = (n, m), 1 = (ms, pad),
# 2 H, 3 f, 4 A, 5 bupper, 6 blower, 7 sense, 8 break_points, 9 = (nh, problem_type).
PROBLEM_WORDS = 10
# DAQPResult: double *x, *lam; double fval, soft_slack; int exitflag, iter, nodes; (pad);
# double solve_time, setup_time. int64 words: 0 x, 1 lam, 2 fval, 3 soft_slack,
# 4 = (exitflag, iter), 5 = (nodes, pad), 6 solve_time, 7 setup_time.
RESULT_WORDS = 8
ACTIVE, LOWER = 1, 2  # DAQP_ACTIVE, DAQP_LOWER of constants.h: a constraint's sense bits


def _load() -> bool:
    try:
        version = importlib.metadata.version("daqp")
        if not version.startswith(LAYOUT_VERSION) or ctypes.sizeof(ctypes.c_void_p) != 8:
            return False
        import daqp
        import llvmlite.binding as llvm
        lib = ctypes.CDLL(daqp.__file__)
        if not hasattr(lib, "daqp_quadprog"):
            return False
        llvm.load_library_permanently(daqp.__file__)
        return True
    except (ImportError, OSError, importlib.metadata.PackageNotFoundError):
        return False


_LOADED = _load()
_quadprog = types.ExternalFunction(
    "daqp_quadprog", types.void(types.voidptr, types.voidptr, types.voidptr))


@intrinsic
def _pointer(typingctx, address):
    """An integer address as a ``void *``."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.voidptr))
    return types.voidptr(address), codegen


@njit(cache=True)
def solve_box_qp(h, f, lower, upper, x, lam, sense, problem, result):
    """``min 0.5 x^T H x + f^T x,  lower <= x <= upper`` by ``daqp_quadprog``.

    ``h`` (n x n, C order), ``f``, ``lower``, ``upper``, ``x``, ``lam`` (n) float64,
    ``sense`` (n) int32, ``problem`` / ``result`` int64 scratch of :data:`PROBLEM_WORDS`
    / :data:`RESULT_WORDS`. ``sense`` is the working set to start from (zeros: none) and
    is left holding this solve's, for the next one (a warm start, as ``daqp.Model``'s).
    Writes ``x`` and ``lam``; returns DAQP's exit flag (>= 1 solved; negative: the
    problem was refused at setup).
    """
    n = f.shape[0]
    words = problem.view(np.int32)
    words[0], words[1], words[2], words[3] = n, n, n, 0
    problem[2] = h.ctypes.data
    problem[3] = f.ctypes.data
    problem[4] = 0
    problem[5] = upper.ctypes.data
    problem[6] = lower.ctypes.data
    problem[7] = sense.ctypes.data
    problem[8] = 0
    words[18], words[19] = 0, 0
    result[0] = x.ctypes.data
    result[1] = lam.ctypes.data
    _quadprog(_pointer(result.ctypes.data), _pointer(problem.ctypes.data), _pointer(0))
    flag = result.view(np.int32)[8]
    # The next solve starts from this one's active set (daqp_dual_init_active's rule:
    # a positive multiplier holds the upper bound, a negative one the lower).
    for i in range(n):
        sense[i] = 0
        if flag >= 1:
            if lam[i] > 1e-12:
                sense[i] = ACTIVE
            elif lam[i] < -1e-12:
                sense[i] = ACTIVE + LOWER
    return flag




@njit(cache=True)
def allocate(q, c, lower, upper, bias, preferred, previous, work, throttle, achieved):
    """A whole bounded allocation in one compiled call: :func:`gnc.allocation.kernels.
    prepare`, the interior step or DAQP's box QP (:func:`solve_box_qp`), then
    :func:`gnc.allocation.kernels.conclude`.

    ``preferred`` and ``previous`` are empty arrays for none. ``work`` is one float64
    array (each array argument costs the call some 90 ns to unpack): :data:`N_CONSTS`
    words ``(eps, kkt_tol, rate_step, row_gain (3), scales (3), DAQP's exit flag, the KKT
    residual)``, then the front end's buffer (:func:`gnc.allocation.kernels.layout`), then
    :func:`scratch_words` words of int64 scratch: DAQP's problem and result structs, the
    active count of the last solve and its working set, which the next solve with as many
    engines starts from.

    Returns :func:`gnc.allocation.kernels.pack` of ``(verdict, m, code, unmet_bits,
    locked_mask)``: ``code`` ``NO_ANSWER`` when DAQP had none (its exit flag in
    ``work[9]``), otherwise ``conclude``'s (the KKT residual in ``work[10]``).
    """
    n = q.shape[1]
    _, _, _, _, o_lo_a, o_hi_a, _, o_t, o_h, o_f, size = offsets(n)
    buf = work[N_CONSTS:N_CONSTS + size]
    scratch = work[N_CONSTS + size:].view(np.int64)
    eps, kkt_tol, rate_step = work[0], work[1], work[2]
    active = np.empty(n, np.bool_)
    has_preferred = preferred.shape[0] > 0
    verdict, m = prepare(q, c, lower, upper, bias, preferred if has_preferred else lower,
                         has_preferred, previous, rate_step, work[3:6], eps, True, buf,
                         active)
    locked = locked_mask(active)
    if verdict == INVALID:
        return pack(verdict, m, OK, 0, locked)
    if verdict == INTERIOR:
        x = buf[o_t:o_t + m]
    else:
        x = np.empty(m)
        senses = scratch[PROBLEM_WORDS + RESULT_WORDS + 1:].view(np.int32)[:m]
        if scratch[PROBLEM_WORDS + RESULT_WORDS] != m:  # another lit set: start cold
            senses[:] = 0
            scratch[PROBLEM_WORDS + RESULT_WORDS] = m
        flag = solve_box_qp(buf[o_h:o_h + m * m].reshape((m, m)), buf[o_f:o_f + m],
                            buf[o_lo_a:o_lo_a + m], buf[o_hi_a:o_hi_a + m], x,
                            np.empty(m), senses, scratch[:PROBLEM_WORDS],
                            scratch[PROBLEM_WORDS:PROBLEM_WORDS + RESULT_WORDS])
        work[9] = flag
        if flag < 1:
            return pack(verdict, m, NO_ANSWER, 0, locked)
    code, bits, r = conclude(q, bias, c, x, buf, active, m, eps, True, kkt_tol, True,
                             verdict == BACKEND, work[6:9], throttle, achieved)
    work[10] = r
    return pack(verdict, m, code, bits, locked)


def scratch_words(n: int) -> int:
    """Length of :func:`allocate`'s int64 scratch for n engines."""
    return PROBLEM_WORDS + RESULT_WORDS + 1 + (n + 1) // 2


def _self_test() -> bool:
    """Solve a QP with a bound active through the binding and through the Python
    interface; the same answer, or the binding is not used."""
    if not _LOADED:
        return False
    import daqp
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 6))
    h = 2.0 * (a.T @ a + 1e-3 * np.eye(6))
    f = -2.0 * (a.T @ (3.0 * rng.normal(size=3)))
    lo, hi = np.full(6, 0.2), np.ones(6)
    x, lam = np.zeros(6), np.zeros(6)
    flag = solve_box_qp(h, f, lo, hi, x, lam, np.zeros(6, np.int32),
                        np.zeros(PROBLEM_WORDS, np.int64), np.zeros(RESULT_WORDS, np.int64))
    ref, _, ref_flag, _ = daqp.solve(h, f, np.zeros((0, 6)), hi, lo, np.zeros(6, np.int32))
    active = np.isclose(ref, lo) | np.isclose(ref, hi)
    return bool(flag == ref_flag == 1 and active.any() and np.allclose(x, ref, atol=1e-9))


AVAILABLE = _self_test()
