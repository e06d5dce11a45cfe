"""Heat diffusion on a changing scan: local operator updates and a low-rank (capacitance)
correction of the factorisation instead of a refactorisation.

The backward-Euler matrix ``A = M + tau C`` (Eq. 2.15) of the fast Laplacian changes only in
the rows of the *touched* points ``S`` (vertices of fan triangles that changed, added points)
after :meth:`heatfields.operators.incremental.FastLaplacianUpdater.update`. With ``U`` the
untouched points, ``A_UU`` equals the block of the base matrix ``A0`` (factorised once) and

    A_UU^{-1} r = (B r)_U - B_UW B_WW^{-1} (B r)_W,     B = A0^{-1},  W = base points not in U

(one base solve plus ``|W|`` precomputed columns ``B E_W``). The new system is solved through
the Schur complement on ``S``::

    (A_SS - A_SU A_UU^{-1} A_US) x_S = b_S - A_SU A_UU^{-1} b_U,   x_U = A_UU^{-1} (b_U - A_US x_S)

so an update costs ``|W| + |S|`` base solves and dense work ``O(N (|W| + |S|) + |S|^3)``
instead of a new sparse factorisation; beyond ``max_rank`` corrected rows it refactorises.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .._validation import as_finite_array, check_int, check_positive
from ..errors import InputError
from ..operators.incremental import FastLaplacianUpdater
from .factor import SPDFactor

__all__ = ["IncrementalHeatSolver"]


class IncrementalHeatSolver:
    """Backward-Euler heat solves ``(M + tau C) u = M u0`` on a point set that changes.

    Args:
        points: ``(N, 3)`` positions [m].
        tau: diffusion time [m^2]; or ``beta`` with ``tau = beta h^2`` (``h`` of the initial
            points; ``tau`` stays fixed through updates).
        n_neighbors, k_normals: as :class:`~heatfields.operators.incremental.FastLaplacianUpdater`.
        max_rank: refactorise instead of correcting when ``|W| + |S|`` would exceed it
            (default 64: measured, a correction of rank ~500 costs more than a refactorisation at 6k points).

    ``solve`` after any sequence of :meth:`update` calls equals
    ``HeatSolver(laplacian(PointCloud(points_now), method="fast"), tau).solve`` (tested to 1e-8).
    """

    def __init__(self, points, tau: float | None = None, *, beta: float | None = None, n_neighbors: int = 30,
                 k_normals: int = 16, max_rank: int | None = None):
        self.updater = FastLaplacianUpdater(points, n_neighbors=n_neighbors, k_normals=k_normals)
        if (tau is None) == (beta is None):
            raise InputError("give exactly one of tau (absolute, m^2) and beta (tau = beta * h**2)")
        h = self.updater.laplacian.h
        self.tau = check_positive(tau, "tau") if tau is not None else check_positive(beta, "beta") * h**2
        self.max_rank = None if max_rank is None else check_int(max_rank, "max_rank", minimum=0)
        self.n_refactorisations = 0
        self._refactor()

    @property
    def n(self) -> int:
        return self.updater.n

    @property
    def laplacian(self):
        return self.updater.laplacian

    @property
    def rank(self) -> int:
        """``|W| + |S|``: the size of the current low-rank correction (0 right after a factorisation)."""
        return 0 if self._W is None else int(self._W.size + self._S.size)

    def _matrix(self) -> sp.csr_matrix:
        return (self.updater.C * self.tau + sp.diags(self.updater.m)).tocsr()

    def _refactor(self) -> None:
        self._A = self._matrix()
        self._factor = SPDFactor(self._A)
        self._N0 = self.n
        self._base_of = np.arange(self.n)  # current index -> base index (-1: added since)
        self._dirty = np.zeros(self.n, dtype=bool)
        self._W = None
        self._S = np.zeros(0, dtype=np.int64)
        self.n_refactorisations += 1

    def update(self, remove=(), add=None):
        """Apply :meth:`FastLaplacianUpdater.update` and correct the solver; returns its
        :class:`~heatfields.operators.incremental.LaplacianUpdate`."""
        up = self.updater.update(remove=remove, add=add)
        dirty = np.concatenate([self._dirty[up.kept], np.ones(up.n_added, dtype=bool)])
        dirty[up.touched] = True
        base_of = np.concatenate([self._base_of[up.kept], -np.ones(up.n_added, dtype=np.int64)])
        limit = self.max_rank if self.max_rank is not None else 64
        S = np.flatnonzero(dirty)
        U = np.flatnonzero(~dirty)
        inU = np.zeros(self._N0, dtype=bool)
        inU[base_of[U]] = True
        W = np.flatnonzero(~inU)
        if W.size + S.size > limit:
            self._refactor()
            return up
        self._dirty, self._base_of = dirty, base_of
        A = self._matrix()
        self._A = A
        bU = base_of[U]
        # B E_W: |W| base solves, the columns of A0^{-1} on the changed base points
        E = np.zeros((self._N0, W.size))
        E[W, np.arange(W.size)] = 1.0
        Z = self._factor.solve(E) if W.size else E
        self._ZU = Z[bU]
        self._BWW = sla.cho_factor(Z[W]) if W.size else None
        self._U, self._bU, self._W, self._S = U, bU, W, S
        A_US = A[U][:, S].toarray()
        self._A_SU = A[S][:, U].tocsr()
        self._Y = self._solve_UU(A_US)
        schur = A[S][:, S].toarray() - self._A_SU @ self._Y
        self._schur = sla.cho_factor(schur) if S.size else None
        return up

    def _solve_UU(self, r: np.ndarray) -> np.ndarray:
        """``A_UU^{-1} r`` for ``r`` ``(|U|,)`` or ``(|U|, k)`` through the base factor."""
        full = np.zeros((self._N0,) + r.shape[1:])
        full[self._bU] = r
        y = self._factor.solve(full)
        out = y[self._bU]
        if self._W is not None and self._W.size:
            out = out - self._ZU @ sla.cho_solve(self._BWW, y[self._W])
        return out

    def _solve(self, b: np.ndarray) -> np.ndarray:
        if self._W is None:
            return self._factor.solve(b)
        U, S = self._U, self._S
        yb = self._solve_UU(b[U])
        x = np.empty_like(b)
        if S.size:
            xS = sla.cho_solve(self._schur, b[S] - self._A_SU @ yb)
            x[S] = xS
            x[U] = yb - self._Y @ xS
        else:
            x[U] = yb
        return x

    def solve(self, u0) -> np.ndarray:
        """Diffuse ``u0`` ``(N,)`` or ``(N, k)`` for time ``tau`` on the current points."""
        u = as_finite_array(u0, "u0")
        if u.ndim not in (1, 2) or u.shape[0] != self.n:
            raise InputError(f"u0 must have shape ({self.n},) or ({self.n}, k), got {u.shape}")
        m = self.updater.m if u.ndim == 1 else self.updater.m[:, None]
        return self._solve(np.ascontiguousarray(m * u))
