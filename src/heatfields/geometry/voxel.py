"""Voxel-grid down-sampling with row provenance, and the units check of a loaded cloud.

:func:`voxel_downsample` replaces the points of each occupied cube of side ``size`` by their
centroid and keeps, for every output point, the row of one *representative* input point (the
one nearest the centroid), so results can still be traced to rows of the input file.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_points, check_positive
from ..errors import InputError

__all__ = ["voxel_downsample", "VoxelResult", "MM_DIAGONAL_M", "looks_like_millimetres"]

#: a bounding-box diagonal above this [m] looks like a millimetre scan read as metres (a
#: hand-held or table-top scan is 0.01-5 m across; 20 m would be a building)
MM_DIAGONAL_M = 20.0


class VoxelResult:
    """Output of :func:`voxel_downsample`.

    Attributes:
        points: ``(M, 3)`` voxel centroids [m].
        rows: ``(M,)`` int64, the input row of each voxel's representative point (the point
            nearest its centroid); ``points[i]`` summarises input rows ``members(i)``.
        inverse: ``(N,)`` int64, the voxel of every input point.
        counts: ``(M,)`` points per voxel.
        size: the voxel side [m].
    """

    def __init__(self, points, rows, inverse, counts, size):
        self.points, self.rows, self.inverse, self.counts, self.size = points, rows, inverse, counts, size

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    def members(self, i: int) -> np.ndarray:
        """Input rows that fell into output point ``i``."""
        return np.flatnonzero(self.inverse == int(i))


def voxel_downsample(points, size: float) -> VoxelResult:
    """Down-sample ``points`` ``(N, 3)`` [m] on a grid of cubes of side ``size`` [m]: one point
    per occupied cube, at the centroid of its points. O(N log N) (one sort of the cube keys).

    Raises:
        InputError: ``size`` not a positive finite number, or so small that the grid would
            need more than 2**62 cells per axis.
    """
    P = as_points(points, "points")
    size = check_positive(size, "voxel size")
    lo = P.min(axis=0)
    span = (P.max(axis=0) - lo) / size
    if not np.all(np.isfinite(span)) or float(span.max()) >= 2.0**20:
        # 2**20 cells per axis packs into one int64 key; finer grids use lexicographic rows
        if not np.all(np.isfinite(span)) or float(span.max()) >= 2.0**62:
            raise InputError(f"voxel size {size:g} m is too small for a cloud {float((P.max(0) - lo).max()):.3g} m "
                             "across; give a size near the point spacing or larger")
        cells = np.floor((P - lo) / size).astype(np.int64)
        _, first, inverse, counts = np.unique(cells, axis=0, return_index=True, return_inverse=True,
                                              return_counts=True)
    else:
        cells = np.floor((P - lo) / size).astype(np.int64)
        key = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1).astype(np.int64)
    M = counts.size
    cen = np.empty((M, 3))
    for a in range(3):
        cen[:, a] = np.bincount(inverse, weights=P[:, a], minlength=M) / counts
    d2 = np.einsum("ij,ij->i", P - cen[inverse], P - cen[inverse])
    order = np.lexsort((d2, inverse))  # by voxel, nearest first
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    rows = order[starts].astype(np.int64)
    return VoxelResult(cen, rows, inverse, counts.astype(np.int64), float(size))


def looks_like_millimetres(points) -> tuple[bool, float]:
    """``(suspect, diagonal)``: True when the bounding-box diagonal exceeds
    :data:`MM_DIAGONAL_M` metres, i.e. the coordinates are probably millimetres."""
    P = np.asarray(points, dtype=np.float64)
    diag = float(np.linalg.norm(np.nanmax(P, axis=0) - np.nanmin(P, axis=0))) if P.size else 0.0
    return diag > MM_DIAGONAL_M, diag
