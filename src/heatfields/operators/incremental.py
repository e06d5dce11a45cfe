"""Incremental updates of the fast point-cloud Laplacian when part of a scan changes.

A point's contribution to ``C`` and ``M`` (:mod:`heatfields.operators.fastlaplacian`) is its
Delaunay fan, which depends only on its ``n_neighbors`` nearest points and its PCA normal (from
its ``k_normals`` nearest; the sign of the normal does not change the fan). When points are
removed or added, only the fans of the *affected* points change: those whose neighbour list
changed (a removed point was in it, or an added point is closer than its farthest neighbour)
and the added points. :meth:`FastLaplacianUpdater.update` recomputes their neighbours, normals
and fans, subtracts the old fans' cotangent terms and adds the new ones::

    C_new = P (C_old - C(T_old[affected])) P^T + C(T_new[affected])

(``P`` drops removed rows and appends the added ones), the same for the masses. The result
equals a rebuild from scratch (tested to 1e-8) as long as the mollification shift is zero
before and after (every fan triangle satisfies the triangle inequality by more than
``delta``); otherwise the whole soup is re-assembled from the stored fans (still exact).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .._validation import as_index_array, as_points, check_int
from ..errors import GeometryError
from ..spatial import KDTree
from .fastlaplacian import fan_triangles, triangle_soup_laplacian
from .laplacian import Laplacian

__all__ = ["FastLaplacianUpdater", "LaplacianUpdate"]


class LaplacianUpdate:
    """What one :meth:`FastLaplacianUpdater.update` changed.

    Attributes:
        kept: ``(N_kept,)`` old indices of the surviving points (they come first, in order).
        n_added: number of appended points (new indices ``N_kept ..``).
        affected: ``(A,)`` new indices whose fans were recomputed (added points included).
        touched: ``(S,)`` new indices whose rows of ``C`` or ``M`` may have changed.
        touched_old: ``(S_old,)`` old indices whose rows may have changed (removed included).
        local: True when the update was local, False when the soup was re-assembled.
    """

    def __init__(self, kept, n_added, affected, touched, touched_old, local):
        self.kept = kept
        self.n_added = n_added
        self.affected = affected
        self.touched = touched
        self.touched_old = touched_old
        self.local = local


class FastLaplacianUpdater:
    """The fast Laplacian of a changing point set, updated locally.

    Args:
        points: ``(N, 3)`` positions [m].
        n_neighbors: fan neighbourhood (as :func:`~heatfields.operators.laplacian` ``method="fast"``).
        k_normals: neighbourhood of the PCA normals (``PointCloud.k``, default 16).
        mollify_factor: edge-length shift relative to the mean edge length.

    ``laplacian`` equals ``laplacian(PointCloud(points), method="fast")`` (same ``k``) and stays
    equal to the rebuild after each :meth:`update`.
    """

    def __init__(self, points, n_neighbors: int = 30, k_normals: int = 16, mollify_factor: float = 1e-5):
        from ..geometry.pointcloud import pca_normals

        self._pca = pca_normals
        self.nn = check_int(n_neighbors, "n_neighbors", minimum=3)
        self.kn = check_int(k_normals, "k_normals", minimum=4)
        self.mollify_factor = float(mollify_factor)
        P = as_points(points, "points")
        if P.shape[0] <= max(self.nn, self.kn):
            raise GeometryError(f"{P.shape[0]} points are too few for n_neighbors={self.nn}")
        self.points = P
        self.tree = KDTree(P)
        self.kq = max(self.nn, self.kn - 1) + 1
        self.dist, self.idx = self.tree.query(P, self.kq)
        self.normals = pca_normals(P, self.idx[:, : self.kn])
        T = fan_triangles(P, self.normals, self.idx[:, : self.nn + 1])
        self.T = T
        self.C, self.m = triangle_soup_laplacian(P, T, self.mollify_factor)
        self._local_ok = self._eps_is_zero(P, T)

    @property
    def n(self) -> int:
        return self.points.shape[0]

    @property
    def laplacian(self) -> Laplacian:
        """The current :class:`~heatfields.operators.laplacian.Laplacian` (``h`` = mean nearest-neighbour spacing)."""
        return Laplacian(C=self.C, M=sp.diags(self.m).tocsr(), kind="pointcloud", h=float(np.mean(self.dist[:, 1])))

    def _eps_is_zero(self, P, T) -> bool:
        if self.mollify_factor <= 0 or T.shape[0] == 0:
            return True
        a = np.linalg.norm(P[T[:, 2]] - P[T[:, 1]], axis=1)
        b = np.linalg.norm(P[T[:, 0]] - P[T[:, 2]], axis=1)
        c = np.linalg.norm(P[T[:, 1]] - P[T[:, 0]], axis=1)
        delta = self.mollify_factor * float(np.mean(np.concatenate([a, b, c])))
        slack = np.minimum(np.minimum(a + b - c, b + c - a), c + a - b)
        return bool(np.min(slack) > delta)

    def update(self, remove=(), add=None) -> LaplacianUpdate:
        """Remove the points ``remove`` (old indices) and append ``add`` ``(A, 3)``; update the
        neighbour lists, normals, fans, ``C`` and ``M`` of the affected points only."""
        N = self.n
        rem = as_index_array(remove, N, "remove") if np.size(remove) else np.zeros(0, dtype=np.int64)
        add_p = np.zeros((0, 3)) if add is None or np.size(add) == 0 else as_points(add, "add")
        removed = np.zeros(N, dtype=bool)
        removed[rem] = True
        kept = np.flatnonzero(~removed)
        Nn = kept.size + add_p.shape[0]
        if Nn <= self.kq:
            raise GeometryError(f"the update leaves {Nn} points, too few for n_neighbors={self.nn}")
        old_to_new = -np.ones(N, dtype=np.int64)
        old_to_new[kept] = np.arange(kept.size)
        P_new = np.vstack([self.points[kept], add_p])
        tree = KDTree(P_new)
        # affected old points: a removed point in the neighbour list, or an added point closer
        # than the farthest neighbour
        aff_old = removed[self.idx].any(axis=1) & ~removed
        if add_p.shape[0]:
            rmax = float(self.dist[:, -1].max())
            near = self.tree.query_ball(add_p, rmax)
            cand = np.unique(np.concatenate([np.asarray(c, dtype=np.int64) for c in near] + [np.zeros(0, np.int64)]))
            cand = cand[~removed[cand]]
            if cand.size:
                dmin = KDTree(add_p).query(self.points[cand], 1)[0]
                aff_old[cand[dmin < self.dist[cand, -1]]] = True
        aff_new = np.concatenate([old_to_new[np.flatnonzero(aff_old)], np.arange(kept.size, Nn)])
        # new neighbour lists / normals for the affected points
        d_new = self.dist[kept].copy()
        i_new = old_to_new[self.idx[kept]]
        d_new = np.vstack([d_new, np.zeros((add_p.shape[0], self.kq))])
        i_new = np.vstack([i_new, np.zeros((add_p.shape[0], self.kq), dtype=np.int64)])
        if aff_new.size:
            da, ia = tree.query(P_new[aff_new], self.kq)
            d_new[aff_new], i_new[aff_new] = da, ia
        n_new = np.vstack([self.normals[kept], np.zeros((add_p.shape[0], 3))])
        if aff_new.size:
            n_new[aff_new] = self._pca(P_new, i_new[aff_new, : self.kn])
        # fans: drop those centred on removed or affected old points, add the recomputed ones
        centre = self.T[:, 0]
        drop = removed[centre] | aff_old[centre]
        T_keep = old_to_new[self.T[~drop]]
        T_aff = fan_triangles(P_new, n_new[aff_new], i_new[aff_new, : self.nn + 1], centres=aff_new)
        T_new = np.vstack([T_keep, T_aff])
        local = self._local_ok and self._eps_is_zero(P_new, T_new)
        touched_old = np.unique(self.T[drop].reshape(-1))
        if local:
            C_sub, m_sub = triangle_soup_laplacian(self.points, self.T[drop], 0.0)
            Pm = sp.csr_matrix((np.ones(kept.size), (np.arange(kept.size), kept)), shape=(Nn, N))
            C_mid = Pm @ (self.C - C_sub) @ Pm.T
            C_add, m_add = triangle_soup_laplacian(P_new, T_aff, 0.0)
            C = (C_mid + C_add).tocsr()
            C.eliminate_zeros()
            m = np.concatenate([(self.m - m_sub)[kept], np.zeros(add_p.shape[0])]) + m_add
        else:
            C, m = triangle_soup_laplacian(P_new, T_new, self.mollify_factor)
        C.sort_indices()
        if np.any(m <= 0):
            raise GeometryError(f"{int(np.sum(m <= 0))} points received zero area after the update")
        self.points, self.tree, self.dist, self.idx, self.normals = P_new, tree, d_new, i_new, n_new
        self.T, self.C, self.m, self._local_ok = T_new, C, m, local
        if local:
            touched = np.unique(np.concatenate([old_to_new[touched_old[~removed[touched_old]]], T_aff.reshape(-1)]))
        else:  # the mollification shift moved every edge length: every row may have changed
            touched, touched_old = np.arange(Nn), np.arange(N)
        return LaplacianUpdate(kept, add_p.shape[0], aff_new, touched, touched_old, local)

