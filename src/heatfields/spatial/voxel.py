"""Exact k-nearest neighbours in a uniform voxel grid, callable from numba kernels.

:class:`VoxelIndex` bins a cloud into cubic cells once (about half the typical ``k``-th
neighbour distance wide); :func:`voxel_knn` answers one exact ``k``-nearest query from those
cells inside compiled code, warm-started from the previous query of the same moving agent (the
previous ``k`` neighbours bound the new ``k``-th distance, so one ball query plus a selection is
exact). :func:`select_smallest` is the in-place quickselect it uses. The surface ergodic
controllers (:mod:`heatfields.ergodic.surface`) run it once per control step.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit
from .._validation import as_finite_array, as_points, check_int

__all__ = ["VoxelIndex", "voxel_knn", "select_smallest"]


@njit
def select_smallest(d2, idx, n, K):
    """Reorder ``d2[:n]`` (and ``idx``) so that its ``K`` smallest values occupy ``[:K]``."""
    lo = 0
    hi = n - 1
    target = K - 1
    while lo < hi:
        mid = (lo + hi) // 2
        a = d2[lo]
        b = d2[mid]
        c = d2[hi]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
        if a > b:
            b = a
        pivot = b
        i = lo
        j = hi
        while i <= j:
            while d2[i] < pivot:
                i += 1
            while d2[j] > pivot:
                j -= 1
            if i <= j:
                t = d2[i]
                d2[i] = d2[j]
                d2[j] = t
                ti = idx[i]
                idx[i] = idx[j]
                idx[j] = ti
                i += 1
                j -= 1
        if target <= j:
            hi = j
        elif target >= i:
            lo = i
        else:
            break


@njit(inline="always")
def _scan_box(x, P, cell_start, cell_pts, dims, x0, x1, y0, y1, z0, z1, r2, cand_d2, cand_idx):
    """Write the points of the cells ``[x0, x1] x [y0, y1] x [z0, z1]`` within squared distance
    ``r2`` of ``x`` (all of them for ``r2 = inf``) into ``cand_*``; returns their count."""
    n = 0
    for ix in range(x0, x1 + 1):
        for iy in range(y0, y1 + 1):
            base = (ix * dims[1] + iy) * dims[2]
            for iz in range(z0, z1 + 1):
                cell = base + iz
                for t in range(cell_start[cell], cell_start[cell + 1]):
                    j = cell_pts[t]
                    ex = P[j, 0] - x[0]
                    ey = P[j, 1] - x[1]
                    ez = P[j, 2] - x[2]
                    d2 = ex * ex + ey * ey + ez * ez
                    if d2 <= r2:
                        cand_d2[n] = d2
                        cand_idx[n] = j
                        n += 1
    return n


@njit
def voxel_knn(x, K, Kp, P, cell_start, cell_pts, origin, cs, dims, cand_d2, cand_idx, out_idx, out_d2, warm):
    """Exact ``K`` nearest neighbours of ``x`` from a voxel grid.

    On return ``out_idx[:K]`` holds the ``K`` nearest points, the first ``Kp`` of them sorted by
    distance (nearest first), the others in no particular order; ``out_d2`` their squared
    distances. ``cand_*`` are scratch buffers of length N.

    ``warm`` = (x_prev (3), d2_K_prev) carries the previous query: the previous ``K`` points
    lie within ``r = sqrt(d2_K_prev) + |x - x_prev|`` of ``x``, so a ball query of radius ``r``
    contains the ``K`` nearest (exact). ``warm[3] < 0`` means no previous query: the search
    ring grows until the ``K``-th distance is inside the scanned box. ``warm`` is updated.
    """
    n = 0
    if warm[3] >= 0.0:
        dx = x[0] - warm[0]
        dy = x[1] - warm[1]
        dz = x[2] - warm[2]
        r = math.sqrt(warm[3]) + math.sqrt(dx * dx + dy * dy + dz * dz)
        r = r * (1.0 + 1e-12) + 1e-300
        r2 = r * r
        x0 = max(int(math.floor((x[0] - r - origin[0]) / cs)), 0)
        x1 = min(int(math.floor((x[0] + r - origin[0]) / cs)), dims[0] - 1)
        y0 = max(int(math.floor((x[1] - r - origin[1]) / cs)), 0)
        y1 = min(int(math.floor((x[1] + r - origin[1]) / cs)), dims[1] - 1)
        z0 = max(int(math.floor((x[2] - r - origin[2]) / cs)), 0)
        z1 = min(int(math.floor((x[2] + r - origin[2]) / cs)), dims[2] - 1)
        n = _scan_box(x, P, cell_start, cell_pts, dims, x0, x1, y0, y1, z0, z1, r2, cand_d2, cand_idx)
    if n < K:  # cold start (or a bound lost to round-off): growing rings
        cx = int(math.floor((x[0] - origin[0]) / cs))
        cy = int(math.floor((x[1] - origin[1]) / cs))
        cz = int(math.floor((x[2] - origin[2]) / cs))
        R = 1
        while True:
            x0 = max(cx - R, 0)
            x1 = min(cx + R, dims[0] - 1)
            y0 = max(cy - R, 0)
            y1 = min(cy + R, dims[1] - 1)
            z0 = max(cz - R, 0)
            z1 = min(cz + R, dims[2] - 1)
            n = _scan_box(x, P, cell_start, cell_pts, dims, x0, x1, y0, y1, z0, z1, np.inf, cand_d2, cand_idx)
            covers_all = (cx - R <= 0) and (cy - R <= 0) and (cz - R <= 0) and (
                cx + R >= dims[0] - 1) and (cy + R >= dims[1] - 1) and (cz + R >= dims[2] - 1)
            if n >= K:
                if covers_all:
                    break
                if n > K:
                    select_smallest(cand_d2, cand_idx, n, K)
                dK = 0.0
                for a in range(K):
                    if cand_d2[a] > dK:
                        dK = cand_d2[a]
                m = np.inf
                lo = origin[0] + (cx - R) * cs
                m = min(m, x[0] - lo, lo + (2 * R + 1) * cs - x[0])
                lo = origin[1] + (cy - R) * cs
                m = min(m, x[1] - lo, lo + (2 * R + 1) * cs - x[1])
                lo = origin[2] + (cz - R) * cs
                m = min(m, x[2] - lo, lo + (2 * R + 1) * cs - x[2])
                if m > 0 and dK <= m * m:
                    break
            elif covers_all:
                break
            R += 1
    if n > K:
        select_smallest(cand_d2, cand_idx, n, K)
    elif n < K:  # only when K > N: pad with the nearest found
        for a in range(n, K):
            cand_d2[a] = np.inf
            cand_idx[a] = cand_idx[0]
    if Kp < K:
        select_smallest(cand_d2, cand_idx, K, Kp)
    for a in range(1, Kp):  # insertion sort of the first Kp
        dv = cand_d2[a]
        iv = cand_idx[a]
        b = a - 1
        while b >= 0 and cand_d2[b] > dv:
            cand_d2[b + 1] = cand_d2[b]
            cand_idx[b + 1] = cand_idx[b]
            b -= 1
        cand_d2[b + 1] = dv
        cand_idx[b + 1] = iv
    dK = 0.0
    for a in range(K):
        out_d2[a] = cand_d2[a]
        out_idx[a] = cand_idx[a]
        if cand_d2[a] > dK:
            dK = cand_d2[a]
    warm[0] = x[0]
    warm[1] = x[1]
    warm[2] = x[2]
    warm[3] = dK if n >= K else -1.0



class VoxelIndex:
    """Exact k-nearest-neighbour search in a uniform voxel grid, callable from numba kernels.

    Built once from the cloud with cells of half the typical ``k``-th neighbour distance. A
    query from the agent reuses its previous query: the previous ``k`` points bound the new
    ``k``-th distance, so one ball query of that radius followed by a selection is exact. A
    cold query grows rings of cells until the ``k``-th distance is inside the scanned box.

    Args:
        points: ``(N, 3)`` positions [m].
        k: neighbours per query.
        tree: optional k-d tree over ``points`` (used once to size the cells).
    """

    _MAX_CELLS = 1 << 22

    def __init__(self, points, k: int, tree=None):
        P = np.ascontiguousarray(as_points(points, "points"), dtype=np.float64)
        N = P.shape[0]
        self.k = check_int(k, "k", minimum=1, maximum=N)
        if tree is None:
            from .kdtree import KDTree

            tree = KDTree(P)
        sample = P[:: max(1, N // 2000)]
        dk, _ = tree.query(sample, k=min(self.k, N))
        dk = np.asarray(dk).reshape(sample.shape[0], -1)[:, -1]
        lo = P.min(axis=0)
        hi = P.max(axis=0)
        ext = float(np.max(hi - lo))
        cs = max(0.5 * float(np.median(dk)), 1e-9 * max(ext, 1e-300), 1e-300)
        while True:
            dims = np.maximum(np.floor((hi - lo) / cs).astype(np.int64) + 1, 1)
            if int(np.prod(dims)) <= self._MAX_CELLS:
                break
            cs *= 1.5
        ijk = np.minimum(np.floor((P - lo) / cs).astype(np.int64), dims - 1)
        cell = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        order = np.argsort(cell, kind="stable")
        counts = np.bincount(cell, minlength=int(np.prod(dims)))
        start = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=start[1:])
        self.points = P
        self.origin = lo.astype(np.float64)
        self.cell_size = float(cs)
        self.dims = dims.astype(np.int64)
        self.cell_start = start
        self.cell_points = order.astype(np.int64)
        self.scratch_d2 = np.empty(N)
        self.scratch_idx = np.empty(N, dtype=np.int64)
        #: (x_prev, d2_K_prev) of the last query of the agent using this index (-1: none)
        self.warm = np.array([0.0, 0.0, 0.0, -1.0])

    def query(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``(idx (k,), dist (k,) [m])`` of the ``k`` nearest points of ``x`` (3,), ascending."""
        x = as_finite_array(x, "x", shape=(3,))
        idx = np.empty(self.k, dtype=np.int64)
        d2 = np.empty(self.k)
        voxel_knn(x, self.k, self.k, self.points, self.cell_start, self.cell_points, self.origin, self.cell_size,
                  self.dims, self.scratch_d2, self.scratch_idx, idx, d2, np.array([0.0, 0.0, 0.0, -1.0]))
        return idx, np.sqrt(d2)

