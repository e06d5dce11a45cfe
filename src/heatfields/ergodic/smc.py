"""Spectral multiscale coverage (SMC, Mathew & Mezic) on 2D / 3D boxes: the baseline of Fig. 3.3.

Cosine basis on the box ``[lo, lo + L]`` with integer multi-indices ``k in {0..K-1}^d``::

    f_k(x) = prod_i cos(k_i pi (x_i - lo_i) / L_i) / h_k,   h_k = sqrt(prod_i L_i (1 if k_i = 0 else 1/2))

so that ``int f_k^2 = 1``. Target coefficients ``phi_k = int q f_k`` (``q`` a unit-integral
density; computed by the midpoint rule on the target's grid, exact for these cosines when
``K <= n``). The coverage coefficients are the **time average** over all samples taken so far::

    c_k = (1 / n) sum_{s=1..n} f_k(x_s)

(each call to :meth:`SMC.add_samples` adds one sample per agent; ``n`` counts exactly the
samples summed). Metric ``sum_k Lambda_k (c_k - phi_k)^2`` with Sobolev weights
``Lambda_k = (1 + |k|^2)^(-(d+1)/2)``. Feedback law: ``u_j = -speed * B_j / |B_j|`` with
``B_j = sum_k Lambda_k S_k grad f_k(x_j)``, ``S_k = n (c_k - phi_k)``.
"""

from __future__ import annotations

import itertools

import numpy as np

from .._validation import as_finite_array, as_rng, check_int, check_positive
from ..errors import InputError
from ..geometry.grid import Grid
from .coverage import GridCoverage
from .hedac import check_target
from .metrics import fourier_ergodic_metric, normalized_ergodicity, sobolev_weights

__all__ = ["SMC", "SMCAgents"]


