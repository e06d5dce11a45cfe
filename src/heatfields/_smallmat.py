"""Small dense kernels for compiled per-point loops (a 4 x 4 quaternion average, 6 x 6 surface
fits), where a LAPACK call per point costs more than the arithmetic.

Both are ``inline="always"`` numba functions. numba's cache checks only the source file of the
cached (calling) function, so after editing this file alone, touch the callers
(``fields/openscan.py``, ``fields/fastquery.py``, ``wos/surface_fit.py``) or clear their caches.
"""

from __future__ import annotations

import numpy as np

from ._numba import njit

__all__ = ["cholesky_solve_inplace", "jacobi_eigen_inplace"]


@njit(inline="always")
def cholesky_solve_inplace(G, r):
    """Solve ``G x = r`` for a symmetric positive definite ``G`` by Cholesky: only the lower
    triangle of ``G`` is read, ``G`` is overwritten by its factor and ``r`` by ``x`` (a
    non-positive pivot becomes 1e-300 instead of failing)."""
    n = G.shape[0]
    for a in range(n):
        for b in range(a + 1):
            acc = G[a, b]
            for c in range(b):
                acc -= G[a, c] * G[b, c]
            if a == b:
                G[a, a] = np.sqrt(acc) if acc > 0.0 else 1e-300
            else:
                G[a, b] = acc / G[b, b]
    for a in range(n):  # forward, then backward substitution
        acc = r[a]
        for c in range(a):
            acc -= G[a, c] * r[c]
        r[a] = acc / G[a, a]
    for a in range(n - 1, -1, -1):
        acc = r[a]
        for c in range(a + 1, n):
            acc -= G[c, a] * r[c]
        r[a] = acc / G[a, a]


@njit(inline="always")
def jacobi_eigen_inplace(A, V, vectors, max_sweeps, rel_tol):
    """Cyclic Jacobi rotations on the symmetric ``A`` (overwritten; its diagonal ends as the
    eigenvalues) until the squared off-diagonal mass is below ``rel_tol`` times the squared
    diagonal or after ``max_sweeps`` sweeps. With ``vectors`` the eigenvectors are accumulated
    in the columns of ``V`` (same size, overwritten); otherwise ``V`` is not touched."""
    n = A.shape[0]
    if vectors:
        for i in range(n):
            for j in range(n):
                V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(max_sweeps):
        off = 0.0
        diag = 0.0
        for p in range(n):
            diag += A[p, p] * A[p, p]
            for q in range(p + 1, n):
                off += A[p, q] * A[p, q]
        if off <= rel_tol * diag or off == 0.0:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # columns p, q
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):  # rows p, q
                    apk = A[p, k]
                    aqk = A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
                if vectors:
                    for k in range(n):
                        vkp = V[k, p]
                        vkq = V[k, q]
                        V[k, p] = c * vkp - s * vkq
                        V[k, q] = s * vkp + c * vkq
