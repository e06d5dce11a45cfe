"""Compiled kernels of the normal estimation and orientation in :mod:`.pointcloud`.

Each has a numpy/scipy twin there (``_covariances_numpy``, ``_mst_signs_scipy``) that the tests
compare it with (measured at 12k points: covariances 11.5 -> 0.4 ms, tree and signs 30 -> 9 ms;
serial kernels: with two cores shared, a parallel region costs more than it saves here). The minimum spanning
tree is the one scipy's Kruskal returns on the symmetrised k-NN graph: scipy visits the
edges by a stable sort of their weights in CSR order, i.e. by ``(w, i, j)`` with ``i < j``
(the first stored copy of an edge), a strict total order under which the tree is unique; so
the same Kruskal on the same order gives the same tree, whatever sorting is used.
"""

from __future__ import annotations

import numpy as np

from .._numba import njit


@njit
def covariances_kernel(points, nbr_idx):
    """``(N, 3, 3)`` covariance (sum of outer products about the mean) of each neighbourhood."""
    N, k = nbr_idx.shape
    cov = np.empty((N, 3, 3))
    for i in range(N):
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        for a in range(k):
            j = nbr_idx[i, a]
            m0 += points[j, 0]
            m1 += points[j, 1]
            m2 += points[j, 2]
        m0 /= k
        m1 /= k
        m2 /= k
        c00 = 0.0
        c01 = 0.0
        c02 = 0.0
        c11 = 0.0
        c12 = 0.0
        c22 = 0.0
        for a in range(k):
            j = nbr_idx[i, a]
            x = points[j, 0] - m0
            y = points[j, 1] - m1
            z = points[j, 2] - m2
            c00 += x * x
            c01 += x * y
            c02 += x * z
            c11 += y * y
            c12 += y * z
            c22 += z * z
        cov[i, 0, 0] = c00
        cov[i, 0, 1] = c01
        cov[i, 0, 2] = c02
        cov[i, 1, 0] = c01
        cov[i, 1, 1] = c11
        cov[i, 1, 2] = c12
        cov[i, 2, 0] = c02
        cov[i, 2, 1] = c12
        cov[i, 2, 2] = c22
    return cov


@njit
def knn_edges(nbr_idx):
    """``(ei, ej)`` the undirected edges ``i < j`` of the symmetrised k-NN graph, each once
    (an edge listed by both ends is emitted from the smaller one's row)."""
    N, k = nbr_idx.shape
    ei = np.empty(N * k, dtype=np.int64)
    ej = np.empty(N * k, dtype=np.int64)
    e = 0
    for i in range(N):
        for a in range(k):
            j = nbr_idx[i, a]
            if j == i:
                continue
            if i < j:
                ei[e] = i
                ej[e] = j
                e += 1
            else:
                listed = False
                for b in range(k):
                    if nbr_idx[j, b] == i:
                        listed = True
                        break
                if not listed:
                    ei[e] = j
                    ej[e] = i
                    e += 1
    return ei[:e], ej[:e]


@njit
def _find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@njit
def mst_signs_kernel(n, ei, ej, w, order, N):
    """Kruskal on the edges ``(ei, ej)`` visited in ``order`` (weights ``w`` ascending; runs of
    equal weights are re-ordered by ``(i, j)`` here), then the relative signs of ``n`` along
    the tree. Returns ``(sign (N,), labels (N,), n_comp)`` with labels numbered in the order
    of each piece's smallest index and signs +1 at that index (scipy's conventions)."""
    E = ei.shape[0]
    # ties: the order (w, i, j) of scipy's stable sort over CSR positions
    s = 0
    while s < E:
        t = s + 1
        while t < E and w[order[t]] == w[order[s]]:
            t += 1
        if t - s > 1:
            keys = np.empty(t - s, dtype=np.int64)
            for q in range(s, t):
                keys[q - s] = ei[order[q]] * N + ej[order[q]]
            perm = np.argsort(keys)
            seg = order[s:t].copy()
            for q in range(t - s):
                order[s + q] = seg[perm[q]]
        s = t
    parent = np.arange(N)
    size = np.ones(N, dtype=np.int64)
    deg = np.zeros(N, dtype=np.int64)
    ti = np.empty(max(N - 1, 0), dtype=np.int64)
    tj = np.empty(max(N - 1, 0), dtype=np.int64)
    m = 0
    for q in range(E):
        e = order[q]
        a = _find(parent, ei[e])
        b = _find(parent, ej[e])
        if a == b:
            continue
        if size[a] < size[b]:
            a, b = b, a
        parent[b] = a
        size[a] += size[b]
        ti[m] = ei[e]
        tj[m] = ej[e]
        deg[ei[e]] += 1
        deg[ej[e]] += 1
        m += 1
        if m == N - 1:
            break
    # tree adjacency (CSR)
    ptr = np.zeros(N + 1, dtype=np.int64)
    for v in range(N):
        ptr[v + 1] = ptr[v] + deg[v]
    fill = ptr[:-1].copy()
    adj = np.empty(2 * m, dtype=np.int64)
    for q in range(m):
        adj[fill[ti[q]]] = tj[q]
        fill[ti[q]] += 1
        adj[fill[tj[q]]] = ti[q]
        fill[tj[q]] += 1
    labels = np.full(N, -1, dtype=np.int64)
    sign = np.ones(N)
    queue = np.empty(N, dtype=np.int64)
    n_comp = 0
    for root in range(N):
        if labels[root] >= 0:
            continue
        labels[root] = n_comp
        sign[root] = 1.0
        head = 0
        tail = 1
        queue[0] = root
        while head < tail:
            v = queue[head]
            head += 1
            for q in range(ptr[v], ptr[v + 1]):
                c = adj[q]
                if labels[c] >= 0:
                    continue
                labels[c] = n_comp
                d = n[c, 0] * n[v, 0] + n[c, 1] * n[v, 1] + n[c, 2] * n[v, 2]
                sign[c] = -sign[v] if d < 0.0 else sign[v]
                queue[tail] = c
                tail += 1
        n_comp += 1
    return sign, labels, n_comp