class SMC:
    """Cosine-basis ergodic metric and feedback on the domain of a :class:`Grid`.

    Args:
        grid: the domain (and the grid on which ``target`` is given).
        target: ``grid.shape`` non-negative target (normalised to a density).
        n_basis: ``K`` basis functions per axis (``K^d`` in all), >= 1.

    Attributes:
        k: ``(K^d, d)`` integer multi-indices. weights: ``(K^d,)`` Sobolev weights.
        target_coeffs: ``(K^d,)`` ``phi_k``. n_samples: samples in the time average.
    """

    def __init__(self, grid: Grid, target, n_basis: int = 20):
        self.grid = grid
        self.target = check_target(grid, target)
        self.n_basis = check_int(n_basis, "n_basis", minimum=1)
        d = grid.dim
        K = self.n_basis
        self.k = np.array(list(itertools.product(range(K), repeat=d)), dtype=np.int64)
        self.weights = sobolev_weights(self.k, d)
        self.lo = grid.origin.copy()
        self.L = grid.extent.copy()
        half = np.where(np.arange(K) == 0, 1.0, 0.5)
        h2 = np.ones((K,) * d)
        for i in range(d):
            shape = [1] * d
            shape[i] = K
            h2 = h2 * (self.L[i] * half).reshape(shape)
        self._inv_h = (1.0 / np.sqrt(h2))  # (K,)*d
        self._wavenum = [np.arange(K) * np.pi / self.L[i] for i in range(d)]
        # phi_k by the midpoint rule on the target grid (separable: per-axis cosine tables)
        tabs = [np.cos(np.outer(ax - self.lo[i], self._wavenum[i])) for i, ax in enumerate(grid.axes())]
        if d == 2:
            phi = np.einsum("xy,xa,yb->ab", self.target, tabs[0], tabs[1])
        else:
            phi = np.einsum("xyz,xa,yb,zc->abc", self.target, tabs[0], tabs[1], tabs[2], optimize=True)
        self._phi = phi * grid.cell_volume * self._inv_h
        self.target_coeffs = self._phi.ravel()
        self._wflat = self.weights.reshape((K,) * d)
        self._sum = np.zeros((K,) * d)
        self.n_samples = 0

    def reset(self) -> None:
        self._sum[...] = 0.0
        self.n_samples = 0

    def _tables(self, points):
        x = as_finite_array(points, "points")
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.grid.dim:
            raise InputError(f"points must have shape (N, {self.grid.dim}), got {x.shape}")
        ang = [np.outer(x[:, i] - self.lo[i], self._wavenum[i]) for i in range(self.grid.dim)]
        return x, [np.cos(a) for a in ang], [np.sin(a) for a in ang]

    def basis(self, points) -> np.ndarray:
        """``(N, K^d)`` values ``f_k(x)`` at ``points`` ``(N, d)``."""
        _, c, _ = self._tables(points)
        if self.grid.dim == 2:
            f = np.einsum("pa,pb->pab", c[0], c[1])
        else:
            f = np.einsum("pa,pb,pc->pabc", c[0], c[1], c[2])
        return (f * self._inv_h).reshape(f.shape[0], -1)

    def basis_gradient(self, points) -> np.ndarray:
        """``(N, K^d, d)`` gradients ``grad f_k(x)`` [1/m x basis units]."""
        _, c, s = self._tables(points)
        d = self.grid.dim
        ds = [-s[i] * self._wavenum[i] for i in range(d)]
        out = []
        for i in range(d):
            facs = [ds[j] if j == i else c[j] for j in range(d)]
            if d == 2:
                g = np.einsum("pa,pb->pab", *facs)
            else:
                g = np.einsum("pa,pb,pc->pabc", *facs)
            out.append((g * self._inv_h).reshape(g.shape[0], -1))
        return np.stack(out, axis=-1)

    def coefficients_of(self, points, weights=None) -> np.ndarray:
        """``(K^d,)`` coefficients of the (weighted) empirical distribution of ``points``."""
        f = self.basis(points)
        if weights is None:
            return f.mean(axis=0)
        w = as_finite_array(weights, "weights").ravel()
        if w.shape[0] != f.shape[0] or np.any(w < 0) or w.sum() <= 0:
            raise InputError("weights must be non-negative, one per point, with a positive sum")
        return (w[:, None] * f).sum(axis=0) / w.sum()

    def add_samples(self, points) -> None:
        """Add one sample per row of ``points`` ``(N, d)`` to the time average."""
        f = self.basis(points)
        self._sum += f.sum(axis=0).reshape(self._sum.shape)
        self.n_samples += f.shape[0]

    @property
    def coefficients(self) -> np.ndarray:
        """``(K^d,)`` time-averaged coverage coefficients ``c_k`` (zeros before any sample)."""
        if self.n_samples == 0:
            return np.zeros(self._sum.size)
        return (self._sum / self.n_samples).ravel()

    def metric(self) -> float:
        """Fourier ergodic metric ``sum_k Lambda_k (c_k - phi_k)^2`` of the samples so far."""
        return fourier_ergodic_metric(self.coefficients, self.target_coeffs, self.weights)

    def direction(self, points) -> np.ndarray:
        """``(N, d)`` unit feedback directions ``-B / |B|`` at ``points`` (zero where ``B = 0``)."""
        _, c, s = self._tables(points)
        d = self.grid.dim
        W = self._wflat * (self._sum - self.n_samples * self._phi) * self._inv_h  # Lambda_k S_k / h_k
        B = np.empty((c[0].shape[0], d))
        for i in range(d):
            facs = [-s[j] * self._wavenum[j] if j == i else c[j] for j in range(d)]
            if d == 2:
                B[:, i] = np.einsum("pa,ab,pb->p", facs[0], W, facs[1])
            else:
                B[:, i] = np.einsum("pa,pb,pc,abc->p", facs[0], facs[1], facs[2], W, optimize=True)
        n = np.linalg.norm(B, axis=1, keepdims=True)
        return np.where(n > 0, -B / np.where(n > 0, n, 1.0), 0.0)


class SMCAgents:
    """First-order point agents driven by :class:`SMC` with constant speed, kept in the domain.

    Each :meth:`step` adds the current positions to the time average, then moves every agent
    by ``speed`` [m] along its feedback direction and clamps it to the domain. A
    :class:`GridCoverage` of the positions is kept for the grid metric of Eq. 3.14.
    """

    def __init__(self, smc: SMC, positions, speed: float | None = None, footprint_sigma: float | None = None):
        if not isinstance(smc, SMC):
            raise InputError(f"smc must be an SMC, got {type(smc).__name__}")
        self.smc = smc
        g = smc.grid
        self.positions = g.agent_positions(positions)
        self.speed = check_positive(g.dx if speed is None else speed, "speed")
        self.coverage = GridCoverage(g, sigma=footprint_sigma)

    @classmethod
    def random(cls, smc: SMC, n_agents: int, rng=None, speed: float | None = None) -> SMCAgents:
        rng = as_rng(rng)
        g = smc.grid
        n = check_int(n_agents, "n_agents", minimum=1)
        return cls(smc, g.origin + rng.random((n, g.dim)) * g.extent, speed=speed)

    def step(self) -> np.ndarray:
        self.smc.add_samples(self.positions)
        self.coverage.deposit(self.positions)
        self.positions += self.speed * self.smc.direction(self.positions)
        np.clip(self.positions, self.smc.grid.origin, self.smc.grid.upper, out=self.positions)
        return self.positions

    def ergodicity(self) -> float:
        """Normalised ergodicity (Eq. 3.14) of the footprint coverage against the target."""
        return normalized_ergodicity(self.smc.target, self.coverage.raw)
