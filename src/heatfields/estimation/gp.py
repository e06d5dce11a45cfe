"""Heat-kernel Gaussian process on a point cloud (thesis Sec. 4.2.1, 4.3.1, Eq. 4.4-4.17, App. A).

The kernel is the cloud's truncated heat kernel, normalised so that its mass-weighted mean
prior variance is ``sigma^2`` (Eq. 4.16-4.17)::

    k(i, j) = sigma^2 / C_inf * sum_l exp(-l^2 lam_l / 2) phi_l(i) phi_l(j),
    C_inf   = sum_i k~(i, i) M_ii / sum_i M_ii      (k~: the sum without sigma^2 / C_inf)

with ``(lam_l, phi_l)`` the first ``n_eigs`` M-orthonormal eigenpairs of the cloud Laplacian
(``C`` PSD, ``lam >= 0``; :class:`~heatfields.diffusion.spectral.SpectralBasis`) and ``l`` the
lengthscale [m] (the thesis writes ``kappa`` and ``t``). The kernel depends only on the
intrinsic geometry, so a rigid motion (or an isometric bending) of the cloud leaves it unchanged.

Observations ``y = f(x) + eps``, ``eps ~ N(0, sigma_n^2)``, are attached to the cloud point
nearest the contact (as in the thesis); the posterior (Eq. 4.10-4.12) is kept for **all** cloud
points and updated in batches:

* ``form="table"`` (moderate N): the ``N x N`` kernel table is precomputed once; a batch of
  ``b`` samples onto ``n`` extends the Cholesky factor of ``K_XX + sigma_n^2 I`` and the rows of
  ``V = L^-1 K_X*``, costing ``O(b n N)``; memory ``O(N^2 + n N)``.
* ``form="lowrank"`` (large N): the kernel is ``F F^T`` with ``F = Phi sqrt(w)`` (``N x n_eigs``),
  so the posterior is the weight-space one, ``w | y ~ N(Sigma F_X^T (y - m)/sigma_n^2, Sigma)``,
  ``Sigma = (I + F_X^T F_X / sigma_n^2)^-1``; a batch costs ``O(b N n_eigs + n_eigs^3)``
  whatever the number of samples; memory ``O(N n_eigs)``.

Both give the same posterior (the same finite-rank kernel). The prior mean is either a
constant or, as in Table A.2, ``m = k_min + mean_offset * k_min`` with ``k_min`` the smallest
value registered so far (``prior_mean="min_offset"``); it is re-evaluated at every batch, which
both forms support exactly by carrying the posterior terms of ``y`` and of ``1`` separately.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla

from .._validation import as_finite_array, as_index_array, check_int, check_nonnegative, check_positive
from ..ergodic.surface.base import array_readout
from ..errors import InputError, SolverError
from ..operators import laplacian

__all__ = ["HeatKernelGP", "DenseBasis", "heat_kernel_features", "kernel_truncation_error",
           "expected_information_density", "rmse"]


class DenseBasis:
    """All ``N`` generalized eigenpairs ``C phi = lam M phi`` of a cloud Laplacian (dense solve).

    The truncated :class:`~heatfields.diffusion.spectral.SpectralBasis` drops the modes above
    ``n_eigs``; for a GP at a lengthscale the basis does not resolve, the finite-rank kernel
    couples distant points (a weight-space model: data on one inclusion moves all the
    weights, and with them the map centimetres away). With every mode the kernel is the
    discrete heat kernel itself, ``Phi exp(-l^2 Lam / 2) Phi^T = exp(-l^2 M^-1 C / 2) M^-1``,
    which decays like ``exp(-d^2 / (2 l^2))`` away from a point.

    Cost: ``O(N^3)`` time and ``O(N^2)`` memory once (about 1 s for 3,000 points); use the GP's
    ``form="table"`` with it. Attributes as :class:`SpectralBasis` (``eigenvalues`` ``(N,)``,
    ``eigenvectors`` ``(N, N)`` M-orthonormal, ``mass``, ``n``, ``k``).
    """

    def __init__(self, laplacian_or_cloud):
        from ..geometry.pointcloud import PointCloud

        L = laplacian(laplacian_or_cloud) if isinstance(laplacian_or_cloud, PointCloud) else laplacian_or_cloud
        C = L.C.toarray() if hasattr(L.C, "toarray") else np.asarray(L.C)
        m = np.asarray(L.mass, dtype=float)
        if np.any(m <= 0):
            raise InputError("DenseBasis needs positive point areas (lumped mass)")
        # symmetric form: M^-1/2 C M^-1/2 psi = lam psi, phi = M^-1/2 psi (M-orthonormal)
        r = 1.0 / np.sqrt(m)
        try:
            lam, psi = np.linalg.eigh(r[:, None] * C * r[None, :])
        except np.linalg.LinAlgError as exc:  # pragma: no cover - symmetric input
            raise SolverError(f"dense eigen-solve failed: {exc}") from exc
        self.eigenvalues = np.maximum(lam, 0.0)
        self.eigenvectors = np.ascontiguousarray(r[:, None] * psi)
        self.mass = m
        self.k = self.eigenvalues.size

    @property
    def n(self) -> int:
        return self.eigenvectors.shape[0]


def kernel_truncation_error(basis, dense: DenseBasis, lengthscale: float, *, cloud=None,
                            far: float = 3.0) -> dict:
    """Truncation error of the ``basis.k``-mode heat kernel against the full one (Eq. 4.16-4.17).

    Both kernels normalised to unit mass-weighted prior variance. Returns ``{"max_abs":
    max |k_trunc - k_full|, "rel_fro": ||K_trunc - K_full||_F / ||K_full||_F, "far_max":
    max |k_trunc(i, j)| over pairs farther apart than ``far`` lengthscales (``cloud`` needed;
    the full kernel there is about exp(-far^2 / 2)), "far_full": the same for the full kernel,
    "weight_last": exp(-l^2 lam_k / 2)}``. ``O(N^2 k)``.
    """
    Ft, _ = heat_kernel_features(basis, lengthscale)
    Ff, _ = heat_kernel_features(dense, lengthscale)
    Kt, Kf = Ft @ Ft.T, Ff @ Ff.T
    D = Kt - Kf
    out = {"max_abs": float(np.abs(D).max()), "rel_fro": float(np.linalg.norm(D) / np.linalg.norm(Kf)),
           "weight_last": float(np.exp(-0.5 * lengthscale**2 * float(basis.eigenvalues[-1]))),
           "n_eigs": int(basis.k), "n_points": int(basis.n)}
    if cloud is not None:
        P = np.asarray(cloud.points)
        d2 = np.sum((P[:, None, :] - P[None, :, :]) ** 2, axis=-1)
        mask = d2 > (far * lengthscale) ** 2
        out["far_max"] = float(np.abs(Kt[mask]).max()) if mask.any() else 0.0
        out["far_full"] = float(np.abs(Kf[mask]).max()) if mask.any() else 0.0
    return out


def heat_kernel_features(basis, lengthscale: float, signal_variance: float = 1.0) -> tuple[np.ndarray, float]:
    """Features ``F`` ``(N, n_eigs)`` with ``k = F F^T`` (Eq. 4.17) and the constant ``C_inf``.

    Args:
        basis: a :class:`~heatfields.diffusion.spectral.SpectralBasis`.
        lengthscale: ``l`` [m]; the spectral weights are ``exp(-l^2 lam / 2)``.
        signal_variance: ``sigma^2``.
    """
    ell = check_positive(lengthscale, "lengthscale")
    s2 = check_positive(signal_variance, "signal_variance")
    w = np.exp(-0.5 * ell * ell * np.asarray(basis.eigenvalues))
    Phi = np.asarray(basis.eigenvectors)
    m = np.asarray(basis.mass)
    diag = (Phi * Phi) @ w
    c_inf = float(np.sum(diag * m) / np.sum(m))
    if not np.isfinite(c_inf) or c_inf <= 0:
        raise SolverError(f"heat-kernel normalisation C_inf={c_inf!r} is not positive")
    F = Phi * np.sqrt(w * s2 / c_inf)[None, :]
    return np.ascontiguousarray(F), c_inf


def expected_information_density(mean, uncertainty, alpha: float, *, mass=None) -> np.ndarray:
    """Expected information density target (Eq. 4.31)::

        q_i = alpha max(mu_i - mean(mu), 0) / sum_j max(mu_j - mean(mu), 0)
              + (1 - alpha) sigma_i / sum_j sigma_j

    Args:
        mean: ``(N,)`` posterior mean ``mu``.
        uncertainty: ``(N,)`` posterior standard deviation ``sigma`` (pass ``sqrt(variance)``;
            the thesis calls it the variance but writes ``sigma``).
        alpha: exploitation weight in [0, 1] (0: pure uncertainty, 1: pure high-mean regions).
        mass: optional ``(N,)`` point areas: the mean ``mean(mu)`` is then area-weighted.

    Returns ``(N,)`` non-negative weights summing to 1. A term whose normaliser is zero (flat
    mean, zero uncertainty) is dropped and the other renormalised; if both are, uniform.
    """
    mu = as_finite_array(mean, "mean")
    sd = as_finite_array(uncertainty, "uncertainty", shape=mu.shape)
    a = check_nonnegative(alpha, "alpha")
    if a > 1:
        raise InputError(f"alpha must lie in [0, 1], got {alpha!r}")
    if np.any(sd < 0):
        raise InputError("uncertainty (posterior standard deviation) must be >= 0")
    mbar = float(np.mean(mu)) if mass is None else float(np.average(mu, weights=as_finite_array(mass, "mass", shape=mu.shape)))
    ex = np.maximum(mu - mbar, 0.0)
    sex, ssd = float(ex.sum()), float(sd.sum())
    if sex <= 0 and ssd <= 0:
        return np.full(mu.shape, 1.0 / mu.size)
    if sex <= 0:
        return sd / ssd
    if ssd <= 0:
        return ex / sex
    return a * ex / sex + (1.0 - a) * sd / ssd


def rmse(estimate, truth) -> float:
    """Root-mean-square error over the cloud points, ``sqrt(|q_t - q_GT|^2 / N)`` (Eq. 4.32)."""
    e = as_finite_array(estimate, "estimate")
    t = as_finite_array(truth, "truth", shape=e.shape)
    return float(np.sqrt(np.mean((e - t) ** 2)))


class HeatKernelGP:
    """Gaussian process with the heat kernel of a point cloud, batch-updated (module docstring).

    Args:
        basis: a :class:`~heatfields.diffusion.spectral.SpectralBasis` of the cloud (or a
            ``PointCloud``, for which ``n_eigs`` pairs are computed).
        lengthscale: ``l`` [m] (Table A.2: 0.005 m, the indenter diameter).
        signal_variance: ``sigma^2`` of the normalised kernel (Table A.2: 1).
        noise_variance: observation noise ``sigma_n^2`` (> 0) in squared units of ``y``.
        prior_mean: a number, or "min_offset" (Table A.2: ``k_min + mean_offset * k_min``,
            ``k_min`` the smallest registered value; 0 before any data).
        mean_offset: the relative offset of "min_offset" (Table A.2: 0.1).
        form: "table", "lowrank" or "auto" (table when ``N <= table_max_points``).
        table_max_points: largest N for the automatic table form (its memory is ``8 N^2`` bytes).
        cloud: the cloud, for :meth:`add_points` (nearest-point lookup); taken from ``basis``
            when a PointCloud is given.
        n_eigs: eigenpairs when ``basis`` is a cloud, or "all" for the full kernel
            (:class:`DenseBasis`; then ``form="auto"`` gives the table).

    The posterior mean and variance at all points are available after each :meth:`add` as
    :attr:`mean` and :attr:`variance` (``(N,)``).
    """

    def __init__(self, basis, *, lengthscale: float = 0.005, signal_variance: float = 1.0,
                 noise_variance: float = 1e-2, prior_mean="min_offset", mean_offset: float = 0.1,
                 form: str = "auto", table_max_points: int = 4000, cloud=None, n_eigs: int = 200):
        from ..diffusion.spectral import SpectralBasis
        from ..geometry.pointcloud import PointCloud

        if isinstance(basis, PointCloud):
            cloud = basis if cloud is None else cloud
            if isinstance(n_eigs, str):
                if n_eigs != "all":
                    raise InputError(f"n_eigs must be a positive int or 'all', got {n_eigs!r}")
                basis = DenseBasis(laplacian(basis))
            else:
                basis = SpectralBasis(laplacian(basis), check_int(n_eigs, "n_eigs", minimum=1))
        if not isinstance(basis, (SpectralBasis, DenseBasis)):
            raise InputError(f"basis must be a SpectralBasis, DenseBasis or a PointCloud, got {type(basis).__name__}")
        self.basis = basis
        self.cloud = cloud
        if cloud is not None and cloud.n_points != basis.n:
            raise InputError(f"cloud has {cloud.n_points} points but the basis {basis.n}")
        self.n = basis.n
        self.lengthscale = check_positive(lengthscale, "lengthscale")
        self.signal_variance = check_positive(signal_variance, "signal_variance")
        self.noise_variance = check_positive(noise_variance, "noise_variance")
        self.mean_offset = check_nonnegative(mean_offset, "mean_offset")
        if isinstance(prior_mean, str):
            if prior_mean != "min_offset":
                raise InputError(f"prior_mean must be a number or 'min_offset', got {prior_mean!r}")
            self._fixed_mean = None
        else:
            self._fixed_mean = float(as_finite_array(prior_mean, "prior_mean", shape=()))
        if form not in ("auto", "table", "lowrank"):
            raise InputError(f"form must be 'auto', 'table' or 'lowrank', got {form!r}")
        tmax = check_int(table_max_points, "table_max_points", minimum=0)
        self.form = ("table" if self.n <= tmax else "lowrank") if form == "auto" else form
        self._F, self.c_inf = heat_kernel_features(basis, self.lengthscale, self.signal_variance)
        #: truncation indicator: weight of the highest kept mode, exp(-l^2 lam_max / 2)
        self.truncation = float(np.exp(-0.5 * self.lengthscale**2 * float(basis.eigenvalues[-1])))
        self._prior_var = np.einsum("ij,ij->i", self._F, self._F)
        self._table: Any = self._F @ self._F.T if self.form == "table" else None
        self.reset()

    # ------------------------------------------------------------------ kernel
    def kernel(self, rows=None, cols=None) -> np.ndarray:
        """Kernel block ``k(rows, cols)`` (all points when ``None``)."""
        r = slice(None) if rows is None else as_index_array(rows, self.n, "rows")
        c = slice(None) if cols is None else as_index_array(cols, self.n, "cols")
        if self._table is not None:
            return self._table[r][:, c]
        return self._F[r] @ self._F[c].T

    @property
    def prior_variance(self) -> np.ndarray:
        """``(N,)`` prior variance ``k(i, i)`` (mass-weighted mean = ``signal_variance``)."""
        return self._prior_var.copy()

    # ------------------------------------------------------------------ data
    def reset(self) -> None:
        """Forget all observations."""
        self._X = np.zeros(0, dtype=np.int64)
        self._y = np.zeros(0)
        self._var = self._prior_var.copy()
        self._ay = np.zeros(self.n)  # posterior term of y:   K_*X A^-1 y
        self._a1 = np.zeros(self.n)  # posterior term of 1:   K_*X A^-1 1
        if self.form == "table":
            self._L = np.zeros((0, 0))
            self._V = np.zeros((0, self.n))
            self._zy = np.zeros(0)
            self._z1 = np.zeros(0)
        else:
            k = self._F.shape[1]
            self._P = np.eye(k)  # precision of the weights: I + F_X^T F_X / sigma_n^2
            self._Sigma = np.eye(k)
            self._ry = np.zeros(k)  # F_X^T y / sigma_n^2
            self._r1 = np.zeros(k)  # F_X^T 1 / sigma_n^2
            self._n_batches = 0

    @property
    def n_samples(self) -> int:
        return int(self._X.size)

    indices = array_readout("_X", "Cloud indices of the observations so far.")
    values = array_readout("_y", "Observed values so far (one per index).")

    @property
    def prior_mean(self) -> float:
        """Current prior mean ``m`` (constant, or Table A.2's ``(1 + offset) k_min``)."""
        if self._fixed_mean is not None:
            return self._fixed_mean
        if self._y.size == 0:
            return 0.0
        kmin = float(self._y.min())
        return kmin + self.mean_offset * kmin

    def add_points(self, points, values) -> None:
        """Add observations at positions ``(b, 3)`` [m], attached to their nearest cloud points."""
        if self.cloud is None:
            raise InputError("add_points needs the cloud: construct the GP with cloud=... or use add(indices, values)")
        _, idx = self.cloud.nearest(points)
        self.add(idx, values)

    def add(self, indices, values) -> None:
        """Add a batch of observations ``values`` ``(b,)`` at cloud ``indices`` ``(b,)``."""
        idx = as_index_array(indices, self.n, "indices")
        y = as_finite_array(values, "values").ravel()
        if y.shape != idx.shape:
            raise InputError(f"values must have one entry per index ({idx.size}), got {y.size}")
        if self.form == "table":
            self._add_table(idx, y)
        else:
            self._add_lowrank(idx, y)
        self._X = np.concatenate([self._X, idx])
        self._y = np.concatenate([self._y, y])

    def _add_table(self, idx: np.ndarray, y: np.ndarray) -> None:
        n, b = self._X.size, idx.size
        K_bX = self._table[idx][:, self._X] if n else np.zeros((b, 0))
        K_bb = self._table[np.ix_(idx, idx)] + self.noise_variance * np.eye(b)
        K_b_all = self._table[idx]  # (b, N)
        if n:
            L21 = sla.solve_triangular(self._L, K_bX.T, lower=True).T  # (b, n)
        else:
            L21 = np.zeros((b, 0))
        S = K_bb - L21 @ L21.T
        try:
            L22 = np.linalg.cholesky(S)
        except np.linalg.LinAlgError as exc:
            raise SolverError(f"GP Cholesky update failed ({exc}); increase noise_variance") from exc
        Vb = sla.solve_triangular(L22, K_b_all - L21 @ self._V, lower=True)  # (b, N)
        zy = sla.solve_triangular(L22, y - L21 @ self._zy, lower=True)
        z1 = sla.solve_triangular(L22, np.ones(b) - L21 @ self._z1, lower=True)
        L = np.zeros((n + b, n + b))
        L[:n, :n] = self._L
        L[n:, :n] = L21
        L[n:, n:] = L22
        self._L = L
        self._V = np.vstack([self._V, Vb])
        self._zy = np.concatenate([self._zy, zy])
        self._z1 = np.concatenate([self._z1, z1])
        self._ay += Vb.T @ zy
        self._a1 += Vb.T @ z1
        self._var -= np.einsum("ij,ij->j", Vb, Vb)
        np.maximum(self._var, 0.0, out=self._var)

    def _add_lowrank(self, idx: np.ndarray, y: np.ndarray) -> None:
        Fb = self._F[idx]  # (b, k)
        s2 = self.noise_variance
        # Woodbury: the variance drop of the batch from the current Sigma
        SFt = self._Sigma @ Fb.T  # (k, b)
        S = s2 * np.eye(idx.size) + Fb @ SFt
        try:
            Ls = np.linalg.cholesky(S)
        except np.linalg.LinAlgError as exc:
            raise SolverError(f"GP batch update failed ({exc}); increase noise_variance") from exc
        W = sla.solve_triangular(Ls, (self._F @ SFt).T, lower=True)  # (b, N)
        self._P += Fb.T @ Fb / s2
        self._ry += Fb.T @ y / s2
        self._r1 += Fb.sum(axis=0) / s2
        self._n_batches += 1
        if self._n_batches % 25 == 0:
            # exact refresh now and then (Woodbury updates drift by round-off)
            try:
                Lp = np.linalg.cholesky(self._P)
            except np.linalg.LinAlgError as exc:  # pragma: no cover - P is I + PSD
                raise SolverError(f"GP precision factorisation failed ({exc})") from exc
            Li = sla.solve_triangular(Lp, np.eye(self._P.shape[0]), lower=True)
            self._Sigma = Li.T @ Li
            G = self._F @ Li.T
            self._var = np.einsum("ij,ij->i", G, G)
        else:
            # Woodbury: Sigma <- Sigma - (Sigma F_b^T) S^-1 (F_b Sigma), O(k^2 b)
            Z = sla.solve_triangular(Ls, SFt.T, lower=True)  # (b, k)
            self._Sigma -= Z.T @ Z
            self._var -= np.einsum("ij,ij->j", W, W)
            np.maximum(self._var, 0.0, out=self._var)
        self._ay = self._F @ (self._Sigma @ self._ry)
        self._a1 = self._F @ (self._Sigma @ self._r1)

    # ------------------------------------------------------------------ posterior
    @property
    def mean(self) -> np.ndarray:
        """``(N,)`` posterior mean ``m + K_*X A^-1 (y - m)`` (Eq. 4.11)."""
        m = self.prior_mean
        return m + self._ay - m * self._a1

    @property
    def variance(self) -> np.ndarray:
        """``(N,)`` posterior marginal variance ``k(i, i) - K_iX A^-1 K_Xi`` (Eq. 4.12)."""
        return self._var.copy()

    def predict(self) -> tuple[np.ndarray, np.ndarray]:
        """``(mean (N,), variance (N,))`` of the posterior at every cloud point."""
        return self.mean, self.variance

    def dense_posterior(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference posterior by a dense solve with all data (``O(n^3 + n^2 N)``), for tests."""
        m = self.prior_mean
        if self._X.size == 0:
            return np.full(self.n, m), self._prior_var.copy()
        K_XX = self.kernel(self._X, self._X) + self.noise_variance * np.eye(self._X.size)
        K_Xs = self.kernel(self._X, None)
        alpha = np.linalg.solve(K_XX, self._y - m)
        mean = m + K_Xs.T @ alpha
        var = self._prior_var - np.einsum("ij,ij->j", K_Xs, np.linalg.solve(K_XX, K_Xs))
        return mean, var
