"""Diffusion on regular grids: explicit non-stationary steps and the stationary screened Poisson
equation, both with a real zero-Neumann boundary (no flux across the outer faces).

Non-stationary (thesis Eq. 3.1-3.3)::

    du/dtau = alpha * Delta u - decay * u + mu,        u_{n+1} = u_n + dtau * du/dtau

with the cell-centred finite-volume stencil of :meth:`heatfields.geometry.Grid.laplacian`.
``alpha`` [m^2 per unit diffusion time] multiplies **every** stencil term, the centre included::

    (Delta u)_c = (sum_{nb exists} u_nb - n_nb(c) * u_c) / dx^2

(a neighbour across the outer boundary does not exist: its flux is zero). The explicit step is
stable and monotone (a convex combination: no new extrema, no sign change of a non-negative
field) for::

    dtau <= 1 / (2 d alpha / dx^2 + decay)        # d = 2 or 3

which for ``decay = 0`` is the usual CFL bound ``dx^2 / (4 alpha)`` in 2D and ``dx^2 / (6 alpha)``
in 3D (Eq. 3.3 writes the same bound with ``dx`` in place of ``dx^2 / 2``; we use the correct
dimensions). Larger steps are refused with :class:`~heatfields.StabilityError`.

Stationary (Eq. 2.28 with the Neumann condition 2.29)::

    k * Delta u - decay * u + mu = 0   <=>   (k C + decay M) u = M mu

solved directly with a factorisation cached at construction (cholespy when available and
verified, else scipy SuperLU with the COLAMD ordering), or -- exactly, because the Neumann
finite-volume Laplacian of a regular grid is diagonalised by the type-II discrete cosine
transform -- by a DCT solve in ``O(N log N)``. The default picks the factorisation up to
50,000 cells and the DCT above (a 50^3 grid took 58 s to factorise with cholespy here).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._numba import njit
from .._validation import check_nonnegative, check_positive
from ..errors import HeatfieldsWarning, InputError, SolverError, StabilityError
from ..geometry.grid import Grid
from ..operators import laplacian

__all__ = ["max_stable_dt", "ExplicitDiffusion", "ScreenedPoisson"]


def max_stable_dt(grid: Grid, alpha: float, decay: float = 0.0) -> float:
    """Largest explicit step ``1 / (2 d alpha / dx^2 + decay)`` of Eq. 3.1 (see module docstring).

    Args:
        grid: the :class:`~heatfields.geometry.Grid`.
        alpha: diffusion coefficient [m^2 / unit time], > 0.
        decay: screening coefficient (the ``-u`` term of Eq. 3.1 has ``decay = 1``), >= 0.
    """
    if not isinstance(grid, Grid):
        raise InputError(f"grid must be a heatfields Grid, got {type(grid).__name__}")
    alpha = check_positive(alpha, "alpha")
    decay = check_nonnegative(decay, "decay")
    return 1.0 / (2.0 * grid.dim * alpha / grid.dx**2 + decay)


class ExplicitDiffusion:
    """Explicit (forward Euler) steps of ``du/dtau = alpha Delta u - decay u + mu`` (Eq. 3.1-3.2).

    A setup object for control loops: it checks the step once and keeps a work buffer, so
    :meth:`advance` allocates nothing.

    Args:
        grid: the grid.
        alpha: diffusion coefficient [m^2 / unit time], > 0; multiplies every stencil term.
        dt: step ``dtau``; default the largest stable one (:func:`max_stable_dt`). A larger
            step raises :class:`~heatfields.StabilityError`.
        decay: screening coefficient (``1`` for Eq. 3.1, ``0`` for pure diffusion), >= 0.
        backend: ``"numba"`` (compiled stencil), ``"numpy"`` (vectorised slices) or
            ``"auto"`` (numba when available).
    """

    def __init__(self, grid: Grid, alpha: float, dt: float | None = None, decay: float = 0.0, backend: str = "auto"):
        if not isinstance(grid, Grid):
            raise InputError(f"grid must be a heatfields Grid, got {type(grid).__name__}")
        self.grid = grid
        self.alpha = check_positive(alpha, "alpha")
        self.decay = check_nonnegative(decay, "decay")
        self.max_dt = max_stable_dt(grid, self.alpha, self.decay)
        if dt is None:
            dt = self.max_dt
        dt = check_positive(dt, "dt")
        if dt > self.max_dt * (1 + 1e-12):
            d = grid.dim
            raise StabilityError(
                f"explicit diffusion step dt={dt:g} exceeds the stability bound "
                f"1/(2*{d}*alpha/dx^2 + decay) = {self.max_dt:g} (alpha={self.alpha:g}, dx={grid.dx:g}, "
                f"decay={self.decay:g}); use dt <= {self.max_dt:g}, more steps, or a coarser grid"
            )
        self.dt = dt
        from .._numba import HAVE_NUMBA

        if backend == "auto":
            backend = "numba" if HAVE_NUMBA else "numpy"
        if backend not in ("numba", "numpy"):
            raise InputError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        self.backend = backend
        self._buf = np.empty(grid.shape)
        self._zero = np.zeros(grid.shape)

    def rate(self, u: np.ndarray, source: np.ndarray | None = None) -> np.ndarray:
        """``du/dtau = alpha Delta u - decay u + source`` (a new array)."""
        u = self.grid.check_field(u)
        out = self.alpha * _lap_numpy(u, self.grid.dx) - self.decay * u
        if source is not None:
            out += self.grid.check_field(source, "source")
        return out

    def advance(self, u: np.ndarray, source: np.ndarray | None = None, n_steps: int = 1) -> np.ndarray:
        """Take ``n_steps`` explicit steps **in place** on ``u`` (shape ``grid.shape``) and return it.

        ``u`` must be a C-contiguous float64 array of shape ``grid.shape`` (it is updated in
        place, so no validation copy is made); ``source`` (same shape) is held fixed during the
        steps. Values are not checked for NaN here (hot loop); validate inputs once upstream.
        """
        if not isinstance(u, np.ndarray) or u.shape != self.grid.shape or u.dtype != np.float64 or not u.flags.c_contiguous:
            raise InputError(
                f"advance() updates u in place: pass a C-contiguous float64 array of shape {self.grid.shape}, "
                f"got {type(u).__name__} {getattr(u, 'shape', None)} {getattr(u, 'dtype', None)}"
            )
        n_steps = int(n_steps)
        if n_steps < 0:
            raise InputError(f"n_steps must be >= 0, got {n_steps}")
        if n_steps == 0:
            return u
        src = self._zero if source is None else source
        if src.shape != self.grid.shape:
            raise InputError(f"source must have shape {self.grid.shape}, got {src.shape}")
        src = np.ascontiguousarray(src, dtype=np.float64)
        c = self.alpha * self.dt / self.grid.dx**2
        keep = 1.0 - self.dt * self.decay
        if self.backend == "numba":
            if self.grid.dim == 2:
                _steps2d(u, self._buf, src, c, keep, self.dt, n_steps)
            else:
                _steps3d(u, self._buf, src, c, keep, self.dt, n_steps)
        else:
            for _ in range(n_steps):
                lap = _lap_numpy(u, 1.0)
                u *= keep
                u += c * lap
                u += self.dt * src
        return u

    def run(self, u0, source=None, n_steps: int = 1) -> np.ndarray:
        """Validated convenience wrapper: copy of ``u0`` advanced by ``n_steps`` steps."""
        u = np.array(self.grid.check_field(u0, "u0"), dtype=np.float64, order="C")
        src = None if source is None else self.grid.check_field(source, "source")
        return self.advance(u, src, n_steps)


def _lap_numpy(u: np.ndarray, dx: float) -> np.ndarray:
    """Neumann finite-volume Laplacian ``(sum_nb (u_nb - u_c)) / dx^2`` with numpy slices."""
    lap = np.zeros_like(u)
    for ax in range(u.ndim):
        if u.shape[ax] < 2:
            continue
        hi = [slice(None)] * u.ndim
        lo = [slice(None)] * u.ndim
        hi[ax] = slice(1, None)
        lo[ax] = slice(None, -1)
        diff = u[tuple(hi)] - u[tuple(lo)]  # flux across interior faces
        lap[tuple(lo)] += diff
        lap[tuple(hi)] -= diff
    return lap / dx**2


@njit
def _steps2d(u, buf, src, c, keep, dt, n_steps):
    nx, ny = u.shape
    a = u
    b = buf
    for _ in range(n_steps):
        for i in range(nx):
            im = i - 1 if i > 0 else 0
            ip = i + 1 if i < nx - 1 else nx - 1
            # a missing neighbour is replaced by the cell itself: zero flux across that face
            for j in range(1, ny - 1):  # branch-free interior of the row
                uc = a[i, j]
                lap = a[im, j] + a[ip, j] + a[i, j - 1] + a[i, j + 1] - 4.0 * uc
                b[i, j] = keep * uc + c * lap + dt * src[i, j]
            for j in (0, ny - 1):
                jm = j - 1 if j > 0 else 0
                jp = j + 1 if j < ny - 1 else ny - 1
                uc = a[i, j]
                lap = a[im, j] + a[ip, j] + a[i, jm] + a[i, jp] - 4.0 * uc
                b[i, j] = keep * uc + c * lap + dt * src[i, j]
        a, b = b, a
    if n_steps % 2 == 1:
        u[:, :] = buf


@njit
def _row3d(a, b, src, i, j, im, ip, jm, jp, c, keep, dt, nz):
    # interior of the row without branches (vectorisable), then the two end cells
    for k in range(1, nz - 1):
        uc = a[i, j, k]
        lap = a[im, j, k] + a[ip, j, k] + a[i, jm, k] + a[i, jp, k] + a[i, j, k - 1] + a[i, j, k + 1] - 6.0 * uc
        b[i, j, k] = keep * uc + c * lap + dt * src[i, j, k]
    for k in (0, nz - 1):
        km = k - 1 if k > 0 else 0
        kp = k + 1 if k < nz - 1 else nz - 1
        uc = a[i, j, k]
        lap = a[im, j, k] + a[ip, j, k] + a[i, jm, k] + a[i, jp, k] + a[i, j, km] + a[i, j, kp] - 6.0 * uc
        b[i, j, k] = keep * uc + c * lap + dt * src[i, j, k]


@njit
def _steps3d(u, buf, src, c, keep, dt, n_steps):
    nx, ny, nz = u.shape
    a = u
    b = buf
    for _ in range(n_steps):
        for i in range(nx):
            im = i - 1 if i > 0 else 0
            ip = i + 1 if i < nx - 1 else nx - 1
            for j in range(ny):
                jm = j - 1 if j > 0 else 0
                jp = j + 1 if j < ny - 1 else ny - 1
                _row3d(a, b, src, i, j, im, ip, jm, jp, c, keep, dt, nz)
        a, b = b, a
    if n_steps % 2 == 1:
        u[:, :, :] = buf


class ScreenedPoisson:
    """Direct solver of the stationary screened Poisson equation ``k Delta u - decay u + mu = 0``
    (Eq. 2.28) with the zero-Neumann boundary (Eq. 2.29).

    Discretely ``(k C + decay M) u = M mu`` with the grid's finite-volume ``C, M``; the matrix is
    symmetric positive definite for ``decay > 0`` and is factorised once here.

    Args:
        grid: the grid.
        k: smoothing coefficient [m^2], > 0 (the diffusion length is ``sqrt(k / decay)``).
        decay: screening coefficient, > 0 (Eq. 2.28 has 1).
        backend: ``"cholespy"``, ``"splu"`` (scipy SuperLU, COLAMD ordering), ``"dct"``
            (exact spectral solve with the eigenvalues ``sum_i 4 sin^2(pi k_i / (2 n_i)) / dx^2``
            of the discrete Neumann Laplacian) or ``"auto"`` (for <= 50,000 cells cholespy if
            importable and its factor passes a residual check, else splu; above that dct).
    """

    AUTO_FACTOR_LIMIT = 50_000

    def __init__(self, grid: Grid, k: float, decay: float = 1.0, backend: str = "auto"):
        if not isinstance(grid, Grid):
            raise InputError(f"grid must be a heatfields Grid, got {type(grid).__name__}")
        self.grid = grid
        self.k = check_positive(k, "k")
        self.decay = check_positive(decay, "decay")
        if backend not in ("auto", "cholespy", "splu", "dct"):
            raise InputError(f"backend must be 'auto', 'cholespy', 'splu' or 'dct', got {backend!r}")
        if backend == "auto" and grid.n_cells > self.AUTO_FACTOR_LIMIT:
            backend = "dct"
        C, M = laplacian(grid)
        # scale rows by 1/dx^d so the system is (k L/dx^2 + decay I) u = mu (same solution)
        A = ((self.k * C + self.decay * M) / grid.cell_volume).tocsr()
        self.A = A
        self.backend = None
        self._chol: Any = None
        self._lu: Any = None
        self._dct_den: Any = None
        if backend == "dct":
            lam = 0.0
            for ax, n in enumerate(grid.shape):
                shape = [1] * grid.dim
                shape[ax] = n
                lam = lam + (4.0 * np.sin(np.pi * np.arange(n) / (2.0 * n)) ** 2).reshape(shape)
            self._dct_den = self.decay + self.k * lam / grid.dx**2
            self.backend = "dct"
            return
        if backend in ("auto", "cholespy"):
            try:
                self._chol = self._factor_cholespy(A)
                self.backend = "cholespy"
            except Exception as exc:  # pragma: no cover - depends on the environment
                if backend == "cholespy":
                    raise SolverError(f"cholespy factorisation failed: {exc}") from exc
                warnings.warn(f"cholespy unavailable or failed ({exc}); using scipy SuperLU", HeatfieldsWarning,
                              stacklevel=2)
                self._chol = None
        if self._chol is None:
            from scipy.sparse.linalg import splu

            try:
                self._lu = splu(A.tocsc(), permc_spec="COLAMD")
            except RuntimeError as exc:
                raise SolverError(f"SuperLU factorisation of the screened Poisson matrix failed: {exc}") from exc
            self.backend = "splu"

    @staticmethod
    def _factor_cholespy(A: sp.csr_matrix):
        from cholespy import CholeskySolverD, MatrixType

        coo = A.tocoo()
        n = A.shape[0]
        solver = CholeskySolverD(n, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data.astype(np.float64), MatrixType.COO)
        # verify on a random right-hand side (a silent wrong factor would be worse than slow)
        rng = np.random.default_rng(0)
        b = rng.standard_normal(n)
        x = np.zeros(n)
        solver.solve(b, x)
        res = float(np.linalg.norm(A @ x - b)) / max(float(np.linalg.norm(b)), 1e-300)
        if not np.isfinite(res) or res > 1e-9:
            raise SolverError(f"cholespy residual {res:.2e} too large")
        return solver

    def solve(self, mu, out: np.ndarray | None = None) -> np.ndarray:
        """Solution ``u`` (shape ``grid.shape``) for the source ``mu`` (shape ``grid.shape``)."""
        if isinstance(mu, np.ndarray) and mu.shape == self.grid.shape and mu.dtype == np.float64:
            b = np.ascontiguousarray(mu).reshape(-1)
        else:
            b = self.grid.check_field(mu, "mu").reshape(-1)
        if self._dct_den is not None:
            from scipy.fft import dctn, idctn

            x = idctn(dctn(b.reshape(self.grid.shape), type=2, norm="ortho") / self._dct_den, type=2, norm="ortho")
            if out is not None:
                out[...] = x
                return out
            return x
        if self._chol is not None:
            x = np.zeros(b.shape[0]) if out is None else out.reshape(-1)
            self._chol.solve(np.ascontiguousarray(b), x)
        else:
            x = self._lu.solve(b)
            if out is not None:
                out.reshape(-1)[:] = x
                x = out.reshape(-1)
        return x.reshape(self.grid.shape)

    def residual(self, u, mu) -> float:
        """Relative residual ``|(k C + decay M) u - M mu| / |M mu|`` (for tests and checks)."""
        u = self.grid.check_field(u).reshape(-1)
        b = self.grid.check_field(mu, "mu").reshape(-1)
        return float(np.linalg.norm(self.A @ u - b)) / max(float(np.linalg.norm(b)), 1e-300)
