"""Point-cloud Laplacian (Sec. 2.3.1): ``robust_laplacian``'s tufted intrinsic Delaunay operator
(``method="robust"``, the reference) or the parallel local-Delaunay reimplementation of the same
construction without intrinsic flips (``method="fast"``, :mod:`heatfields.operators.fastlaplacian`)
or with them (``method="fast_idt"``)."""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from .._validation import check_int
from ..errors import GeometryError, HeatfieldsWarning, InputError
from .laplacian import Laplacian

__all__ = ["pointcloud_laplacian", "LAPLACIAN_METHODS", "DEFAULT_METHOD"]

LAPLACIAN_METHODS = ("robust", "fast", "fast_idt")
#: robust_laplacian stays the default reference: ``fast`` matches its sphere spectrum (first 16
#: eigenvalues within 1%, tested) but is not identical on non-manifold or noisy neighbourhoods.
DEFAULT_METHOD = "robust"


def pointcloud_laplacian(
    cloud, n_neighbors: int = 30, mollify_factor: float = 1e-5, method: str | None = None
) -> Laplacian:
    """Weak Laplacian ``C`` (PSD) and lumped mass ``M`` of a :class:`~heatfields.PointCloud`;
    cached in ``cloud.operator_cache`` per parameter set.

    Args:
        cloud: the point cloud.
        n_neighbors: neighbourhood of the local tangent-plane Delaunay triangulations.
        mollify_factor: edge-length shift relative to the mean edge length.
        method: ``"robust"`` (``robust_laplacian.point_cloud_laplacian``, tufted intrinsic
            Delaunay; the reference and default, see :data:`DEFAULT_METHOD`) or ``"fast"``
            (:mod:`heatfields.operators.fastlaplacian`: the same local Delaunay fans, triple
            cover and mollification, parallel, without the intrinsic flips; uses the cloud's
            normals as tangent planes) or ``"fast_idt"`` (the same fans with the intrinsic
            Delaunay flips of their tufted cover, as ``robust_laplacian``; not local, so the
            incremental updater keeps ``"fast"``).

    Warns (:class:`HeatfieldsWarning`) when the k-NN graph has several pieces; raises
    :class:`GeometryError` when the library fails or a point receives zero area.
    """
    method = DEFAULT_METHOD if method is None else method
    if method not in LAPLACIAN_METHODS:
        raise InputError(f"method must be one of {LAPLACIAN_METHODS}, got {method!r}")
    key = ("laplacian", int(n_neighbors), float(mollify_factor)) + (() if method == "robust" else (method,))
    cache = cloud.operator_cache
    if key not in cache:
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
        if method in ("fast", "fast_idt"):
            cache[key] = _fast(cloud, nn, float(mollify_factor), flips=method == "fast_idt")
            return cache[key]
        import robust_laplacian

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


def _fast(cloud, nn: int, mollify_factor: float, flips: bool = False) -> Laplacian:
    from .fastlaplacian import pointcloud_fans, triangle_soup_laplacian

    if not np.isfinite(mollify_factor) or mollify_factor < 0:
        raise InputError(f"mollify_factor must be finite and >= 0, got {mollify_factor!r}")
    P = cloud.points
    T = pointcloud_fans(cloud, nn)
    C, m = triangle_soup_laplacian(P, T, mollify_factor=mollify_factor, flips=flips)
    if np.any(m <= 0):
        bad = int(np.sum(m <= 0))
        raise GeometryError(f"{bad} points received zero area in the fast Laplacian (isolated or degenerate points)")
    return Laplacian(C=C, M=sp.diags(m).tocsr(), kind="pointcloud", h=cloud.h)
