"""Compiled blending: the numba port of :func:`hipbi_ros.core.blending.blend_unchecked`
followed by :meth:`RobotModel.clip_acceleration`, for a temperature row per state.

Per state ``k``: ``A = sum_e beta_ke A_ke``, ``b = sum_e beta_ke b_ke``, then
:func:`~hipbi_ros.core.blending.solve_spd`'s steps (symmetrise, relative ridge, solve by LU
with partial pivoting as LAPACK's ``gesv``, zero action for a non-finite solution) and the
clip to ``a_max``. A zero pivot (which makes numpy raise ``LinAlgError`` and fall back to a
least-squares solve) is flagged in ``status`` for the caller to solve that state with the
numpy reference. The planner's ``log |det(A + 1e-9 I)|`` of the unsymmetrised blend comes from
a second LU, as ``np.linalg.slogdet`` computes it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hipbi_ros.core.fast import use_kernel_cache
from hipbi_ros.core.fast.experts import NQ

use_kernel_cache()  # before the first @njit: see hipbi_ros.core.fast


@njit(cache=True, fastmath=False, error_model="numpy")
def lu_inplace(M, perm):
    """LU with partial pivoting of the (n, n) ``M`` in place; False on a zero pivot."""
    n = M.shape[0]
    for i in range(n):
        perm[i] = i
    for c in range(n):
        piv = c
        best = abs(M[c, c])
        for r in range(c + 1, n):
            v = abs(M[r, c])
            if v > best:
                best = v
                piv = r
        if piv != c:
            for j in range(n):
                t = M[c, j]
                M[c, j] = M[piv, j]
                M[piv, j] = t
            t2 = perm[c]
            perm[c] = perm[piv]
            perm[piv] = t2
        d = M[c, c]
        if d == 0.0:
            return False
        for r in range(c + 1, n):
            m = M[r, c] / d
            M[r, c] = m
            if m != 0.0:
                for j in range(c + 1, n):
                    M[r, j] -= m * M[c, j]
    return True


@njit(cache=True, fastmath=False, error_model="numpy")
def lu_solve(M, perm, rhs, x):
    """Solve with the factors of :func:`lu_inplace`: ``x = M^-1 rhs``."""
    n = M.shape[0]
    for i in range(n):
        v = rhs[perm[i]]
        for j in range(i):
            v -= M[i, j] * x[j]
        x[i] = v
    for i in range(n - 1, -1, -1):
        v = x[i]
        for j in range(i + 1, n):
            v -= M[i, j] * x[j]
        x[i] = v / M[i, i]


@njit(cache=True, fastmath=False, error_model="numpy")
def blend_solve(A, b, beta, ridge, a_max, want_logdet, a_out, logdet, status, A_sum, b_sum):
    """Blend, solve and clip every state.

    Args:
        A, b: pull-backs (K, E, n, n), (K, E, n).
        beta: (K, E) temperatures (validated by the caller).
        ridge: relative ridge of the solve. a_max: (n,) acceleration limit.
        want_logdet: also fill ``logdet`` (K,).
        a_out: (K, n) output action, finite and within ``a_max``.
        logdet: (K,) output ``log |det(sum beta A + 1e-9 I)|`` (untouched unless asked).
        status: (K,) output, 1 where the solve met a zero pivot (``a_out`` then 0).
        A_sum, b_sum: (K, n, n), (K, n) outputs, the blended ``A`` and ``b``.
    """
    n = NQ
    blend_solve_ws(A, b, beta, ridge, a_max, want_logdet, a_out, logdet, status, A_sum, b_sum,
                   np.empty(n * n + n), np.empty(n, dtype=np.int64))


@njit(cache=True, fastmath=False, error_model="numpy")
def blend_solve_ws(A, b, beta, ridge, a_max, want_logdet, a_out, logdet, status, A_sum, b_sum,
                   ws, perm):
    """:func:`blend_solve` with its scratch in ``ws`` (n * n + n,) and ``perm`` (n,) int."""
    K, E = A.shape[0], A.shape[1]
    n = NQ
    M = ws[0:n * n].reshape((n, n))
    x = ws[n * n:n * n + n]
    for k in range(K):
        for i in range(n):
            for j in range(n):
                v = 0.0
                for e in range(E):
                    v += beta[k, e] * A[k, e, i, j]
                A_sum[k, i, j] = v
            v = 0.0
            for e in range(E):
                v += beta[k, e] * b[k, e, i]
            b_sum[k, i] = v
        if want_logdet:
            for i in range(n):
                for j in range(n):
                    M[i, j] = A_sum[k, i, j] + (1e-9 if i == j else 0.0)
            if lu_inplace(M, perm):
                ld = 0.0
                for i in range(n):
                    ld += math.log(abs(M[i, i]))
                logdet[k] = ld
            else:
                logdet[k] = -math.inf
        tr = 0.0
        for i in range(n):
            for j in range(n):
                M[i, j] = 0.5 * (A_sum[k, i, j] + A_sum[k, j, i])
            tr += M[i, i]
        scale = ridge * (tr / n if (math.isfinite(tr) and tr > 0) else 1.0)
        for i in range(n):
            M[i, i] = M[i, i] + scale
        status[k] = 0
        if not lu_inplace(M, perm):
            status[k] = 1
            for i in range(n):
                a_out[k, i] = 0.0
            continue
        lu_solve(M, perm, b_sum[k], x)
        finite = True
        for i in range(n):
            if not math.isfinite(x[i]):
                finite = False
        for i in range(n):
            v = x[i] if finite else 0.0
            # clip_acceleration: np.clip(a, -a_max, a_max).
            if v < -a_max[i]:
                v = -a_max[i]
            if v > a_max[i]:
                v = a_max[i]
            a_out[k, i] = v
