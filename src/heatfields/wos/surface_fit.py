r"""Local surface fits of a point cloud, so that walks can end much closer than the sample shell.

With only the samples, a walker must stop in a shell of width ``epsilon`` (2 h) around them
and take the nearest sample's value. That shell costs an ``O(epsilon)`` bias: a walker
stopped at depth ``d`` inside a unit sphere carrying ``z`` takes the value ``z / (1 - d)``
of the sample it projects to, not ``z`` (measured on a 3,000-point sphere, 100k walks:
+10% at 0.5 R, +17% at 1.3 R).

Near the cloud (nearest sample ``p`` closer than ``epsilon``), the walker instead measures
its distance to the tangent plane of ``p``: with ``v = y - p``, normal offset ``a = |v . n|``
and lateral offset ``l = |v - (v . n) n|``. The plane differs from the sampled surface near
``p`` by at most the **model error**::

    m(l) = c0 + c1 l + c2 l^2

fitted per sample from its ``k`` nearest neighbours (heights ``h_j`` above the plane at
tangent coordinates ``(x_j, y_j)``, least squares ``h = f + d x + e y + (A x^2 + 2 B x y +
C y^2) / 2``): ``c0 = |f| + max_j |residual_j|`` (offset and noise), ``c1 = |(d, e)|`` (tilt
of the PCA normal), ``c2 = kappa`` with ``kappa`` the largest absolute principal curvature
of the quadratic (twice the ``kappa l^2 / 2`` of the model: a safety factor for curvature
variation). The step radius is then ``max(d_s - delta, min(a - m(l), R - d_s))``: the sample
rule (``d_s`` the distance to ``p``, ``delta`` the covering radius) or the fit's distance
lower bound, kept inside the ball of radius ``R`` (the ``k``-th neighbour) about ``p`` where
the fit was made. The walk ends when ``a - m(l) < epsilon_fit`` (default ``0.1 h``), and
takes the data of ``p`` (callable data: at the walker's projection on the plane).

The fit applies only where the walker's foot lies within ``patch = covering radius`` of
``p`` laterally (every surface point has a sample that close); farther (past the rim of an
open scan, across a hole) the sample rule and shell remain. Samples whose model error is
large (edges, noise: ``m(patch) >= epsilon``) behave as before, so the fit degrades to the
sample shell where it cannot be trusted. Samples on the open boundary (Sec. 2.3.1) use the
fit too: their plane extends at most ``patch`` beyond the rim.
"""

from __future__ import annotations

import numpy as np

from .._numba import HAVE_NUMBA, njit, prange
from .._smallmat import cholesky_solve_inplace

__all__ = ["SurfaceFit", "fit_local_surfaces"]


