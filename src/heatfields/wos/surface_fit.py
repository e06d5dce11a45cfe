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
    dist, idx = cloud.tree.query(P, k=k + 1)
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
