"""k-d tree wrapper: pykdtree when installed (faster, OpenMP), scipy's cKDTree otherwise.

Both return Euclidean distances and int64 indices with the same shapes.
"""

from __future__ import annotations

import numpy as np

__all__ = ["KDTree", "kdtree_backend"]

try:  # pragma: no cover - depends on the environment
    from pykdtree.kdtree import KDTree as _PyKDTree

    _BACKEND = "pykdtree"
except Exception:  # pragma: no cover
    _PyKDTree = None
    _BACKEND = "scipy.cKDTree"


_SMALL_BATCH = 64  # queries below which scipy's cKDTree (no thread start-up) is faster


def kdtree_backend() -> str:
    """Name of the active k-d tree backend."""
    return _BACKEND


class KDTree:
    """Nearest-neighbour index over ``(N, 3)`` points (or ``(N, d)``).

    ``query(x, k)`` returns ``(dist, idx)``; with ``k == 1`` both have shape ``(Q,)``,
    otherwise ``(Q, k)``. Distances are Euclidean, indices int64.
    """

    def __init__(self, points: np.ndarray, backend: str | None = None):
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.backend = backend or _BACKEND
        if self.backend == "pykdtree" and _PyKDTree is not None:
            self._tree = _PyKDTree(self.points, leafsize=16)
        else:
            from scipy.spatial import cKDTree

            self.backend = "scipy.cKDTree"
            self._tree = cKDTree(self.points)

    def query(self, x: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(x, dtype=np.float64)
        single = x.ndim == 1
        if single:
            x = x[None, :]
        k = int(min(k, self.points.shape[0]))
        if self.backend == "pykdtree" and x.shape[0] < _SMALL_BATCH:
            # pykdtree pays an OpenMP start-up per call (measured 0.2-20 ms for one query
            # under load vs 16 us for cKDTree); small batches go to a scipy tree built lazily
            d, i = self._small_tree().query(x, k=k)
            i = np.asarray(i, dtype=np.int64)
        elif self.backend == "pykdtree":
            d, i = self._tree.query(x, k=k)
            d = np.asarray(d, dtype=np.float64)
            i = np.asarray(i, dtype=np.int64)
        else:
            d, i = self._tree.query(x, k=k, workers=-1)
            i = np.asarray(i, dtype=np.int64)
        if k == 1:
            d = d.reshape(-1)
            i = i.reshape(-1)
        if single:
            return d[0], i[0]
        return d, i

    def _small_tree(self):
        if not hasattr(self, "_ckd"):
            from scipy.spatial import cKDTree

            self._ckd = self._tree if self.backend != "pykdtree" else cKDTree(self.points)
        return self._ckd

    def query_ball(self, x: np.ndarray, r: float) -> list:
        """Indices within radius ``r`` of each query (scipy backend, built lazily)."""
        return self._small_tree().query_ball_point(np.asarray(x, dtype=np.float64), r)
