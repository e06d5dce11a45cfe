"""Surface gradient on point clouds by tangent-plane weighted least squares.

For point ``i`` with neighbours ``j`` and tangent basis ``(t1, t2)``, the tangent gradient
``g_i = t1 a + t2 b`` minimises ``sum_j w_ij ((u_j - u_i) - g . (p_j - p_i))^2`` with Gaussian
weights ``w_ij = exp(-|p_j - p_i|^2 / s_i^2)`` (``s_i`` the mean neighbour distance at
``i``). The solution is linear in ``u``, so the whole operator is one sparse matrix built
once; applying it costs one sparse product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._numba import HAVE_NUMBA, njit
from .._validation import as_finite_array

__all__ = ["SurfaceGradient", "surface_gradient_operator"]


@dataclass(frozen=True, eq=False)
class SurfaceGradient:
    """Sparse tangent gradient ``G`` of shape ``(3N, N)``: rows ``[x-comps; y-comps; z-comps]``.

    ``apply(u)`` gives ``(N, 3)`` tangent gradients; ``divergence(X)`` is the negative
    mass-weighted adjoint, ``div X = -M^{-1} G^T (m * X)``, so that
    ``sum_i m_i grad u_i . X_i = -sum_i m_i u_i (div X)_i`` holds exactly.
    """

    G: sp.csr_matrix
    n: int

    def apply(self, u) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        g = self.G @ u
        if u.ndim == 1:
            return np.ascontiguousarray(g.reshape(3, self.n).T)
        return np.moveaxis(g.reshape(3, self.n, *u.shape[1:]), 0, 1)

    __call__ = apply

    def weak_divergence(self, X, mass) -> np.ndarray:
        """``G^T (m * X)`` for ``X`` of shape ``(N, 3)``: the right-hand side of ``C phi = ...``
        in the weak form of ``Delta phi = div X`` (with ``C`` PSD)."""
        X = as_finite_array(X, "X", shape=(self.n, 3))
        mx = X * np.asarray(mass)[:, None]
        return self.G.T @ mx.T.reshape(-1)

    def divergence(self, X, mass) -> np.ndarray:
        return -self.weak_divergence(X, mass) / np.asarray(mass)


def surface_gradient_operator(cloud, k: int | None = None) -> SurfaceGradient:
    """The :class:`SurfaceGradient` of a :class:`~heatfields.PointCloud` (cached per ``k`` in
    ``cloud.operator_cache``).

    Args:
        cloud: the point cloud (its normals define the tangent planes).
        k: neighbours per point (default ``cloud.k``).
    """
    key = ("surface_gradient", cloud.k if k is None else int(k))
    cache = cloud.operator_cache
    if key not in cache:
        cache[key] = _build_gradient(cloud, k)
    return cache[key]


def _build_gradient(cloud, k: int | None) -> SurfaceGradient:
    P = cloud.points
    N = P.shape[0]
    if k is None or k == cloud.k:
        k = cloud.k
        dist, idx = cloud.knn
    else:
        dist, idx = cloud.query(P, k)
    idx = idx[:, 1:]
    dist = dist[:, 1:]
    F = cloud.frames
    if HAVE_NUMBA:
        kk = idx.shape[1]
        indices, data = gradient_rows_kernel(np.ascontiguousarray(P, dtype=np.float64),
                                             np.ascontiguousarray(F, dtype=np.float64),
                                             np.ascontiguousarray(idx, dtype=np.int64),
                                             np.ascontiguousarray(dist, dtype=np.float64))
        indptr = np.arange(0, 3 * N * (kk + 1) + 1, kk + 1)
        G = sp.csr_matrix((data, indices, indptr), shape=(3 * N, N))
        G.has_sorted_indices = True
        G.has_canonical_format = True
        return SurfaceGradient(G=G, n=N)
    return _gradient_numpy(P, F, idx, dist)


@njit
def gradient_rows_kernel(P, F, idx, dist):
    """Compiled rows of :func:`_gradient_numpy` (the same weights and closed-form 2 x 2 normal
    equations): ``(indices, data)`` of the ``3N`` rows of ``k + 1`` entries each (the ``k``
    neighbours and the centre), columns sorted, component-major (all x rows, then y, then z)."""
    N, kk = idx.shape
    m = kk + 1
    indices = np.empty(3 * N * m, dtype=np.int32)
    data = np.empty(3 * N * m)
    cols = np.empty(m, dtype=np.int64)
    perm = np.empty(m, dtype=np.int64)
    wa0 = np.empty(kk)
    wa1 = np.empty(kk)
    vals = np.empty((3, m))
    for i in range(N):
        s = 0.0
        for t in range(kk):
            s += dist[i, t]
        s2 = (s / kk) ** 2
        p = 0.0
        q = 0.0
        r = 0.0
        for t in range(kk):
            j = idx[i, t]
            d0 = P[j, 0] - P[i, 0]
            d1 = P[j, 1] - P[i, 1]
            d2 = P[j, 2] - P[i, 2]
            a0 = d0 * F[i, 0, 0] + d1 * F[i, 1, 0] + d2 * F[i, 2, 0]
            a1 = d0 * F[i, 0, 1] + d1 * F[i, 1, 1] + d2 * F[i, 2, 1]
            w = np.exp(-(dist[i, t] ** 2) / s2)
            wa0[t] = w * a0
            wa1[t] = w * a1
            p += wa0[t] * a0
            q += wa0[t] * a1
            r += wa1[t] * a1
        reg = 1e-10 * (p + r) + 1e-300
        p += reg
        r += reg
        det = p * r - q * q
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        for t in range(kk):
            b0 = (r * wa0[t] - q * wa1[t]) / det
            b1 = (p * wa1[t] - q * wa0[t]) / det
            for c in range(3):
                vals[c, t] = F[i, c, 0] * b0 + F[i, c, 1] * b1
            c0 += vals[0, t]
            c1 += vals[1, t]
            c2 += vals[2, t]
            cols[t] = idx[i, t]
        vals[0, kk] = -c0
        vals[1, kk] = -c1
        vals[2, kk] = -c2
        cols[kk] = i
        # the row's columns in increasing order (neighbours are distinct and differ from i)
        for t in range(m):
            perm[t] = t
        for t in range(1, m):
            x = perm[t]
            u = t - 1
            while u >= 0 and cols[perm[u]] > cols[x]:
                perm[u + 1] = perm[u]
                u -= 1
            perm[u + 1] = x
        for c in range(3):
            base = (c * N + i) * m
            for t in range(m):
                indices[base + t] = cols[perm[t]]
                data[base + t] = vals[c, perm[t]]
    return indices, data


def _gradient_numpy(P, F, idx, dist) -> SurfaceGradient:
    """The numpy twin of the compiled builder (scipy assembly)."""
    N = P.shape[0]
    t1, t2 = F[:, :, 0], F[:, :, 1]
    d = P[idx] - P[:, None, :]  # (N, k, 3)
    a = np.stack([np.einsum("nkj,nj->nk", d, t1), np.einsum("nkj,nj->nk", d, t2)], axis=2)  # (N, k, 2)
    s2 = np.mean(dist, axis=1, keepdims=True) ** 2
    w = np.exp(-(dist**2) / s2)  # (N, k)
    # normal equations A^T W A = [[p, q], [q, r]] solved in closed form (2x2 per point)
    wa0, wa1 = w * a[:, :, 0], w * a[:, :, 1]
    p = np.einsum("nk,nk->n", wa0, a[:, :, 0])
    q = np.einsum("nk,nk->n", wa0, a[:, :, 1])
    r = np.einsum("nk,nk->n", wa1, a[:, :, 1])
    # regularise nearly degenerate neighbourhoods (points on a line) relative to their scale
    reg = 1e-10 * (p + r) + 1e-300
    p, r = p + reg, r + reg
    det = p * r - q * q
    B0 = (r[:, None] * wa0 - q[:, None] * wa1) / det[:, None]  # (N, k)
    B1 = (p[:, None] * wa1 - q[:, None] * wa0) / det[:, None]
    coef = t1[:, :, None] * B0[:, None, :] + t2[:, :, None] * B1[:, None, :]  # (N, 3, k)
    kk = idx.shape[1]
    # one CSR assembly: row (c, i) holds its k neighbour weights and the centre weight -sum
    cols = np.concatenate([idx, np.arange(N)[:, None]], axis=1)  # (N, k+1)
    vals = np.concatenate([coef, -coef.sum(axis=2, keepdims=True)], axis=2)  # (N, 3, k+1)
    data = np.ascontiguousarray(np.moveaxis(vals, 1, 0)).reshape(-1)  # component-major rows
    indices = np.tile(cols.reshape(-1), 3)
    indptr = np.arange(0, 3 * N * (kk + 1) + 1, kk + 1)
    G = sp.csr_matrix((data, indices, indptr), shape=(3 * N, N))
    G.sum_duplicates()
    return SurfaceGradient(G=G, n=N)