class SurfaceFit:
    """Per-sample tangent-plane models of one cloud (see the module doc).

    Attributes:
        normals: ``(N, 3)`` unit normals (the cloud's).
        c0, c1, c2: ``(N,)`` model-error coefficients [m], [1], [1/m].
        reach: ``(N,)`` radius [m] of the neighbourhood each fit was made on.
        patch: lateral radius [m] within which a sample's plane is used.
        epsilon_fit: shell width [m] on the fitted plane.
    """

    def __init__(self, normals, c0, c1, c2, reach, patch: float, epsilon_fit: float):
        self.normals = np.ascontiguousarray(normals, dtype=np.float64)
        self.c0 = np.ascontiguousarray(c0, dtype=np.float64)
        self.c1 = np.ascontiguousarray(c1, dtype=np.float64)
        self.c2 = np.ascontiguousarray(c2, dtype=np.float64)
        self.reach = np.ascontiguousarray(reach, dtype=np.float64)
        self.patch = float(patch)
        self.epsilon_fit = float(epsilon_fit)

    def model_error(self, idx, lateral) -> np.ndarray:
        """``m(l)`` [m] for samples ``idx`` at lateral offsets ``lateral``."""
        return self.c0[idx] + self.c1[idx] * lateral + self.c2[idx] * lateral * lateral

    def fraction_usable(self, epsilon: float) -> float:
        """Fraction of samples whose model error at the patch radius stays below ``epsilon``."""
        m = self.c0 + self.c1 * self.patch + self.c2 * self.patch**2
        return float(np.mean(m + self.epsilon_fit < epsilon))

    def project(self, points: np.ndarray, idx: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Projection of walker positions ``pos`` ``(M, 3)`` on the planes of samples ``idx``
        (the sample itself where the foot lies beyond the patch)."""
        p = points[idx]
        n = self.normals[idx]
        v = pos - p
        s = np.einsum("ij,ij->i", v, n)
        foot = pos - s[:, None] * n
        lat2 = np.einsum("ij,ij->i", v, v) - s * s
        return np.where((lat2 <= self.patch**2)[:, None], foot, p)


def fit_local_surfaces(cloud, *, patch: float, epsilon_fit: float, k: int = 24) -> SurfaceFit:
    """Fit the per-sample models of ``cloud`` (a :class:`~heatfields.PointCloud`, whose
    oriented or unoriented normals are used; signs do not matter) on ``k`` neighbours."""
    P = np.asarray(cloud.points, dtype=np.float64)
    N = P.shape[0]
    k = int(min(k, N - 1))
    if cloud.has_normals:
        n = np.asarray(cloud.normals, dtype=np.float64)
    else:  # signs do not matter here: skip the orientation pass
        from ..geometry.pointcloud import pca_normals

        n = pca_normals(P, cloud.knn[1])
    dist, idx = cloud.neighbours(k + 1)  # shared with the fast Laplacian and the walker's lists
    if HAVE_NUMBA:  # the compiled twin of the numpy fit below (tested equal)
        c0, grad, kappa = (np.empty(N), np.empty(N), np.empty(N))
        _fit_rows_nb(P, np.ascontiguousarray(n), np.ascontiguousarray(idx), np.ascontiguousarray(dist[:, -1]),
                     c0, grad, kappa)
        return SurfaceFit(n, c0, grad, kappa, dist[:, -1], patch=patch, epsilon_fit=epsilon_fit)
    return _fit_numpy(P, n, dist, idx, patch, epsilon_fit)


def _fit_numpy(P, n, dist, idx, patch, epsilon_fit) -> SurfaceFit:
    """The numpy fit (reference of the compiled :func:`_fit_rows_nb`)."""
    N = P.shape[0]
    nb = P[idx[:, 1:]] - P[:, None, :]  # (N, k, 3)
    # tangent basis per sample
    ax = np.zeros_like(n)
    ax[np.arange(N), np.argmin(np.abs(n), axis=1)] = 1.0
    t1 = ax - np.einsum("ij,ij->i", ax, n)[:, None] * n
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    x = np.einsum("nkj,nj->nk", nb, t1)
    y = np.einsum("nkj,nj->nk", nb, t2)
    hgt = np.einsum("nkj,nj->nk", nb, n)
    # least squares h = f + d x + e y + A x^2 / 2 + B x y + C y^2 / 2, scaled for conditioning
    sc = np.maximum(dist[:, -1], 1e-300)[:, None]
    xs, ys = x / sc, y / sc
    A = np.stack([np.ones_like(xs), xs, ys, 0.5 * xs * xs, xs * ys, 0.5 * ys * ys], axis=2)  # (N, k, 6)
    AtA = np.einsum("nki,nkj->nij", A, A) + 1e-10 * np.eye(6)
    Atb = np.einsum("nki,nk->ni", A, hgt)
    coef = np.linalg.solve(AtA, Atb[..., None])[..., 0]
    resid = hgt - np.einsum("nki,ni->nk", A, coef)
    s = sc[:, 0]
    f = coef[:, 0]
    grad = np.hypot(coef[:, 1], coef[:, 2]) / s
    a, b, c = coef[:, 3] / s**2, coef[:, 4] / s**2, coef[:, 5] / s**2
    # largest |eigenvalue| of the Hessian [[a, b], [b, c]]
    kappa = 0.5 * np.abs(a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b)
    c0 = np.abs(f) + np.abs(resid).max(axis=1)
    return SurfaceFit(n, c0, grad, kappa, dist[:, -1], patch=patch, epsilon_fit=epsilon_fit)


@njit(parallel=True)
def _fit_rows_nb(P, n, idx, reach, c0, grad, kappa):
    """Compiled twin of :func:`_fit_numpy`: per sample the tangent basis, the scaled 6 x 6
    normal equations (regularised by 1e-10 like the numpy path), a Cholesky solve and the
    model-error coefficients."""
    N = P.shape[0]
    k = idx.shape[1] - 1
    for i in prange(N):
        n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
        a0, a1, a2 = abs(n0), abs(n1), abs(n2)
        ax = 0 if (a0 <= a1 and a0 <= a2) else (1 if a1 <= a2 else 2)
        e = np.zeros(3)
        e[ax] = 1.0
        dot = e[0] * n0 + e[1] * n1 + e[2] * n2
        u0, u1, u2 = e[0] - dot * n0, e[1] - dot * n1, e[2] - dot * n2
        un = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        u0, u1, u2 = u0 / un, u1 / un, u2 / un
        v0, v1, v2 = n1 * u2 - n2 * u1, n2 * u0 - n0 * u2, n0 * u1 - n1 * u0
        sc = max(reach[i], 1e-300)
        G = np.zeros((6, 6))
        r = np.zeros(6)
        xs = np.empty(k)
        ys = np.empty(k)
        hs = np.empty(k)
        row = np.empty(6)
        for t in range(k):
            j = idx[i, t + 1]
            d0, d1, d2 = P[j, 0] - P[i, 0], P[j, 1] - P[i, 1], P[j, 2] - P[i, 2]
            x = (d0 * u0 + d1 * u1 + d2 * u2) / sc
            y = (d0 * v0 + d1 * v1 + d2 * v2) / sc
            h = d0 * n0 + d1 * n1 + d2 * n2
            xs[t], ys[t], hs[t] = x, y, h
            row[0], row[1], row[2], row[3], row[4], row[5] = 1.0, x, y, 0.5 * x * x, x * y, 0.5 * y * y
            for a in range(6):
                r[a] += row[a] * h
                for b in range(a + 1):
                    G[a, b] += row[a] * row[b]
        for a in range(6):  # G + 1e-10 I, solved by Cholesky (lower triangle) in place
            G[a, a] += 1e-10
        cholesky_solve_inplace(G, r)
        mres = 0.0
        for t in range(k):
            x, y = xs[t], ys[t]
            res = abs(hs[t] - (r[0] + r[1] * x + r[2] * y + r[3] * 0.5 * x * x + r[4] * x * y + r[5] * 0.5 * y * y))
            if res > mres:
                mres = res
        c0[i] = abs(r[0]) + mres
        grad[i] = np.hypot(r[1], r[2]) / sc
        qa, qb, qc = r[3] / (sc * sc), r[4] / (sc * sc), r[5] / (sc * sc)
        kappa[i] = 0.5 * abs(qa + qc) + np.sqrt(0.25 * (qa - qc) ** 2 + qb * qb)
