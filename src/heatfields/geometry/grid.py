"""Regular 2D / 3D grids of cell-centred finite volumes.

A :class:`Grid` covers the axis-aligned box ``[origin, origin + shape * dx]`` with cubic cells
of side ``dx`` [m]. Field values live at cell centres ``origin + (i + 0.5) * dx`` and are stored
as arrays of shape ``grid.shape`` indexed ``u[ix, iy]`` / ``u[ix, iy, iz]`` (``ij`` indexing;
flattened in C order wherever a vector of length ``grid.n_cells`` is used).

The Laplacian (:meth:`Grid.laplacian`) is the cell-centred finite-volume one with a **real
zero-Neumann boundary**: no flux crosses the outer faces, so the integral of a diffusing field
is conserved exactly. Its sign follows :mod:`heatfields.operators.laplacian` (``C`` positive
semi-definite, ``Delta = -M^{-1} C``).

Interpolation (:meth:`Grid.interpolate`, :meth:`Grid.interpolate_gradient`) is multilinear
(bilinear in 2D, trilinear in 3D) between cell centres; the gradient is interpolated from
finite-difference gradients at the centres (central inside, second-order one-sided at the
outermost cells), so it is continuous in space. Points outside the hull of the cell centres
are clamped to it (constant extension); use :meth:`Grid.contains` to test membership.
"""

from __future__ import annotations

import numpy as np

from .._numba import njit
from .._validation import as_finite_array, check_positive
from ..errors import InputError
from ._moved import laplacian_moved

__all__ = ["Grid"]


