"""Point-cloud Laplacian by ``robust_laplacian`` (tufted intrinsic Delaunay; Sec. 2.3.1)."""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from .._validation import check_int
from ..errors import GeometryError, HeatfieldsWarning
from .laplacian import Laplacian

__all__ = ["pointcloud_laplacian"]


def pointcloud_laplacian(cloud, n_neighbors: int = 30, mollify_factor: float = 1e-5) -> Laplacian:
    """Weak Laplacian ``C`` (PSD) and lumped mass ``M`` of a :class:`~heatfields.PointCloud` by
    ``robust_laplacian.point_cloud_laplacian``; cached in ``cloud.operator_cache`` per parameter set.

    Warns (:class:`HeatfieldsWarning`) when the k-NN graph has several pieces; raises
    :class:`GeometryError` when the library fails or a point receives zero area.
    """
    key = ("laplacian", int(n_neighbors), float(mollify_factor))
    cache = cloud.operator_cache
    if key not in cache:
        import robust_laplacian

        nn = check_int(n_neighbors, "n_neighbors", minimum=3)
        if cloud.n_points <= nn:
            raise GeometryError(
                f"the point-cloud Laplacian uses n_neighbors={nn} but the cloud has {cloud.n_points} points; "
                "pass a smaller n_neighbors"
            )
        n_comp, labels = cloud.components
        if n_comp > 1:
            sizes = np.bincount(labels)
            warnings.warn(
                f"the point cloud has {n_comp} disconnected pieces (sizes {sorted(sizes.tolist(), reverse=True)[:5]}); "
                "diffusion will not cross between them",
                HeatfieldsWarning,
                stacklevel=3,
            )
        P = cloud.points
        try:
            # robust_laplacian is not translation invariant (measured: a 0.3 m shift of a
            # 10 cm object changed entries of C by up to 55%); centring restores invariance
            centred = np.ascontiguousarray(P - P.mean(axis=0))
            C, M = robust_laplacian.point_cloud_laplacian(centred, mollify_factor=mollify_factor, n_neighbors=nn)
        except Exception as exc:  # robust_laplacian asserts on degenerate input
            raise GeometryError(f"robust_laplacian failed on this cloud ({type(exc).__name__}: {exc})") from exc
        C = sp.csr_matrix(C)
        M = sp.csr_matrix(M)
        if np.any(M.diagonal() <= 0):
            bad = int(np.sum(M.diagonal() <= 0))
            raise GeometryError(f"{bad} points received zero area in the Laplacian (isolated or degenerate points)")
        cache[key] = Laplacian(C=C, M=M, kind="pointcloud", h=cloud.h)
    return cache[key]
