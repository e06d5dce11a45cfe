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
    """Build the :class:`SurfaceGradient` of a :class:`~heatfields.PointCloud`.

    Args:
        cloud: the point cloud (its normals define the tangent planes).
        k: neighbours per point (default ``cloud.k``).
    """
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
    t1, t2 = F[:, :, 0], F[:, :, 1]
    d = P[idx] - P[:, None, :]  # (N, k, 3)
    a = np.stack([np.einsum("nkj,nj->nk", d, t1), np.einsum("nkj,nj->nk", d, t2)], axis=2)  # (N, k, 2)
    s2 = np.mean(dist, axis=1, keepdims=True) ** 2
    w = np.exp(-(dist**2) / s2)  # (N, k)
    AtWA = np.einsum("nk,nka,nkb->nab", w, a, a)
    # regularise nearly degenerate neighbourhoods (points on a line) relative to their scale
    tr = np.trace(AtWA, axis1=1, axis2=2)
    AtWA = AtWA + (1e-10 * tr + 1e-300)[:, None, None] * np.eye(2)
    B = np.linalg.solve(AtWA, np.einsum("nk,nka->nak", w, a))  # (N, 2, k)
    coef = t1[:, :, None] * B[:, 0, None, :] + t2[:, :, None] * B[:, 1, None, :]  # (N, 3, k)
    kk = idx.shape[1]
    rows_c, cols_c, vals_c = [], [], []
    for c in range(3):
        r = np.repeat(np.arange(N), kk) + c * N
        rows_c += [r, np.arange(N) + c * N]
        cols_c += [idx.ravel(), np.arange(N)]
        vals_c += [coef[:, c, :].ravel(), -coef[:, c, :].sum(axis=1)]
    G = sp.csr_matrix(
        (np.concatenate(vals_c), (np.concatenate(rows_c), np.concatenate(cols_c))), shape=(3 * N, N)
    )
    G.sum_duplicates()
    return SurfaceGradient(G=G, n=N)
