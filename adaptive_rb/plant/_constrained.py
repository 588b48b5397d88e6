"""The accelerations of a plant with some joints held (stuck), by a dense solve on M or M⁻¹, as numba
kernels: Cholesky of M_FF, or the Schur complement of M⁻¹ above :data:`DENSE_MAX_JOINTS`.

Called by the compiled loop's stick resolution (:func:`adaptive_rb.plant._kernels.resolve_sticking`) and by
the numpy paths of :mod:`adaptive_rb.plant` and the batch. Re-exported by :mod:`adaptive_rb.plant._kernels`.
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import numba  # None without numba: these are then plain Python functions

__all__ = ["DENSE_MAX_JOINTS", "constrained_solve"]

#: Up to this many joints, held-joint steps solve M_FF by Cholesky (from ``crba``); above, they use
#: the Schur complement of M⁻¹ (``computeMinverse``): O(n²) instead of O(n_free³) a stuck step.
DENSE_MAX_JOINTS = 12


def _sym(M, i, j):
    """M[i, j] read from the upper triangle (what ``crba`` and ``computeMinverse`` fill)."""
    return M[i, j] if i <= j else M[j, i]


def _cholesky_solve(A, idx, b, out):
    """out[idx] = A[idx, idx]⁻¹ b (b indexed like idx) by Cholesky, A read from its upper triangle.

    Returns False (out is NaN) if A[idx, idx] is not positive definite."""
    m = idx.shape[0]
    C = np.zeros((m, m))  # lower factor
    ok = True
    for i in range(m):
        for j in range(i + 1):
            acc = _sym(A, idx[j], idx[i])
            for k in range(j):
                acc -= C[i, k] * C[j, k]
            if i == j:
                if not acc > 0.0:
                    ok = False
                    acc = np.nan
                C[i, i] = math.sqrt(acc)
            else:
                C[i, j] = acc / C[j, j]
    y = np.empty(m)
    for i in range(m):
        acc = b[i]
        for k in range(i):
            acc -= C[i, k] * y[k]
        y[i] = acc / C[i, i]
    for i in range(m - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, m):
            acc -= C[k, i] * out[idx[k]]
        out[idx[i]] = acc / C[i, i]
    return ok


def constrained_solve(M, rhs, free_idx, stuck_idx, a, hold, inverse):
    """The accelerations ``a`` and holding forces ``hold`` with the joints ``stuck_idx`` held.

    q̈_S = 0, q̈_F = M_FF⁻¹ rhs_F, f_S = rhs_S − M_SF q̈_F, with ``M`` the mass matrix
    (``inverse`` False: Cholesky of M_FF; one free joint is one division), or ``M`` = M⁻¹
    (``inverse`` True: x = M⁻¹ rhs, f_S = (M⁻¹)_SS⁻¹ x_S, q̈_F = x_F − (M⁻¹)_FS f_S, the same
    solution through the Schur complement). Either is read from its upper triangle;
    ``hold`` has one entry per stuck joint. Returns False if the block to factor is not
    positive definite.
    """
    nf, ns = free_idx.shape[0], stuck_idx.shape[0]
    for j in range(a.shape[0]):
        a[j] = 0.0
    if nf == 0:
        for i in range(ns):
            hold[i] = rhs[stuck_idx[i]]
        return True
    if inverse:
        n = a.shape[0]
        x = np.empty(n)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += _sym(M, i, j) * rhs[j]
            x[i] = acc
        xs = np.empty(ns)
        for i in range(ns):
            xs[i] = x[stuck_idx[i]]
        f = np.zeros(n)
        ok = _cholesky_solve(M, stuck_idx, xs, f)
        for i in range(ns):
            hold[i] = f[stuck_idx[i]]
        for m in range(nf):
            r = free_idx[m]
            acc = 0.0
            for i in range(ns):
                acc += _sym(M, r, stuck_idx[i]) * hold[i]
            a[r] = x[r] - acc
        return ok
    ok = True
    if nf == 1:
        f0 = free_idx[0]
        a[f0] = rhs[f0] / M[f0, f0]
    else:
        b = np.empty(nf)
        for i in range(nf):
            b[i] = rhs[free_idx[i]]
        ok = _cholesky_solve(M, free_idx, b, a)
    for i in range(ns):
        s = stuck_idx[i]
        acc = 0.0
        for m in range(nf):
            acc += _sym(M, s, free_idx[m]) * a[free_idx[m]]
        hold[i] = rhs[s] - acc
    return ok


if numba is not None:
    _jit = numba.njit(cache=True, nogil=True)
    _sym = numba.njit(cache=True, inline="always")(_sym)
    _cholesky_solve = _jit(_cholesky_solve)
    constrained_solve = _jit(constrained_solve)
