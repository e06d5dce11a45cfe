"""The surface agent every point-cloud controller drives, and its neighbour index."""

from __future__ import annotations

import numpy as np

from ..._validation import as_finite_array, check_int, check_nonnegative, check_positive
from ...errors import InputError
from ...spatial.voxel import VoxelIndex
from ._kernels import _advance, _locate
from .base import array_readout, as_cloud

__all__ = ["SurfaceAgent", "SurfaceIndex"]

#: the agent's exact voxel-grid kNN index (:class:`heatfields.spatial.VoxelIndex`)
SurfaceIndex = VoxelIndex


class SurfaceAgent:
    """A second-order point agent (unit mass) that lives on a point-cloud surface.

    Shared by PC-HEDAC and the baselines so that all methods have the same dynamics:
    ``locate()`` finds the ``n_neighbors`` nearest points, fits the tangent plane, projects the
    agent onto it (Eq. 4.18) and applies the boundary guard; ``advance(force)`` integrates
    ``dv/dt = force - damping v`` for one step ``dt`` with the velocity kept tangent and
    ``|v| <= max_speed``.

    Args:
        cloud: a :class:`~heatfields.PointCloud` (or ``(N, 3)`` points [m]).
        start: start position ``(3,)`` [m] or a point index; default: the point nearest the
            centroid. Must lie within ``start_tolerance`` of the cloud.
        n_neighbors: ``K`` (>= 10 for the cubic fit).
        dt: control period [s].
        max_speed: speed limit [m/s] (default ``0.5 h / dt``: half a spacing per step).
        damping: viscous damping [1/s] (unit mass).
        max_offset: optional leash [m]: largest allowed distance to the nearest cloud point
            (default None: no leash). The open-boundary guard needs no distance: it acts when
            the agent lies outside its neighbours' tangent hull (see :mod:`heatfields.ergodic.surface`,
            "Open boundaries"). A global distance bound fires in merely sparse regions of a
            scan and pins the agent there.
        hole_factor: inside its neighbours' hull (a notch of the rim, a gap between pieces) the
            agent stays within this many local spacings (the mean nearest-neighbour distance
            of its neighbours) of the nearest point (default 2; the farthest a point of a
            regularly sampled patch is from its nearest sample is about 0.7 spacings; 0
            disables).
        start_tolerance: largest accepted start distance to the cloud [m] (default ``3 h``).
    """

    def __init__(self, cloud, start=None, *, n_neighbors: int = 32, dt: float = 0.1, max_speed: float | None = None,
                 damping: float = 1.0, max_offset: float | None = None, start_tolerance: float | None = None,
                 search_neighbors: int | None = None, hole_factor: float = 2.0):
        self.cloud = as_cloud(cloud)
        N = self.cloud.n_points
        self.K = check_int(n_neighbors, "n_neighbors", minimum=10, maximum=N)
        self.K_search = self.K if search_neighbors is None else max(self.K, check_int(search_neighbors, "search_neighbors", minimum=1, maximum=N))
        self.h = float(self.cloud.h)
        self.dt = check_positive(dt, "dt")
        self.max_speed = 0.5 * self.h / self.dt if max_speed is None else check_positive(max_speed, "max_speed")
        self.damping = check_nonnegative(damping, "damping")
        self.max_offset = 0.0 if max_offset is None else check_positive(max_offset, "max_offset")
        self.hole_factor = check_nonnegative(hole_factor, "hole_factor")
        self.start_tolerance = 3.0 * self.h if start_tolerance is None else check_positive(start_tolerance, "start_tolerance")
        self._P = np.ascontiguousarray(self.cloud.points, dtype=np.float64)
        self._normals = np.ascontiguousarray(self.cloud.normals, dtype=np.float64)
        #: nearest-neighbour distance of each point [m] (the local spacing of the hole leash)
        self._spacing = np.ascontiguousarray(self.cloud.tree.query(self._P, k=2)[0][:, 1], dtype=np.float64)
        self.index = VoxelIndex(self._P, self.K_search, tree=self.cloud.tree)
        self._idx = np.empty(self.K_search, dtype=np.int64)
        self._d2 = np.empty(self.K_search)
        self._xr = np.empty(3)
        self._n = np.empty(3)
        self._t1 = np.empty(3)
        self._t2 = np.empty(3)
        self._xpar = np.empty(3)
        self._out = np.zeros(3)
        self.reset(start)

    # -------------------------------------------------------------- state
    def _resolve_start(self, start) -> np.ndarray:
        P = self._P
        if start is None:
            _, i = self.cloud.nearest(self.cloud.centroid)
            return P[int(i[0])].copy()
        arr = np.asarray(start)
        if arr.ndim == 0:
            if arr.dtype.kind not in "iu":
                raise InputError(f"start must be a point index (int) or a position (3,) [m], got {start!r}")
            i = check_int(int(arr), "start index", minimum=0, maximum=self.cloud.n_points - 1)
            return P[i].copy()
        x = as_finite_array(start, "start", shape=(3,))
        d, _ = self.cloud.nearest(x)
        if float(d[0]) > self.start_tolerance:
            raise InputError(
                f"the start position is {float(d[0]):.4g} m from the nearest cloud point, more than "
                f"start_tolerance={self.start_tolerance:.4g} m (3 spacings, h={self.h:.4g} m): start the agent "
                "on the surface (e.g. at a cloud point) or raise start_tolerance"
            )
        return x.copy()

    def reset(self, start=None, velocity=None) -> None:
        """Place the agent at ``start`` (see the class docstring) with ``velocity`` (default 0)."""
        self.x = self._resolve_start(start)
        self.v = np.zeros(3) if velocity is None else as_finite_array(velocity, "velocity", shape=(3,)).copy()
        self.guard_count = 0
        self.index.warm[3] = -1.0
        self.locate()

    def locate(self, update: bool = True) -> np.ndarray:
        """Neighbours, tangent plane and projected position of the agent; returns the position.

        With ``update=False`` the agent's state (``x``, ``v``) is left untouched and only the
        read-outs (``position``, ``normal``, ``neighbors``, ...) are refreshed.
        """
        x = self.x if update else self.x.copy()
        v = self.v if update else self.v.copy()
        g = int(_locate(x, v, self.K_search, self.K, self._P, self._normals, self.index.cell_start, self.index.cell_points,
                        self.index.origin, self.index.cell_size, self.index.dims, self.max_offset,
                        self.index.scratch_d2, self.index.scratch_idx, self.index.warm if update else self.index.warm.copy(), self._idx,
                        self._d2, self._xr, self._n, self._t1, self._t2, self._xpar, self._out,
                        self._spacing, self.hole_factor))
        if update:
            self.guard_count += g
            self.x[:] = self._xpar
        return self._xpar.copy()

    def advance(self, force) -> np.ndarray:
        """One step of ``dv/dt = force - damping v`` (force [m/s^2], projected tangent)."""
        f = np.ascontiguousarray(as_finite_array(force, "force", shape=(3,)))
        out = np.empty(3)
        _advance(self._xpar, self.v, f, self._n, self.dt, 1.0, self.damping, self.max_speed, out)
        self.x[:] = out
        return self.locate()

    position = array_readout("_xpar", "Projected agent position ``x^par`` (3,) [m].")
    normal = array_readout("_n", "Unit surface normal at the agent (3,) (the orientation target).")

    @property
    def tangent_basis(self) -> np.ndarray:
        """``(3, 2)`` columns ``t1, t2`` of the local tangent plane."""
        return np.stack([self._t1, self._t2], axis=1)

    neighbors = array_readout("_idx", """Indices ``(K_search,)`` of the agent's neighbourhood, nearest first (the first ``K``
        define the tangent plane and the gradient fit).""")

    def orientation(self) -> np.ndarray:
        """Target frame ``R_world_tool`` (3, 3): z = surface normal, x = velocity direction
        projected on the tangent plane (``t1`` when at rest), right-handed."""
        return _orientation(self._n, self.v, self._t1)


def _orientation(n, v, t1) -> np.ndarray:
    x = v - np.dot(v, n) * n
    nx = np.linalg.norm(x)
    x = t1 if nx < 1e-12 else x / nx
    y = np.cross(n, x)
    return np.stack([x, y, n], axis=1)
