"""Spectral basis of a discrete Laplacian and the heat kernel (Eq. 2.17, 4.15-4.25).

The generalized eigenproblem ``C phi = lam M phi`` (``C`` PSD, so ``0 = lam_0 <= lam_1 <= ...``)
gives M-orthonormal eigenvectors ``Phi^T M Phi = I``. The thesis writes the Laplacian's
eigenvalues as ``lambda_i <= 0`` and the kernel as ``sum exp(lambda_i tau) ...``; here the
eigenvalues are stored non-negative and

    K_tau(x_i, x_j) = sum_l exp(-lam_l tau) phi_l(x_i) phi_l(x_j)          (Eq. 2.17)

    u_tau = Phi diag(exp(-lam tau)) Phi^T M u_0                             (spectral diffusion)

Truncating at ``k`` pairs keeps the smooth part; the error is ``O(exp(-lam_k tau))``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from .._validation import as_finite_array, as_index_array, as_rng, check_int, check_positive
from ..errors import GeometryError, InputError, RenamedArgumentError, SolverError
from .factor import SPDFactor
from .heat import as_laplacian

__all__ = ["SpectralBasis"]


class SpectralBasis:
    """The first ``k`` generalized eigenpairs of a Laplacian, M-orthonormal.

    Args:
        laplacian: a Laplacian, ``(C, M)`` pair or geometry.
        k: number of eigenpairs (``1 <= k <= N - 2``).
        rng: seed or ``numpy.random.Generator`` of the starting vector of the eigen-solver
            (default 0: a fixed start, so the same geometry gives the same basis).

    Attributes:
        eigenvalues: ``(k,)`` ascending, ``>= 0`` [1/m^2].
        eigenvectors: ``(N, k)`` with ``Phi^T M Phi = I``; each sign fixed so that the
            largest-magnitude entry is positive (deterministic).
        mass: ``(N,)`` lumped mass.
    """

    def __init__(self, laplacian, k: int, *, rng=0, seed=None):
        if seed is not None:
            raise RenamedArgumentError(f"SpectralBasis(seed=...) was renamed rng (an int seed or a Generator); pass rng={seed!r}")
        gen = as_rng(rng)
        self.L = as_laplacian(laplacian)
        N = self.L.n
        if N < 3:
            raise GeometryError(f"a spectral basis needs at least 3 points, got {N}")
        self.k = check_int(k, "k", minimum=1)
        if self.k > N - 2:
            raise InputError(
                f"k={self.k} eigenpairs requested but a {N}-point geometry allows at most {N - 2}; "
                "request fewer eigenpairs"
            )
        C, M = self.L.C, self.L.M
        m = self.L.mass
        scale = float(np.mean(C.diagonal() / m))
        sigma = -1e-6 * scale  # shift-invert just below 0: C - sigma M is SPD
        factor = SPDFactor((C - sigma * M).tocsr())
        OPinv = spla.LinearOperator((N, N), matvec=factor.solve, dtype=np.float64)
        v0 = gen.standard_normal(N)
        try:
            lam, phi = spla.eigsh(C, k=self.k, M=M, sigma=sigma, which="LM", OPinv=OPinv, v0=v0)
        except Exception as exc:
            raise SolverError(f"eigen-solver failed for k={self.k}: {exc}") from exc
        order = np.argsort(lam)
        lam = np.maximum(lam[order], 0.0)
        phi = phi[:, order]
        # M-orthonormalise once more (eigsh returns M-orthonormal vectors up to round-off)
        G = phi.T @ (m[:, None] * phi)
        Lc = np.linalg.cholesky(G)
        phi = np.linalg.solve(Lc, phi.T).T
        imax = np.argmax(np.abs(phi), axis=0)
        phi *= np.sign(phi[imax, np.arange(self.k)])[None, :]
        phi = np.ascontiguousarray(phi)
        lam.setflags(write=False)
        phi.setflags(write=False)
        self.eigenvalues = lam
        self.eigenvectors = phi
        self.mass = m

    @property
    def n(self) -> int:
        return self.eigenvectors.shape[0]

    def _field(self, u, name="u") -> np.ndarray:
        u = as_finite_array(u, name)
        if u.ndim not in (1, 2) or u.shape[0] != self.n:
            raise InputError(f"{name} must have shape ({self.n},) or ({self.n}, b), got {u.shape}")
        return u

    def project(self, u) -> np.ndarray:
        """Spectral coefficients ``Phi^T M u``: ``(k,)`` or ``(k, b)``."""
        u = self._field(u)
        mu = self.mass * u if u.ndim == 1 else self.mass[:, None] * u
        return self.eigenvectors.T @ mu

    def reconstruct(self, coeffs) -> np.ndarray:
        """Field ``Phi c`` from coefficients ``(k,)`` or ``(k, b)``."""
        return self.eigenvectors @ np.asarray(coeffs, dtype=np.float64)

    def decay(self, tau: float) -> np.ndarray:
        """``(k,)`` factors ``exp(-lam tau)``."""
        return np.exp(-self.eigenvalues * check_positive(tau, "tau"))

    def diffuse(self, u0, tau: float) -> np.ndarray:
        """Exact (within the truncated basis) heat flow ``Phi e^{-lam tau} Phi^T M u0``."""
        c = self.project(u0)
        d = self.decay(tau)
        return self.reconstruct(c * (d if c.ndim == 1 else d[:, None]))

    def heat_kernel(self, tau: float, rows=None, cols=None) -> np.ndarray:
        """Heat kernel ``K_tau[rows][:, cols]`` (Eq. 2.17); all points when ``None``.

        Values are densities [1/m^2]: ``sum_j K_ij m_j ~= 1`` for a full basis.
        """
        d = self.decay(tau)
        Pr = self.eigenvectors if rows is None else self.eigenvectors[as_index_array(rows, self.n, "rows")]
        Pc = self.eigenvectors if cols is None else self.eigenvectors[as_index_array(cols, self.n, "cols")]
        return (Pr * d[None, :]) @ Pc.T

    def varadhan_distance(self, tau: float, sources, targets=None) -> np.ndarray:
        """Distance estimate from Varadhan's formula (Eq. 2.19), with the 2-D Gaussian prefactor:

            d(x, y) ~= sqrt(-4 tau log(4 pi tau K_tau(x, y)))

        Valid for small ``tau`` (relative to curvature and feature size) *and* enough eigenpairs
        to resolve it (``lam_k tau >> 1``); kernel values <= 0 from truncation are clipped.
        Returns ``(len(sources), len(targets))``.
        """
        tau = check_positive(tau, "tau")
        K = self.heat_kernel(tau, rows=sources, cols=targets)
        x = np.clip(4.0 * np.pi * tau * K, 1e-300, 1.0)
        return np.sqrt(-4.0 * tau * np.log(x))
