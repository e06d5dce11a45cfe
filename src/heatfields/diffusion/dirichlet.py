"""Backward-Euler heat diffusion with Dirichlet values held at a set of points.

The thesis imposes oriented keypoints as Dirichlet boundary conditions of the diffusion
equation (App. B.1.3, Eq. B.3: ``v_i|_{dOmega} = g_i``). Discretely (Eq. 2.15 with heatfields'
PSD weak Laplacian ``C`` and lumped mass ``M``) one step ``(M + dt C) u = M u_prev`` is solved
with the rows of the fixed points ``K`` replaced by ``u_K = g``: partitioning the unknowns into
free ``F`` and fixed ``K``::

    (M + dt C)_FF u_F = (M u_prev)_F - dt C_FK g        (M is diagonal, so M_FK = 0)

The ``FF`` block is factorised once. As ``tau -> infinity`` (one step) the free values tend
to the discrete harmonic interpolation ``C_FF u_F = -C_FK g`` of the fixed values (Eq. 2.7).

The scalar orientation field of Ch. 6 does *not* use this: there the keypoints are initial
values (Eq. 6.2), chosen so that the full matrix keeps one prefactorisation (Sec. 6.2.2).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_index_array
from ..errors import InputError
from .factor import SPDFactor
from .heat import as_laplacian, step_times

__all__ = ["DirichletHeatSolver"]


class DirichletHeatSolver:
    """Heat diffusion ``(M + dt C) u = M u_prev`` (``n_steps`` steps, ``dt = tau / n_steps``)
    with ``u`` held at given values on the points ``fixed``.

    Args:
        laplacian: a :class:`~heatfields.operators.laplacian.Laplacian`, a ``(C, M)`` pair or a
            geometry.
        fixed: ``(K,)`` indices of the Dirichlet points (unique, at least one, not all).
        tau: total diffusion time [m^2]; exactly one of ``tau`` and ``beta``.
        beta: ``tau = beta * h**2`` (Eq. 6.3).
        n_steps: implicit sub-steps.
        backend: factorisation backend (see :class:`~heatfields.diffusion.SPDFactor`).

    Example:
        >>> s = DirichletHeatSolver(lap, fixed=[0, 99], beta=1000.0)   # doctest: +SKIP
        >>> u = s.solve([0.0, 1.0])          # (N,): u[0] == 0, u[99] == 1 exactly
    """

    def __init__(self, laplacian, fixed, tau: float | None = None, *, beta: float | None = None, n_steps: int = 1,
                 backend: str | None = None):
        self.L = as_laplacian(laplacian)
        n = self.L.n
        self.tau, self.beta, self.n_steps, self.dt = step_times(self.L.h, tau, beta, n_steps)
        K = as_index_array(fixed, n, "fixed")
        if np.unique(K).size != K.size:
            raise InputError("Dirichlet points must be distinct indices")
        if K.size == 0 or K.size >= n:
            raise InputError(f"need between 1 and {n - 1} Dirichlet points, got {K.size}")
        self.fixed = K
        mask = np.zeros(n, dtype=bool)
        mask[K] = True
        self.free = np.flatnonzero(~mask)
        C = self.L.C.tocsr()
        A = (self.L.M + self.dt * C).tocsr()
        self._C_FK = C[self.free][:, K].tocsr()
        self._mass_F = np.asarray(self.L.mass, dtype=np.float64)[self.free]
        self._factor = SPDFactor(A[self.free][:, self.free], backend=backend)

    @property
    def n(self) -> int:
        return self.L.n

    @property
    def backend(self) -> str:
        return self._factor.backend

    def solve(self, values, u0=None) -> np.ndarray:
        """Diffuse with ``u[fixed] = values`` held at every step.

        Args:
            values: ``(K,)`` or ``(K, k)`` Dirichlet values (k fields at once).
            u0: optional ``(N,)`` / ``(N, k)`` initial field on the free points (default zero;
                its entries at the fixed points are ignored).

        Returns:
            ``(N,)`` or ``(N, k)``: the field after time ``tau``, equal to ``values`` at ``fixed``.
        """
        g = as_finite_array(values, "values")
        if g.ndim not in (1, 2) or g.shape[0] != self.fixed.size:
            raise InputError(f"values must have shape ({self.fixed.size},) or ({self.fixed.size}, k), got {g.shape}")
        if u0 is None:
            uF = np.zeros((self.free.size,) + g.shape[1:])
        else:
            u = as_finite_array(u0, "u0")
            if u.shape != (self.n,) + g.shape[1:]:
                raise InputError(f"u0 must have shape {(self.n,) + g.shape[1:]}, got {u.shape}")
            uF = u[self.free]
        m = self._mass_F if g.ndim == 1 else self._mass_F[:, None]
        rhs_fixed = self.dt * (self._C_FK @ g)
        for _ in range(self.n_steps):
            uF = self._factor.solve(m * uF - rhs_fixed)
        out = np.empty((self.n,) + g.shape[1:])
        out[self.free] = uF
        out[self.fixed] = g
        return out

    __call__ = solve
