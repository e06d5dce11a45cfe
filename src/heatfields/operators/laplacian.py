"""Discrete Laplacians: weak Laplacian ``C`` and lumped mass ``M`` (Sec. 2.3.1, Eq. 2.13).

Sign convention (stated once, used everywhere in heatfields): ``C`` is symmetric **positive
semi-definite**, ``u^T C u = int |grad u|^2 >= 0`` (the convention of ``robust_laplacian``),
so the Laplace-Beltrami operator is ``Delta = -M^{-1} C``. The thesis writes
``L = M^{-1} C_thesis`` with ``C_thesis = -C``; its backward-Euler step (Eq. 2.15)
``(M - tau C_thesis)^{-1} M u0`` is ``(M + tau C)^{-1} M u0`` here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InputError

__all__ = ["Laplacian", "laplacian", "check_laplacian"]


@dataclass(frozen=True, eq=False)
class Laplacian:
    """A discrete Laplacian pair. Unpacks as ``C, M = laplacian(geom)``.

    Attributes:
        C: ``(N, N)`` CSR weak Laplacian, symmetric positive semi-definite, rows sum to 0.
        M: ``(N, N)`` CSR diagonal lumped mass matrix [m^2 for surfaces, m^d for grids].
        kind: "pointcloud", "mesh", "grid2d" or "grid3d".
        h: characteristic spacing [m] (mean neighbour spacing, mean edge length, or cell size).
    """

    C: sp.csr_matrix
    M: sp.csr_matrix
    kind: str
    h: float

    @property
    def n(self) -> int:
        return self.C.shape[0]

    @property
    def mass(self) -> np.ndarray:
        """``(N,)`` diagonal of ``M``."""
        return self.M.diagonal()

    def __iter__(self):
        yield self.C
        yield self.M

    def apply(self, u: np.ndarray) -> np.ndarray:
        """Strong Laplace-Beltrami ``Delta u = -M^{-1} C u`` for ``u`` of shape ``(N,)`` or ``(N, k)``."""
        cu = self.C @ u
        m = self.mass
        return -(cu / (m[:, None] if cu.ndim == 2 else m))


def laplacian(geom, **kwargs) -> Laplacian:
    """Weak Laplacian and lumped mass of a point cloud, mesh or regular grid (the one dispatcher).

    Args:
        geom: a :class:`~heatfields.PointCloud` (:func:`~heatfields.operators.pointcloud.pointcloud_laplacian`),
            :class:`~heatfields.geometry.Mesh` (:func:`~heatfields.operators.mesh.mesh_laplacian`) or
            :class:`~heatfields.geometry.Grid` (:func:`~heatfields.operators.grid.grid_laplacian`).
        **kwargs: forwarded to the geometry-specific builder (e.g. ``n_neighbors`` and
            ``mollify_factor`` for point clouds, see ``robust_laplacian.point_cloud_laplacian``).

    Returns:
        :class:`Laplacian` with ``C`` positive semi-definite (see module docstring for the sign),
        cached in ``geom.operator_cache``.
    """
    from ..geometry import Grid, Mesh, PointCloud

    if isinstance(geom, PointCloud):
        from .pointcloud import pointcloud_laplacian

        return pointcloud_laplacian(geom, **kwargs)
    if isinstance(geom, Mesh):
        from .mesh import mesh_laplacian

        return mesh_laplacian(geom, **kwargs)
    if isinstance(geom, Grid):
        from .grid import grid_laplacian

        if kwargs:
            raise InputError(f"the grid Laplacian takes no options, got {sorted(kwargs)}")
        return grid_laplacian(geom)
    raise InputError(
        f"laplacian() takes a PointCloud, Mesh or Grid, got {type(geom).__name__}; "
        "wrap raw (N, 3) points with heatfields.PointCloud(points)"
    )


def check_laplacian(L) -> Laplacian:
    """``L`` as a :class:`Laplacian`: returned as is, or built from a ``(C, M)`` pair of square
    sparse matrices of the same size (``kind="custom"``, ``h = sqrt(mean(diag M))``)."""
    if isinstance(L, Laplacian):
        return L
    if isinstance(L, tuple) and len(L) == 2:
        C, M = L
        C = sp.csr_matrix(C)
        M = sp.csr_matrix(M)
        if C.shape != M.shape or C.shape[0] != C.shape[1]:
            raise InputError(f"C and M must be square of the same size, got {C.shape} and {M.shape}")
        d = M.diagonal()
        return Laplacian(C=C, M=M, kind="custom", h=float(np.sqrt(np.mean(d))) if d.size else 1.0)
    raise InputError(f"expected a Laplacian (from heatfields.laplacian) or a (C, M) pair, got {type(L).__name__}")
