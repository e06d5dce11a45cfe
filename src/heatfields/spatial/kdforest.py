"""A static k-d tree "forest" (one tree per point cloud, all in flat arrays) for nearest-sample
queries inside the compiled walker.

Layout: nodes in depth-first pre-order, so a node's left child is the next node and only the
right child index is stored (``right = -1`` marks a leaf); each node keeps its tight bounding
box as one row ``(lo_x, lo_y, lo_z, hi_x, hi_y, hi_z)``; points are stored in tree order so a
leaf scans a contiguous block. Build (numpy, no compilation): median split
(``argpartition``) of the widest box side down to ``leafsize`` points.

Query (:func:`kd_nearest`): exact, depth-first, nearer child first, pruned by the squared
distance to each child's box; an optional warm-start position (the previous nearest sample of
the same walker, an upper bound) lets most queries of a walk prune early. Results equal
:class:`heatfields.spatial.KDTree` (ties aside; tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numba import HAVE_NUMBA, njit, prange

__all__ = ["KDForest", "kd_nearest", "knn_nearest", "neighbour_lists", "STACK"]

_CHUNK = 64  # consecutive query rows per parallel work item of KDForest.min_distance

STACK = 128


def _build_tree(pts: np.ndarray, leafsize: int):
    """Node arrays of one tree over ``pts`` (N, 3) in DFS pre-order: ``(box (m, 6), right (m,),
    start (m,), end (m,), perm (N,))``; compiled (:func:`_build_tree_nb`, 10x faster) when numba
    is active, else :func:`_build_tree_numpy`."""
    if HAVE_NUMBA:
        n = pts.shape[0]
        cap = 4 * (n // max(leafsize, 1)) + 8
        box, right, start, end, perm, m = _build_tree_nb(np.ascontiguousarray(pts, dtype=np.float64), leafsize, cap)
        return box[:m].copy(), right[:m].copy(), start[:m].copy(), end[:m].copy(), perm
    return _build_tree_numpy(pts, leafsize)


@njit
def _build_tree_nb(pts, leafsize, cap):
    """Compiled twin of :func:`_build_tree_numpy` (the median split sorts the node's points along
    its widest side instead of partitioning them; any median split gives a valid tree)."""
    n = pts.shape[0]
    perm = np.arange(n)
    box = np.empty((cap, 6))
    right = np.empty(cap, dtype=np.int64)
    start = np.empty(cap, dtype=np.int64)
    end = np.empty(cap, dtype=np.int64)
    st_s = np.empty(cap, dtype=np.int64)
    st_e = np.empty(cap, dtype=np.int64)
    st_p = np.empty(cap, dtype=np.int64)
    st_s[0], st_e[0], st_p[0] = 0, n, -1
    sp = 1
    m = 0
    while sp > 0:
        sp -= 1
        s, e, par = st_s[sp], st_e[sp], st_p[sp]
        node = m
        m += 1
        if par >= 0:
            right[par] = node
        lo0 = lo1 = lo2 = np.inf
        hi0 = hi1 = hi2 = -np.inf
        for t in range(s, e):
            p = perm[t]
            lo0 = min(lo0, pts[p, 0])
            lo1 = min(lo1, pts[p, 1])
            lo2 = min(lo2, pts[p, 2])
            hi0 = max(hi0, pts[p, 0])
            hi1 = max(hi1, pts[p, 1])
            hi2 = max(hi2, pts[p, 2])
        box[node, 0], box[node, 1], box[node, 2] = lo0, lo1, lo2
        box[node, 3], box[node, 4], box[node, 5] = hi0, hi1, hi2
        start[node] = s
        end[node] = e
        if e - s <= leafsize:
            right[node] = -1
            continue
        right[node] = 0
        w0, w1, w2 = hi0 - lo0, hi1 - lo1, hi2 - lo2
        dim = 0 if (w0 >= w1 and w0 >= w2) else (1 if w1 >= w2 else 2)
        vals = np.empty(e - s)
        for t in range(s, e):
            vals[t - s] = pts[perm[t], dim]
        order = np.argsort(vals)
        seg = perm[s:e].copy()
        for t in range(e - s):
            perm[s + t] = seg[order[t]]
        mid = (e - s) // 2
        st_s[sp], st_e[sp], st_p[sp] = s + mid, e, node  # right half first: the left gets id node + 1
        sp += 1
        st_s[sp], st_e[sp], st_p[sp] = s, s + mid, -1
        sp += 1
    return box, right, start, end, perm, m


def _build_tree_numpy(pts: np.ndarray, leafsize: int):
    """Node arrays of one tree over ``pts`` (N, 3) in DFS pre-order (numpy; no compilation):
    ``(box (m, 6), right (m,), start (m,), end (m,), perm (N,))``."""
    n = pts.shape[0]
    perm = np.arange(n)
    box: list = []
    right: list = []
    start: list = []
    end: list = []
    todo = [(0, n, -1)]  # (start, end, parent awaiting its right child)
    while todo:
        s, e, par = todo.pop()
        node = len(box)
        if par >= 0:
            right[par] = node
        p = pts[perm[s:e]]
        lo = p.min(axis=0)
        hi = p.max(axis=0)
        box.append(np.concatenate([lo, hi]))
        start.append(s)
        end.append(e)
        if e - s <= leafsize:
            right.append(-1)
            continue
        right.append(0)  # internal; set when its right child is created
        dim = int(np.argmax(hi - lo))
        mid = (e - s) // 2
        order = np.argpartition(p[:, dim], mid)
        perm[s:e] = perm[s:e][order]
        # the right half is pushed first so that the left half gets id node + 1
        todo.append((s + mid, e, node))
        todo.append((s, s + mid, -1))
    return (np.asarray(box, dtype=np.float64).reshape(-1, 6), np.asarray(right, dtype=np.int64),
            np.asarray(start, dtype=np.int64), np.asarray(end, dtype=np.int64), perm)


@dataclass
class KDForest:
    """Flat arrays of one k-d tree per cloud. Tree ``b`` has its root at node ``roots[b]``;
    ``start/end`` index the tree-ordered points ``pts``; ``sample[j]`` is the index of
    ``pts[j]`` inside its own cloud."""

    box: np.ndarray
    right: np.ndarray
    start: np.ndarray
    end: np.ndarray
    roots: np.ndarray
    pts: np.ndarray
    sample: np.ndarray

    @classmethod
    def build(cls, clouds: list[np.ndarray], leafsize: int = 16) -> KDForest:
        boxes, rights, starts, ends, roots, ptss, samples = [], [], [], [], [], [], []
        node_off = 0
        pt_off = 0
        for P in clouds:
            P = np.ascontiguousarray(P, dtype=np.float64)
            n = P.shape[0]
            box, rt, st, en, perm = _build_tree(P, max(int(leafsize), 1))
            m = box.shape[0]
            boxes.append(box)
            rights.append(np.where(rt >= 0, rt + node_off, -1))
            starts.append(st + pt_off)
            ends.append(en + pt_off)
            roots.append(node_off)
            ptss.append(P[perm])
            samples.append(perm)
            node_off += m
            pt_off += n
        if not clouds:
            zi = np.zeros(0, dtype=np.int64)
            return cls(np.zeros((0, 6)), zi, zi.copy(), zi.copy(), zi.copy(), np.zeros((0, 3)), zi.copy())
        return cls(
            np.ascontiguousarray(np.concatenate(boxes)),
            np.concatenate(rights).astype(np.int64),
            np.concatenate(starts).astype(np.int64),
            np.concatenate(ends).astype(np.int64),
            np.asarray(roots, dtype=np.int64),
            np.ascontiguousarray(np.concatenate(ptss)),
            np.concatenate(samples).astype(np.int64),
        )

    def min_distance(self, x: np.ndarray, trees: np.ndarray | None = None) -> np.ndarray:
        """``(M,)`` distance [m] from each row of ``x`` ``(M, 3)`` to the nearest point of any of
        the ``trees`` (default all), in parallel chunks of consecutive rows, each query
        warm-started from the previous row's nearest point (rows in grid order are neighbours:
        about 3x fewer node visits than cold queries). Exact, like :meth:`query`."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        t = np.arange(self.roots.shape[0]) if trees is None else np.asarray(trees, dtype=np.int64)
        out = np.empty(x.shape[0])
        _min_dist_many(self.box, self.right, self.start, self.end, self.roots[t], self.pts, x, out)
        return out

    def query(self, b: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest sample of tree ``b`` for each row of ``x`` (M, 3): ``(dist (M,), index
        within cloud b (M,))``. For tests and checks; the walker calls :func:`kd_nearest`."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        return _query_many(self.box, self.right, self.start, self.end, self.roots, self.pts, self.sample, b, x)


@njit(inline="always")
def _box_d2(box, n, x0, x1, x2):
    d = 0.0
    t = box[n, 0] - x0
    if t > 0.0:
        d += t * t
    else:
        t = x0 - box[n, 3]
        if t > 0.0:
            d += t * t
    t = box[n, 1] - x1
    if t > 0.0:
        d += t * t
    else:
        t = x1 - box[n, 4]
        if t > 0.0:
            d += t * t
    t = box[n, 2] - x2
    if t > 0.0:
        d += t * t
    else:
        t = x2 - box[n, 5]
        if t > 0.0:
            d += t * t
    return d


@njit(inline="always")
def kd_nearest(box, right, start, end, root, pts, x0, x1, x2, warm, stack_n, stack_d):
    """Exact nearest point of the tree at ``root`` to (x0, x1, x2).

    Returns ``(squared distance, position j in pts)``. ``warm`` is a position in ``pts`` (of
    this tree) giving an initial upper bound, or -1. ``stack_n`` (int64) and ``stack_d``
    (float64) are caller-owned scratch arrays of length ``STACK`` (enough for any tree of
    fewer than 2**60 points).
    """
    best = np.inf
    bj = -1
    if warm >= 0:
        d0 = pts[warm, 0] - x0
        d1 = pts[warm, 1] - x1
        d2 = pts[warm, 2] - x2
        best = d0 * d0 + d1 * d1 + d2 * d2
        bj = warm
    stack_n[0] = root
    stack_d[0] = 0.0
    sp = 1
    while sp > 0:
        sp -= 1
        node = stack_n[sp]
        if stack_d[sp] >= best:
            continue
        while True:
            rc = right[node]
            if rc < 0:
                for j in range(start[node], end[node]):
                    d0 = pts[j, 0] - x0
                    d1 = pts[j, 1] - x1
                    d2 = pts[j, 2] - x2
                    dd = d0 * d0 + d1 * d1 + d2 * d2
                    if dd < best:
                        best = dd
                        bj = j
                break
            lc = node + 1
            dl = _box_d2(box, lc, x0, x1, x2)
            dr = _box_d2(box, rc, x0, x1, x2)
            if dl <= dr:  # descend into the nearer child, keep the farther one for later
                if dr < best:
                    stack_n[sp] = rc
                    stack_d[sp] = dr
                    sp += 1
                if dl >= best:
                    break
                node = lc
            else:
                if dl < best:
                    stack_n[sp] = lc
                    stack_d[sp] = dl
                    sp += 1
                if dr >= best:
                    break
                node = rc
    return best, bj


KNN_HOPS = 3  # neighbour-list hops of knn_nearest before it gives up


@njit(inline="always")
def knn_nearest(pts, nbr, r2, x0, x1, x2, j, gate2):
    """Exact nearest point to (x0, x1, x2) from the neighbour lists of a start point ``j``
    (positions in ``pts``), when it can be certified; the walker's cheap alternative to
    :func:`kd_nearest` near the surface.

    ``nbr[j]`` lists the ``K`` nearest points of ``pts[j]`` (itself included) and ``r2[j]`` is
    the squared distance to the farthest of them, so every point closer to ``pts[j]`` than
    ``sqrt(r2[j])`` is in the list. If the query is at distance ``d`` from ``pts[j]`` with
    ``4 d^2 < r2[j]``, any point closer to the query than ``d`` is within ``2 d`` of ``pts[j]``,
    hence in the list: the list's nearest is the exact nearest point. Otherwise the search
    moves to the list's nearest and tries again, at most ``KNN_HOPS`` times. A start point
    farther than ``sqrt(gate2)`` from the query is not tried at all (the walker passes its
    epsilon-shell: farther out the certificate rarely holds and the scans only add to the k-d
    search; measured 85% certified inside the shell, 7% between one and two shell widths).

    Returns ``(squared distance, position, certified)``; when not certified the position is
    the best point found (a warm start for :func:`kd_nearest`).
    """
    d0 = pts[j, 0] - x0
    d1 = pts[j, 1] - x1
    d2 = pts[j, 2] - x2
    dj = d0 * d0 + d1 * d1 + d2 * d2
    if dj >= gate2:  # not tried from start points farther than sqrt(gate2)
        return dj, j, False
    for _hop in range(KNN_HOPS):
        cert = 4.0 * dj < r2[j]
        bk = j
        bd = dj
        for t in range(nbr.shape[1]):
            k = nbr[j, t]
            e0 = pts[k, 0] - x0
            e1 = pts[k, 1] - x1
            e2 = pts[k, 2] - x2
            dd = e0 * e0 + e1 * e1 + e2 * e2
            if dd < bd:
                bd = dd
                bk = k
        if cert:
            return bd, bk, True
        if bk == j:
            return dj, j, False
        j = bk
        dj = bd
    return dj, j, False


def neighbour_lists(forest: KDForest, knn: list) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists of the forest's points for :func:`knn_nearest`: ``knn[b] = (dist, idx)``
    ``(N_b, K)`` of cloud ``b`` (self first, cloud indices, ascending distances) becomes
    ``(nbr (N, K) int32 positions in forest.pts, r2 (N,) squared distance to the K-th)``."""
    n = forest.pts.shape[0]
    if not knn:
        return np.zeros((0, 1), dtype=np.int32), np.zeros(0)
    K = min(np.asarray(i).shape[1] for _, i in knn)
    nbr = np.empty((n, K), dtype=np.int32)
    r2 = np.empty(n)
    off = 0
    for dist, idx in knn:
        nb = np.asarray(idx).shape[0]
        s = forest.sample[off:off + nb]
        inv = np.empty(nb, dtype=np.int64)
        inv[s] = np.arange(off, off + nb)
        nbr[off:off + nb] = inv[np.asarray(idx)[s, :K]]
        r2[off:off + nb] = np.asarray(dist)[s, K - 1] ** 2
        off += nb
    return nbr, r2


@njit(parallel=True)
def _min_dist_many(box, right, start, end, roots, pts, x, out):
    m = x.shape[0]
    nb = roots.shape[0]
    n_chunks = (m + _CHUNK - 1) // _CHUNK
    for c in prange(n_chunks):
        sn = np.empty(STACK, dtype=np.int64)
        sd = np.empty(STACK)
        warm = np.full(max(nb, 1), -1, dtype=np.int64)
        for i in range(c * _CHUNK, min(m, (c + 1) * _CHUNK)):
            best = np.inf
            for b in range(nb):
                d2, j = kd_nearest(box, right, start, end, roots[b], pts, x[i, 0], x[i, 1], x[i, 2], warm[b], sn, sd)
                warm[b] = j
                if d2 < best:
                    best = d2
            out[i] = np.sqrt(best)


@njit
def _query_many(box, right, start, end, roots, pts, sample, b, x):
    m = x.shape[0]
    dist = np.empty(m)
    idx = np.empty(m, dtype=np.int64)
    root = roots[b]
    sn = np.empty(STACK, dtype=np.int64)
    sd = np.empty(STACK)
    for i in range(m):
        d2, j = kd_nearest(box, right, start, end, root, pts, x[i, 0], x[i, 1], x[i, 2], np.int64(-1), sn, sd)
        dist[i] = np.sqrt(d2)
        idx[i] = sample[j]
    return dist, idx