#: pseudo-angle difference below which two neighbour directions count as the same (the
#: pseudo-angle changes by 0.5-1 per radian, so this is an angle of at most 2e-12 rad)
PSEUDO_TIE = 1e-12


@njit
def boundary_gap_kernel(points, frames, nbr_idx, max_gap):
    """``(N,)`` bool: the largest angular gap between consecutive neighbours (self, the first
    column, excluded) in the tangent axes ``frames[:, :, 0]``, ``[:, :, 1]`` exceeds
    ``max_gap`` (pi/2 only: the test is by signs, without angles).

    The neighbours' directions are sorted by a pseudo-angle (monotone in the angle,
    ``a = 1 - x / (|x| + |y|)`` for ``y >= 0``, ``4 - a`` below) and the counter-clockwise angle
    from ``u`` to the next ``v`` exceeds pi/2 iff ``u . v < 0`` or ``u x v < 0``; the wrap-around
    pair (last, first) closes the circle, and a single direction leaves a gap of 2 pi. Pairs
    whose pseudo-angles differ by at most :data:`PSEUDO_TIE` are one direction (rounding may
    order them either way). The same test as :func:`.pointcloud._boundary_mask_angles` up to
    the rounding of the angles."""
    N, k = nbr_idx.shape
    out = np.zeros(N, dtype=np.bool_)
    m = k - 1
    px = np.empty(m)
    py = np.empty(m)
    pa = np.empty(m)
    for i in range(N):
        t0, t1, t2 = frames[i, 0, 0], frames[i, 1, 0], frames[i, 2, 0]
        u0, u1, u2 = frames[i, 0, 1], frames[i, 1, 1], frames[i, 2, 1]
        c = 0
        for a in range(1, k):
            j = nbr_idx[i, a]
            d0 = points[j, 0] - points[i, 0]
            d1 = points[j, 1] - points[i, 1]
            d2 = points[j, 2] - points[i, 2]
            x = d0 * t0 + d1 * t1 + d2 * t2
            y = d0 * u0 + d1 * u1 + d2 * u2
            s = abs(x) + abs(y)
            if s == 0.0:
                q = 0.0  # arctan2(0, 0) = 0: the direction of +x
                x = 1.0
            else:
                q = 1.0 - x / s
                if y < 0.0:
                    q = 4.0 - q
            # insertion by pseudo-angle
            t = c - 1
            while t >= 0 and pa[t] > q:
                pa[t + 1] = pa[t]
                px[t + 1] = px[t]
                py[t + 1] = py[t]
                t -= 1
            pa[t + 1] = q
            px[t + 1] = x
            py[t + 1] = y
            c += 1
        if c < 2 or pa[c - 1] - pa[0] <= PSEUDO_TIE:
            out[i] = True  # one direction (or all the same): a gap of 2 pi
            continue
        gap = False
        for a in range(c):
            b = a + 1 if a + 1 < c else 0
            step = pa[b] - pa[a] if b > 0 else pa[b] + 4.0 - pa[a]
            if step <= PSEUDO_TIE:
                # the same direction up to rounding (collinear neighbours: scan lines, lattices):
                # no gap, whichever way rounding ordered the pair (the cross product's sign
                # would otherwise read a tiny clockwise step as a gap of nearly 2 pi)
                continue
            dot = px[a] * px[b] + py[a] * py[b]
            cr = px[a] * py[b] - py[a] * px[b]
            if dot < 0.0 or cr < 0.0:
                gap = True
                break
        out[i] = gap
    return out
