"""Coverage of a grid by agent footprints (the empirical distribution of Eq. 2.20, smoothed).

Each call to :meth:`GridCoverage.deposit` adds, for every agent position ``x_a``, a Gaussian
footprint to the cells within ``truncate * sigma`` of it::

    c(x) += gain * w_a * exp(-|x - x_a|^2 / (2 sigma^2))

(one square of the distance, not two: a squared-squared "Gaussian" is a flat disk). The raw
accumulated coverage ``c`` is what the HEDAC source ``q exp(-c)`` uses; metrics use its
normalised version (see :mod:`heatfields.ergodic.metrics`). Agents outside the grid are fine:
only the cells of the footprint window that exist are touched (an agent farther than the
window from the domain adds nothing).
"""

from __future__ import annotations

import numpy as np

from .._numba import njit
from .._validation import as_finite_array, check_positive
from ..errors import InputError
from ..geometry.grid import Grid
from .metrics import probability_masses

__all__ = ["GridCoverage"]


class GridCoverage:
    """Accumulated footprint coverage on a :class:`~heatfields.geometry.Grid`.

    Args:
        grid: the grid.
        sigma: footprint standard deviation [m]; default ``grid.dx``.
        gain: footprint peak added per deposit (dimensionless coverage units), > 0.
        truncate: footprint window radius in units of ``sigma`` (default 3).

    Attributes:
        raw: ``grid.shape`` accumulated coverage (read it, do not resize it).
        n_deposits: number of :meth:`deposit` calls so far.
    """

    def __init__(self, grid: Grid, sigma: float | None = None, gain: float = 1.0, truncate: float = 3.0):
        if not isinstance(grid, Grid):
            raise InputError(f"grid must be a heatfields Grid, got {type(grid).__name__}")
        self.grid = grid
        self.sigma = check_positive(grid.dx if sigma is None else sigma, "sigma")
        self.gain = check_positive(gain, "gain")
        self.truncate = check_positive(truncate, "truncate")
        self.raw = np.zeros(grid.shape)
        self.n_deposits = 0

    def reset(self) -> None:
        self.raw[...] = 0.0
        self.n_deposits = 0

    def _prep(self, points, weights):
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1:
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != self.grid.dim:
            raise InputError(f"points must have shape (N, {self.grid.dim}), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise InputError("points contain NaN or infinite coordinates")
        if weights is None:
            w = np.ones(p.shape[0])
        else:
            w = as_finite_array(weights, "weights").ravel()
            if w.shape[0] != p.shape[0] or np.any(w < 0):
                raise InputError(f"weights must be {p.shape[0]} non-negative values, got {w.shape}")
        s = (p - self.grid.origin) / self.grid.dx - 0.5
        # far-away agents touch nothing; clip so that the integer window stays representable
        r = self.truncate * self.sigma / self.grid.dx + 2.0
        s = np.clip(s, -r, np.asarray(self.grid.shape) - 1 + r)
        return np.ascontiguousarray(s), np.ascontiguousarray(w)

    def deposit(self, points, weights=None, *, target: np.ndarray | None = None, source: np.ndarray | None = None) -> None:
        """Add the footprints of agents at ``points`` ``(N, d)`` [m] (weights ``(N,)``, default 1).

        If ``target`` and ``source`` (both ``grid.shape``) are given, ``source = target *
        exp(-raw)`` is refreshed on the touched cells (the incremental HEDAC source, Eq. 2.27).
        """
        s, w = self._prep(points, weights)
        r_idx = self.truncate * self.sigma / self.grid.dx
        inv2s2 = self.grid.dx**2 / (2.0 * self.sigma**2)
        upd = target is not None and source is not None
        q = target if upd else self.raw
        src = source if upd else self.raw
        if self.grid.dim == 2:
            _deposit2(self.raw, s, w * self.gain, r_idx, inv2s2, q, src, upd)
        else:
            _deposit3(self.raw, s, w * self.gain, r_idx, inv2s2, q, src, upd)
        self.n_deposits += 1

    def masses(self) -> np.ndarray:
        """``grid.shape`` normalised coverage (probability masses; zeros before any deposit)."""
        return probability_masses(self.raw, name="coverage", allow_zero=True).reshape(self.grid.shape)

    def footprint_integral(self) -> float:
        """Integral of one unit-weight footprint [coverage units x m^d] (continuous Gaussian)."""
        return self.gain * (2 * np.pi * self.sigma**2) ** (self.grid.dim / 2)


@njit
def _deposit2(c, s, w, r, inv2s2, q, src, upd):
    nx, ny = c.shape
    wy = np.empty(ny)
    for p in range(s.shape[0]):
        if w[p] == 0.0:
            continue
        sx, sy = s[p, 0], s[p, 1]
        i0 = max(int(np.ceil(sx - r)), 0)
        i1 = min(int(np.floor(sx + r)), nx - 1)
        j0 = max(int(np.ceil(sy - r)), 0)
        j1 = min(int(np.floor(sy + r)), ny - 1)
        # separable Gaussian: exp(-|d|^2 / 2 s^2) = prod_axis exp(-d_axis^2 / 2 s^2)
        for j in range(j0, j1 + 1):
            wy[j] = np.exp(-((j - sy) ** 2) * inv2s2)
        for i in range(i0, i1 + 1):
            dx2 = (i - sx) ** 2
            wx = w[p] * np.exp(-dx2 * inv2s2)
            for j in range(j0, j1 + 1):
                if dx2 + (j - sy) ** 2 > r * r:
                    continue
                c[i, j] += wx * wy[j]
                if upd:
                    src[i, j] = q[i, j] * np.exp(-c[i, j])


@njit
def _deposit3(c, s, w, r, inv2s2, q, src, upd):
    nx, ny, nz = c.shape
    wy = np.empty(ny)
    wz = np.empty(nz)
    for p in range(s.shape[0]):
        if w[p] == 0.0:
            continue
        sx, sy, sz = s[p, 0], s[p, 1], s[p, 2]
        i0 = max(int(np.ceil(sx - r)), 0)
        i1 = min(int(np.floor(sx + r)), nx - 1)
        j0 = max(int(np.ceil(sy - r)), 0)
        j1 = min(int(np.floor(sy + r)), ny - 1)
        k0 = max(int(np.ceil(sz - r)), 0)
        k1 = min(int(np.floor(sz + r)), nz - 1)
        for j in range(j0, j1 + 1):
            wy[j] = np.exp(-((j - sy) ** 2) * inv2s2)
        for k in range(k0, k1 + 1):
            wz[k] = np.exp(-((k - sz) ** 2) * inv2s2)
        for i in range(i0, i1 + 1):
            dx2 = (i - sx) ** 2
            wx = w[p] * np.exp(-dx2 * inv2s2)
            for j in range(j0, j1 + 1):
                dxy2 = dx2 + (j - sy) ** 2
                if dxy2 > r * r:
                    continue
                wxy = wx * wy[j]
                for k in range(k0, k1 + 1):
                    if dxy2 + (k - sz) ** 2 > r * r:
                        continue
                    c[i, j, k] += wxy * wz[k]
                    if upd:
                        src[i, j, k] = q[i, j, k] * np.exp(-c[i, j, k])
