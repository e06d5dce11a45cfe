"""Triangle-mesh Laplacian by ``robust_laplacian.mesh_laplacian`` (intrinsic Delaunay, mollified)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import GeometryError, InputError
from .laplacian import Laplacian

__all__ = ["mesh_laplacian"]


def mesh_laplacian(mesh, mollify_factor: float = 1e-5) -> Laplacian:
    """Cotangent weak Laplacian ``C`` (PSD) and lumped mass ``M`` of a
    :class:`~heatfields.geometry.Mesh` (Sec. 2.3.1, Eq. 2.13).

    ``Delta u = -M^{-1} C u`` (see :mod:`heatfields.operators.laplacian` for the sign).
    Returns a :class:`~heatfields.operators.laplacian.Laplacian` with ``kind="mesh"`` and
    ``h`` the mean edge length; cached in ``mesh.operator_cache`` per ``mollify_factor``.
    Failures of the library (it asserts on some degenerate input) are raised as
    :class:`GeometryError`.
    """
    mf = float(mollify_factor)
    key = ("laplacian", mf)
    cache = mesh.operator_cache
    if key not in cache:
        import robust_laplacian

        if not np.isfinite(mf) or mf < 0:
            raise InputError(f"mollify_factor must be finite and >= 0, got {mollify_factor!r}")
        try:
            V = np.asarray(mesh.vertices, dtype=np.float64)
            C, M = robust_laplacian.mesh_laplacian(
                np.ascontiguousarray(V - V.mean(axis=0)),  # centred: see pointcloud_laplacian
                np.ascontiguousarray(mesh.faces, dtype=np.int64),
                mollify_factor=mf,
            )
        except Exception as exc:  # robust_laplacian asserts / raises on degenerate input
            raise GeometryError(
                f"robust_laplacian.mesh_laplacian failed on this mesh ({type(exc).__name__}: {exc}); "
                f"repairs so far: {mesh.repairs}"
            ) from exc
        C = sp.csr_matrix(C)
        M = sp.csr_matrix(M)
        if np.any(M.diagonal() <= 0):
            raise GeometryError(
                f"{int(np.sum(M.diagonal() <= 0))} vertices received zero mass in the mesh Laplacian "
                "(they belong only to zero-area faces); remove those faces"
            )
        cache[key] = Laplacian(C=C, M=M, kind="mesh", h=mesh.h)
    return cache[key]
