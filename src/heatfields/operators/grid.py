"""Cell-centred finite-volume Laplacian of a regular grid with a zero-Neumann boundary."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .laplacian import Laplacian

__all__ = ["grid_laplacian"]


def grid_laplacian(grid) -> Laplacian:
    """Finite-volume Laplacian of a :class:`~heatfields.geometry.Grid` (cached in
    ``grid.operator_cache``).

    ``C = dx^(d-2) L_graph`` where ``L_graph`` is the graph Laplacian of the cell adjacency
    (face neighbours only); ``C`` is symmetric positive semi-definite, its rows sum to
    zero (so constants are in its kernel and ``sum(C u) = 0``: no flux leaves the domain),
    and ``M = dx^d I``. Then ``-M^{-1} C u`` is the 5-point (2D) / 7-point (3D) stencil
    ``(sum_nb u_nb - u_c) / dx^2`` over the neighbours that exist.
    """
    cache = grid.operator_cache
    if "laplacian" not in cache:
        shape, dim, dx = grid.shape, grid.dim, grid.dx
        mats = [_path_laplacian(n) for n in shape]
        eyes = [sp.identity(n, format="csr") for n in shape]
        L = None
        for ax in range(dim):
            factors = [mats[i] if i == ax else eyes[i] for i in range(dim)]
            term = factors[0]
            for f in factors[1:]:
                term = sp.kron(term, f, format="csr")
            L = term if L is None else L + term
        C = (L * dx ** (dim - 2)).tocsr()
        C.sort_indices()
        M = sp.identity(grid.n_cells, format="csr") * grid.cell_volume
        kind = "grid2d" if dim == 2 else "grid3d"
        cache["laplacian"] = Laplacian(C=C.tocsr(), M=M.tocsr(), kind=kind, h=dx)
    return cache["laplacian"]


def _path_laplacian(n: int) -> sp.csr_matrix:
    """Graph Laplacian of a path with ``n`` nodes (1D Neumann finite volumes, unit spacing)."""
    if n == 1:
        return sp.csr_matrix((1, 1))
    main = np.full(n, 2.0)
    main[0] = main[-1] = 1.0
    off = -np.ones(n - 1)
    return sp.diags([off, main, off], [-1, 0, 1], format="csr")
