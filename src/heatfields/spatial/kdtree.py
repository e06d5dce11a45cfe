"""k-d tree wrapper: pykdtree when installed (faster, OpenMP), scipy's cKDTree otherwise.

Both return Euclidean distances and int64 indices with the same shapes, always in the order
``(dist, idx)``. The one small-batch policy of the package lives here: batches of at most
:data:`SMALL_BATCH` queries go to a scipy tree (built lazily), larger ones to pykdtree.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["KDTree", "SMALL_BATCH", "kdtree_backend"]

try:  # pragma: no cover - depends on the environment
    from pykdtree.kdtree import KDTree as _PyKDTree

    _BACKEND = "pykdtree"
except Exception:  # pragma: no cover
    _PyKDTree = None  # type: ignore[assignment,misc]
    _BACKEND = "scipy.cKDTree"


#: Query batches of at most this many points are answered by scipy's cKDTree: pykdtree pays an
#: OpenMP start-up per call (measured 0.2 ms idle, up to 20 ms on a loaded machine, against
#: 16 us for one cKDTree query), which dominates control-loop sized batches.
SMALL_BATCH = 4096


def kdtree_backend() -> str:
    """Name of the active k-d tree backend."""
    return _BACKEND


class KDTree:
    """Nearest-neighbour index over ``(N, 3)`` points (or ``(N, d)``).

    ``query(x, k)`` returns ``(dist, idx)``; with ``k == 1`` both have shape ``(Q,)``,
    otherwise ``(Q, k)``; a single ``(d,)`` query drops the leading axis. Distances are
    Euclidean, indices int64. Batches of at most :data:`SMALL_BATCH` queries are answered by
    scipy's cKDTree, larger ones by the backend (each tree is built on first use).
    """

    def __init__(self, points: np.ndarray, backend: str | None = None):
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.backend = backend or _BACKEND
        if self.backend != "pykdtree" or _PyKDTree is None:
            self.backend = "scipy.cKDTree"
        self._pyk: Any = None
        self._ckd: Any = None

    @property
    def n(self) -> int:
        """Number of indexed points."""
        return self.points.shape[0]

    def query(self, x: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(x, dtype=np.float64)
        single = x.ndim == 1
        if single:
            x = x[None, :]
        k = int(min(k, self.points.shape[0]))
        if self.backend == "pykdtree" and x.shape[0] > SMALL_BATCH:
            if self._pyk is None:
                self._pyk = _PyKDTree(self.points, leafsize=16)
            d, i = self._pyk.query(x, k=k)
            d = np.asarray(d, dtype=np.float64)
        elif self.backend == "pykdtree":
            d, i = self._small_tree().query(x, k=k)  # no thread start-up (see SMALL_BATCH)
        else:
            d, i = self._small_tree().query(x, k=k, workers=1 if x.shape[0] <= SMALL_BATCH else -1)
        i = np.asarray(i, dtype=np.int64)
        if k == 1:
            d = d.reshape(-1)
            i = i.reshape(-1)
        if single:
            return d[0], i[0]
        return d, i

    def _small_tree(self):
        if self._ckd is None:
            from scipy.spatial import cKDTree

            self._ckd = cKDTree(self.points)
        return self._ckd

    def query_ball(self, x: np.ndarray, r: float) -> list:
        """Indices within radius ``r`` of each query (scipy tree, built lazily)."""
        return self._small_tree().query_ball_point(np.asarray(x, dtype=np.float64), r)

    def query_pairs(self, r: float) -> np.ndarray:
        """``(P, 2)`` int64 index pairs ``i < j`` of indexed points closer than ``r``."""
        return np.asarray(self._small_tree().query_pairs(r, output_type="ndarray"), dtype=np.int64).reshape(-1, 2)