class Grid:
    """A regular 2D or 3D grid of cubic cells.

    Args:
        shape: number of cells per axis, ``(nx, ny)`` or ``(nx, ny, nz)``, each >= 1.
        dx: cell side [m], > 0.
        origin: ``(d,)`` lower corner of the domain [m] (not the first cell centre);
            default zeros.

    Attributes:
        dim: 2 or 3. shape: cells per axis. dx: cell side [m]. origin: ``(d,)`` lower corner.
        upper: ``(d,)`` upper corner ``origin + shape * dx``. n_cells: number of cells.
        cell_volume: ``dx**dim`` [m^d].
    """

    __slots__ = ("_shape", "_dx", "_origin", "_cache")

    def __init__(self, shape, dx: float, origin=None):
        try:
            shp = tuple(int(s) for s in shape)
        except TypeError:
            raise InputError(f"shape must be a tuple of 2 or 3 ints, got {shape!r}") from None
        if len(shp) not in (2, 3):
            raise InputError(f"Grid supports 2D or 3D, got shape {shp} ({len(shp)} axes)")
        if any(s != float(v) for s, v in zip(shp, shape)) or min(shp) < 1:
            raise InputError(f"shape entries must be positive integers, got {tuple(shape)!r}")
        self._shape = shp
        self._dx = check_positive(dx, "dx")
        if origin is None:
            org = np.zeros(len(shp))
        else:
            org = as_finite_array(origin, "origin", shape=(len(shp),))
        org = np.array(org, dtype=np.float64)
        org.setflags(write=False)
        self._origin = org
        self._cache: dict = {}

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_bounds(cls, lower, upper, dx: float) -> Grid:
        """Grid with cells of side ``dx`` covering the box ``[lower, upper]`` (rounded to whole cells).

        The number of cells per axis is ``round((upper - lower) / dx)`` (at least 1); the grid
        starts at ``lower``.
        """
        lo = as_finite_array(lower, "lower", shape=(None,))
        hi = as_finite_array(upper, "upper", shape=(lo.shape[0],))
        dx = check_positive(dx, "dx")
        if np.any(hi <= lo):
            raise InputError(f"upper must exceed lower on every axis, got lower={lo.tolist()} upper={hi.tolist()}")
        shape = tuple(max(1, int(round(v))) for v in (hi - lo) / dx)
        return cls(shape, dx, lo)

    # ------------------------------------------------------------------ properties
    @property
    def shape(self) -> tuple[int, ...]:
        return self._shape

    @property
    def dim(self) -> int:
        return len(self._shape)

    @property
    def dx(self) -> float:
        return self._dx

    @property
    def origin(self) -> np.ndarray:
        return self._origin

    @property
    def upper(self) -> np.ndarray:
        return self._origin + np.asarray(self._shape) * self._dx

    @property
    def extent(self) -> np.ndarray:
        """``(d,)`` side lengths of the domain [m]."""
        return np.asarray(self._shape, dtype=np.float64) * self._dx

    @property
    def n_cells(self) -> int:
        return int(np.prod(self._shape))

    @property
    def cell_volume(self) -> float:
        return self._dx ** self.dim

    def __repr__(self) -> str:
        return f"Grid(shape={self._shape}, dx={self._dx:g}, origin={self._origin.tolist()})"

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, Grid)
            and other._shape == self._shape
            and other._dx == self._dx
            and np.array_equal(other._origin, self._origin)
        )

    def __hash__(self) -> int:
        return hash((self._shape, self._dx, tuple(self._origin.tolist())))

    # ------------------------------------------------------------------ coordinates
    def axes(self) -> tuple[np.ndarray, ...]:
        """Cell-centre coordinates per axis, each ``(n_i,)`` [m]."""
        return tuple(self._origin[i] + (np.arange(n) + 0.5) * self._dx for i, n in enumerate(self._shape))

    def centers(self) -> np.ndarray:
        """``(*shape, d)`` cell-centre coordinates [m]."""
        mesh = np.meshgrid(*self.axes(), indexing="ij")
        return np.stack(mesh, axis=-1)

    def cell_centers(self) -> np.ndarray:
        """``(n_cells, d)`` cell centres in C (flattening) order [m]."""
        return self.centers().reshape(-1, self.dim)

    def _as_query(self, points, name: str = "points") -> tuple[np.ndarray, tuple]:
        p = as_finite_array(points, name)
        if p.ndim == 0 or p.shape[-1] != self.dim:
            raise InputError(f"{name} must have shape (..., {self.dim}) for a {self.dim}D grid, got {p.shape}")
        batch = p.shape[:-1]
        return np.ascontiguousarray(p.reshape(-1, self.dim)), batch

    def world_to_index(self, points) -> np.ndarray:
        """Continuous index coordinates ``(x - origin) / dx - 0.5`` of ``points`` ``(..., d)``.

        Integer values are cell centres; the domain spans ``[-0.5, n - 0.5]`` per axis.
        """
        p, batch = self._as_query(points)
        return ((p - self._origin) / self._dx - 0.5).reshape(*batch, self.dim)

    def index_to_world(self, index) -> np.ndarray:
        """World coordinates [m] of (possibly fractional) index coordinates ``(..., d)``."""
        idx = as_finite_array(index, "index")
        if idx.shape[-1] != self.dim:
            raise InputError(f"index must have shape (..., {self.dim}), got {idx.shape}")
        return self._origin + (idx + 0.5) * self._dx

    def cell_index(self, points, *, clip: bool = True) -> np.ndarray:
        """Integer index ``(..., d)`` of the cell containing each point.

        With ``clip=True`` points outside the domain map to the closest boundary cell; with
        ``clip=False`` an :class:`~heatfields.InputError` is raised for them.
        """
        p, batch = self._as_query(points)
        idx = np.floor((p - self._origin) / self._dx).astype(np.int64)
        hi = np.asarray(self._shape) - 1
        if not clip:
            bad = np.any((idx < 0) | (idx > hi), axis=1)
            if np.any(bad):
                raise InputError(
                    f"{int(bad.sum())} point(s) lie outside the grid domain "
                    f"[{self._origin.tolist()}, {self.upper.tolist()}], e.g. {p[bad][0].tolist()}"
                )
        idx = np.clip(idx, 0, hi)
        return idx.reshape(*batch, self.dim)

    def contains(self, points, *, margin: float = 0.0) -> np.ndarray:
        """Boolean ``(...,)``: is each point inside the domain shrunk by ``margin`` [m] (closed box)?"""
        p, batch = self._as_query(points)
        inside = np.all((p >= self._origin + margin) & (p <= self.upper - margin), axis=1)
        return inside.reshape(batch)

    def clamp(self, points) -> np.ndarray:
        """Points ``(..., d)`` projected onto the closed domain box."""
        p, batch = self._as_query(points)
        return np.clip(p, self._origin, self.upper).reshape(*batch, self.dim)

    def agent_positions(self, positions, name: str = "positions") -> np.ndarray:
        """Validated agent positions: ``(d,)`` or ``(N, d)`` [m] -> C-contiguous ``(N, d)``
        clamped onto the domain (agents never start outside it)."""
        x = as_finite_array(positions, name)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise InputError(f"{name} must have shape (N, {self.dim}), got {x.shape}")
        return np.ascontiguousarray(self.clamp(x))

    # ------------------------------------------------------------------ fields
    def check_field(self, u, name: str = "u") -> np.ndarray:
        """Return ``u`` as a finite float64 array of shape ``grid.shape`` (a flat vector is reshaped)."""
        arr = as_finite_array(u, name)
        if arr.shape == (self.n_cells,):
            arr = arr.reshape(self._shape)
        if arr.shape != self._shape:
            raise InputError(f"{name} must have shape {self._shape} (or ({self.n_cells},)), got {arr.shape}")
        return np.ascontiguousarray(arr)

    def integrate(self, u) -> float:
        """Midpoint-rule integral ``sum(u) * dx^d`` of a cell field."""
        return float(self.check_field(u).sum() * self.cell_volume)

    def gradient(self, u) -> np.ndarray:
        """``(*shape, d)`` finite-difference gradient at the cell centres [unit of u / m].

        Central differences inside, second-order one-sided differences at the outermost cells
        (first order along an axis with 2 cells, zero along an axis with 1 cell).
        """
        u = self.check_field(u)
        out = np.empty(self._shape + (self.dim,))
        for ax in range(self.dim):
            out[..., ax] = _axis_gradient(u, ax, self._dx)
        return out

    def interpolate(self, u, points, *, check: bool = True) -> np.ndarray:
        """Multilinear interpolation of the cell field ``u`` at ``points`` ``(..., d)`` -> ``(...,)``.

        Exact for fields that are (multi)linear in the coordinates; points outside the hull of
        the cell centres take the value at their clamped position. ``check=False`` skips the
        NaN scan of ``u`` (for control loops that own a C-contiguous float64 field of the right
        shape).
        """
        u = self.check_field(u) if check else self._fast_field(u)
        p, batch = self._as_query(points)
        s = (p - self._origin) / self._dx - 0.5
        if self.dim == 2:
            out = _interp2(u, s)
        else:
            out = _interp3(u, s)
        return out.reshape(batch)

    def _fast_field(self, u) -> np.ndarray:
        if isinstance(u, np.ndarray) and u.shape == self._shape and u.dtype == np.float64 and u.flags.c_contiguous:
            return u
        return self.check_field(u)

    def interpolate_gradient(self, u, points, *, check: bool = True) -> np.ndarray:
        """Gradient of ``u`` at ``points`` ``(..., d)`` -> ``(..., d)`` [unit of u / m].

        Multilinear interpolation of the finite-difference gradients of :meth:`gradient`
        (computed on the fly at the 4 / 8 surrounding centres only, so the cost does not
        grow with the grid size). ``check`` as in :meth:`interpolate`.
        """
        u = self.check_field(u) if check else self._fast_field(u)
        p, batch = self._as_query(points)
        s = (p - self._origin) / self._dx - 0.5
        if self.dim == 2:
            out = _interp_grad2(u, s, self._dx)
        else:  # the one-pass kernel; its value output is a scratch buffer here
            out = np.empty((p.shape[0], 3))
            _interp_vg3(u, s, self._dx, np.empty(p.shape[0]), out)
        return out.reshape(*batch, self.dim)

    def interpolate_with_gradient(self, u, points, *, check: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(value (...,), gradient (..., d))`` at ``points`` in one pass (same values as
        :meth:`interpolate` and :meth:`interpolate_gradient`)."""
        u = self.check_field(u) if check else self._fast_field(u)
        p, batch = self._as_query(points)
        s = (p - self._origin) / self._dx - 0.5
        val = np.empty(p.shape[0])
        grad = np.empty((p.shape[0], self.dim))
        if self.dim == 2:
            val[:] = _interp2(u, s)
            grad[:] = _interp_grad2(u, s, self._dx)
        else:
            _interp_vg3(u, s, self._dx, val, grad)
        return val.reshape(batch), grad.reshape(*batch, self.dim)

    # ------------------------------------------------------------------ operators
    @property
    def operator_cache(self) -> dict:
        """Per-grid cache of derived operators, filled by :mod:`heatfields.operators`."""
        return self._cache

    laplacian = laplacian_moved


def _axis_gradient(u: np.ndarray, ax: int, dx: float) -> np.ndarray:
    n = u.shape[ax]
    g = np.zeros_like(u)
    if n == 1:
        return g
    v = np.moveaxis(u, ax, 0)
    gv = np.moveaxis(g, ax, 0)
    if n == 2:
        gv[0] = gv[1] = (v[1] - v[0]) / dx
        return g
    gv[1:-1] = (v[2:] - v[:-2]) / (2 * dx)
    gv[0] = (-3 * v[0] + 4 * v[1] - v[2]) / (2 * dx)
    gv[-1] = (3 * v[-1] - 4 * v[-2] + v[-3]) / (2 * dx)
    return g


# ---------------------------------------------------------------------- kernels
@njit
def _corner(s, n):
    """Lower corner index, upper index and weight along one axis for continuous index s."""
    if s < 0.0:
        s = 0.0
    if s > n - 1:
        s = n - 1.0
    i0 = int(np.floor(s))
    if i0 > n - 2:
        i0 = n - 2
    if i0 < 0:
        i0 = 0
    i1 = i0 + 1
    if i1 > n - 1:
        i1 = n - 1
    t = s - i0
    if t < 0.0:
        t = 0.0
    if t > 1.0:
        t = 1.0
    return i0, i1, t


@njit
def _grad_axis2(u, i, j, ax, dx):
    if ax == 0:
        n = u.shape[0]
        if n == 1:
            return 0.0
        if n == 2:
            return (u[1, j] - u[0, j]) / dx
        if i == 0:
            return (-3.0 * u[0, j] + 4.0 * u[1, j] - u[2, j]) / (2.0 * dx)
        if i == n - 1:
            return (3.0 * u[n - 1, j] - 4.0 * u[n - 2, j] + u[n - 3, j]) / (2.0 * dx)
        return (u[i + 1, j] - u[i - 1, j]) / (2.0 * dx)
    n = u.shape[1]
    if n == 1:
        return 0.0
    if n == 2:
        return (u[i, 1] - u[i, 0]) / dx
    if j == 0:
        return (-3.0 * u[i, 0] + 4.0 * u[i, 1] - u[i, 2]) / (2.0 * dx)
    if j == n - 1:
        return (3.0 * u[i, n - 1] - 4.0 * u[i, n - 2] + u[i, n - 3]) / (2.0 * dx)
    return (u[i, j + 1] - u[i, j - 1]) / (2.0 * dx)


@njit
def _grad_axis3(u, i, j, k, ax, dx):
    if ax == 0:
        n = u.shape[0]
        if n == 1:
            return 0.0
        if n == 2:
            return (u[1, j, k] - u[0, j, k]) / dx
        if i == 0:
            return (-3.0 * u[0, j, k] + 4.0 * u[1, j, k] - u[2, j, k]) / (2.0 * dx)
        if i == n - 1:
            return (3.0 * u[n - 1, j, k] - 4.0 * u[n - 2, j, k] + u[n - 3, j, k]) / (2.0 * dx)
        return (u[i + 1, j, k] - u[i - 1, j, k]) / (2.0 * dx)
    if ax == 1:
        n = u.shape[1]
        if n == 1:
            return 0.0
        if n == 2:
            return (u[i, 1, k] - u[i, 0, k]) / dx
        if j == 0:
            return (-3.0 * u[i, 0, k] + 4.0 * u[i, 1, k] - u[i, 2, k]) / (2.0 * dx)
        if j == n - 1:
            return (3.0 * u[i, n - 1, k] - 4.0 * u[i, n - 2, k] + u[i, n - 3, k]) / (2.0 * dx)
        return (u[i, j + 1, k] - u[i, j - 1, k]) / (2.0 * dx)
    n = u.shape[2]
    if n == 1:
        return 0.0
    if n == 2:
        return (u[i, j, 1] - u[i, j, 0]) / dx
    if k == 0:
        return (-3.0 * u[i, j, 0] + 4.0 * u[i, j, 1] - u[i, j, 2]) / (2.0 * dx)
    if k == n - 1:
        return (3.0 * u[i, j, n - 1] - 4.0 * u[i, j, n - 2] + u[i, j, n - 3]) / (2.0 * dx)
    return (u[i, j, k + 1] - u[i, j, k - 1]) / (2.0 * dx)


@njit
def _interp2(u, s):
    m = s.shape[0]
    out = np.empty(m)
    nx, ny = u.shape
    for p in range(m):
        i0, i1, tx = _corner(s[p, 0], nx)
        j0, j1, ty = _corner(s[p, 1], ny)
        out[p] = (
            (1 - tx) * ((1 - ty) * u[i0, j0] + ty * u[i0, j1])
            + tx * ((1 - ty) * u[i1, j0] + ty * u[i1, j1])
        )
    return out


@njit
def _interp3(u, s):
    m = s.shape[0]
    out = np.empty(m)
    nx, ny, nz = u.shape
    for p in range(m):
        i0, i1, tx = _corner(s[p, 0], nx)
        j0, j1, ty = _corner(s[p, 1], ny)
        k0, k1, tz = _corner(s[p, 2], nz)
        c00 = (1 - tz) * u[i0, j0, k0] + tz * u[i0, j0, k1]
        c01 = (1 - tz) * u[i0, j1, k0] + tz * u[i0, j1, k1]
        c10 = (1 - tz) * u[i1, j0, k0] + tz * u[i1, j0, k1]
        c11 = (1 - tz) * u[i1, j1, k0] + tz * u[i1, j1, k1]
        out[p] = (1 - tx) * ((1 - ty) * c00 + ty * c01) + tx * ((1 - ty) * c10 + ty * c11)
    return out


@njit
def _interp_grad2(u, s, dx):
    m = s.shape[0]
    out = np.empty((m, 2))
    nx, ny = u.shape
    for p in range(m):
        i0, i1, tx = _corner(s[p, 0], nx)
        j0, j1, ty = _corner(s[p, 1], ny)
        w00 = (1 - tx) * (1 - ty)
        w01 = (1 - tx) * ty
        w10 = tx * (1 - ty)
        w11 = tx * ty
        for ax in range(2):
            out[p, ax] = (
                w00 * _grad_axis2(u, i0, j0, ax, dx)
                + w01 * _grad_axis2(u, i0, j1, ax, dx)
                + w10 * _grad_axis2(u, i1, j0, ax, dx)
                + w11 * _grad_axis2(u, i1, j1, ax, dx)
            )
    return out


@njit
def _interp_vg3(u, s, dx, val, out):
    m = s.shape[0]
    nx, ny, nz = u.shape
    for p in range(m):
        i0, i1, tx = _corner(s[p, 0], nx)
        j0, j1, ty = _corner(s[p, 1], ny)
        k0, k1, tz = _corner(s[p, 2], nz)
        v = 0.0
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        for a in range(2):
            ii = i0 if a == 0 else i1
            wa = (1 - tx) if a == 0 else tx
            for b in range(2):
                jj = j0 if b == 0 else j1
                wb = (1 - ty) if b == 0 else ty
                for c in range(2):
                    kk = k0 if c == 0 else k1
                    wc = (1 - tz) if c == 0 else tz
                    w = wa * wb * wc
                    v += w * u[ii, jj, kk]
                    g0 += w * _grad_axis3(u, ii, jj, kk, 0, dx)
                    g1 += w * _grad_axis3(u, ii, jj, kk, 1, dx)
                    g2 += w * _grad_axis3(u, ii, jj, kk, 2, dx)
        val[p] = v
        out[p, 0] = g0
        out[p, 1] = g1
        out[p, 2] = g2
