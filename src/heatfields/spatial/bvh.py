"""Exact closest points on triangle soups: the closed-form point-triangle test, a compiled
bounding-volume hierarchy and a pure-numpy certified k-d search over the centroids.

:class:`TriangleBVH` indexes ``(V, 3)`` vertices and ``(F, 3)`` faces once;
:meth:`TriangleBVH.closest` answers ``(points, dist, face)`` for a batch of queries.
"""

from __future__ import annotations

import numpy as np

from .._numba import HAVE_NUMBA, njit
from .kdtree import KDTree

__all__ = ["TriangleBVH", "closest_points_on_triangles", "bvh_nearest_d2"]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def _closest_on_segments(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on segments ``[a, b]`` to ``p`` (all ``(M, 3)``): ``(points, t)`` with ``t`` in [0, 1]."""
    ab = b - a
    den = _dot(ab, ab)
    t = np.divide(_dot(p - a, ab), den, out=np.zeros(p.shape[0]), where=den > 0)
    t = np.clip(t, 0.0, 1.0)
    return a + t[:, None] * ab, t


def closest_points_on_triangles(p, a, b, c) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest point on each triangle ``(a_i, b_i, c_i)`` to ``p_i`` (all ``(M, 3)`` [m]).

    Voronoi-region classification of the query against the triangle's vertices, edges and
    face (the point lies in exactly one region; the first region that applies is taken in the
    order A, B, AB, C, AC, BC, face), so the result is exact up to rounding. Degenerate
    (zero-area) triangles are treated as the union of their three edges.

    Returns:
        ``(q (M, 3) [m], d2 (M,) [m^2] squared distances, bary (M, 3))`` with
        ``q = bary[:, 0] a + bary[:, 1] b + bary[:, 2] c``.
    """
    p = np.asarray(p, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    M = p.shape[0]
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    cr = np.cross(ab, ac)
    area2 = _dot(cr, cr)
    scale = np.maximum(_dot(ab, ab), _dot(ac, ac))
    degenerate = area2 <= 1e-24 * scale * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        den = va + vb + vc
        v_in = vb / den
        w_in = vc / den
    conds = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
    ]
    zero, one = np.zeros(M), np.ones(M)
    # barycentric weights (wa, wb, wc) for each region, in the same order as conds
    wb = np.select(conds, [zero, one, t_ab, zero, zero, 1.0 - t_bc], default=v_in)
    wc = np.select(conds, [zero, zero, zero, one, t_ac, t_bc], default=w_in)
    wa = 1.0 - wb - wc
    bary = np.stack([wa, wb, wc], axis=1)
    if np.any(degenerate):
        i = np.flatnonzero(degenerate)
        best = np.full(i.size, np.inf)
        bbest = np.zeros((i.size, 3))
        for (u, w), (iu, iw) in (((a, b), (0, 1)), ((b, c), (1, 2)), ((c, a), (2, 0))):
            q, t = _closest_on_segments(p[i], u[i], w[i])
            dd = np.sum((q - p[i]) ** 2, axis=1)
            better = dd < best
            best[better] = dd[better]
            bb = np.zeros((i.size, 3))
            bb[:, iu] = 1.0 - t
            bb[:, iw] = t
            bbest[better] = bb[better]
        bary[i] = bbest
    q = bary[:, 0:1] * a + bary[:, 1:2] * b + bary[:, 2:3] * c
    d2out = np.sum((q - p) ** 2, axis=1)
    return q, d2out, bary


def _closest_numpy(q, cand, dcen, V, F, r_max, big, complete):
    """Test all ``K`` candidates (+ big triangles) of each query; certify with the K-th bound."""
    Q, K = cand.shape
    qid = np.repeat(np.arange(Q), K)
    t = cand.ravel()
    if big.size:
        qid = np.concatenate([qid, np.repeat(np.arange(Q), big.size)])
        t = np.concatenate([t, np.tile(big, Q)])
    tri = F[t]
    pts, d2, _ = closest_points_on_triangles(q[qid], V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
    order = np.lexsort((d2, qid))
    qs = qid[order]
    sel = order[np.r_[True, qs[1:] != qs[:-1]]]
    best = np.sqrt(d2[sel])
    ok = np.full(Q, True) if complete else (dcen[:, -1] - r_max > best)
    return pts[sel], best, t[sel], ok


@njit
def _build_bvh(tmin, tmax, cen, leaf_size=8):  # pragma: no cover - compiled
    """Bounding-volume hierarchy over triangles (median split of the centroids along their
    widest axis). Returns ``(order, bmin, bmax, left, right, start, count)``; leaves have
    ``left = -1`` and hold the triangles ``order[start:start + count]``."""
    F = cen.shape[0]
    cap = 2 * F + 1
    bmin = np.empty((cap, 3))
    bmax = np.empty((cap, 3))
    left = np.full(cap, -1, dtype=np.int64)
    right = np.full(cap, -1, dtype=np.int64)
    start = np.zeros(cap, dtype=np.int64)
    count = np.zeros(cap, dtype=np.int64)
    order = np.arange(F)
    st_s = np.empty(256, dtype=np.int64)
    st_e = np.empty(256, dtype=np.int64)
    st_p = np.empty(256, dtype=np.int64)
    st_side = np.empty(256, dtype=np.int64)
    sp = 1
    st_s[0], st_e[0], st_p[0], st_side[0] = 0, F, -1, 0
    n = 0
    while sp > 0:
        sp -= 1
        s, e, parent, side = st_s[sp], st_e[sp], st_p[sp], st_side[sp]
        nid = n
        n += 1
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        for k in range(s, e):
            t = order[k]
            for d in range(3):
                lo[d] = min(lo[d], tmin[t, d])
                hi[d] = max(hi[d], tmax[t, d])
                clo[d] = min(clo[d], cen[t, d])
                chi[d] = max(chi[d], cen[t, d])
        bmin[nid] = lo
        bmax[nid] = hi
        start[nid] = s
        count[nid] = e - s
        if parent >= 0:
            if side == 0:
                left[parent] = nid
            else:
                right[parent] = nid
        if e - s > leaf_size:
            ax = 0
            if chi[1] - clo[1] > chi[ax] - clo[ax]:
                ax = 1
            if chi[2] - clo[2] > chi[ax] - clo[ax]:
                ax = 2
            sub = order[s:e].copy()
            keys = np.empty(e - s)
            for k in range(e - s):
                keys[k] = cen[sub[k], ax]
            srt = np.argsort(keys)
            for k in range(e - s):
                order[s + k] = sub[srt[k]]
            mid = (e - s) // 2
            st_s[sp], st_e[sp], st_p[sp], st_side[sp] = s + mid, e, nid, 1
            sp += 1
            st_s[sp], st_e[sp], st_p[sp], st_side[sp] = s, s + mid, nid, 0
            sp += 1
    return order, bmin[:n].copy(), bmax[:n].copy(), left[:n].copy(), right[:n].copy(), start[:n].copy(), count[:n].copy()


@njit
def _pt_tri(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):  # pragma: no cover - compiled
    """Closest point on a non-degenerate triangle (scalar twin of closest_points_on_triangles)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    den = 1.0 / (va + vb + vc)
    v = vb * den
    w = vc * den
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@njit
def _pt_seg(px, py, pz, ax, ay, az, bx, by, bz):  # pragma: no cover - compiled
    ux, uy, uz = bx - ax, by - ay, bz - az
    den = ux * ux + uy * uy + uz * uz
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * ux + (py - ay) * uy + (pz - az) * uz) / den
        t = min(max(t, 0.0), 1.0)
    return ax + t * ux, ay + t * uy, az + t * uz


@njit
def _pt_tri_row(px, py, pz, T, k, degen):  # pragma: no cover - compiled
    """Closest point on triangle row ``k`` of ``T`` ``(F, 9)`` (a, b, c flattened); degenerate
    triangles (``degen[k]``) as the union of their edges. Returns ``(qx, qy, qz, d2)``."""
    if not degen[k]:
        qx, qy, qz = _pt_tri(px, py, pz, T[k, 0], T[k, 1], T[k, 2], T[k, 3], T[k, 4], T[k, 5], T[k, 6], T[k, 7],
                             T[k, 8])
        return qx, qy, qz, (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
    bx_, by_, bz_, bd = 0.0, 0.0, 0.0, np.inf
    for e in range(3):
        u = 3 * e
        w = 3 * ((e + 1) % 3)
        qx, qy, qz = _pt_seg(px, py, pz, T[k, u], T[k, u + 1], T[k, u + 2], T[k, w], T[k, w + 1], T[k, w + 2])
        dd = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
        if dd < bd:
            bx_, by_, bz_, bd = qx, qy, qz, dd
    return bx_, by_, bz_, bd


@njit
def _box_d2(p, lo, hi):  # pragma: no cover - compiled
    d2 = 0.0
    for k in range(3):
        if p[k] < lo[k]:
            d2 += (lo[k] - p[k]) ** 2
        elif p[k] > hi[k]:
            d2 += (p[k] - hi[k]) ** 2
    return d2


@njit(inline="always")
def _box_d2s(lo, hi, n, x0, x1, x2):
    """Squared distance from (x0, x1, x2) to box ``n`` of ``lo``/``hi`` (nodes, 3)."""
    d = 0.0
    if x0 < lo[n, 0]:
        d += (lo[n, 0] - x0) ** 2
    elif x0 > hi[n, 0]:
        d += (x0 - hi[n, 0]) ** 2
    if x1 < lo[n, 1]:
        d += (lo[n, 1] - x1) ** 2
    elif x1 > hi[n, 1]:
        d += (x1 - hi[n, 1]) ** 2
    if x2 < lo[n, 2]:
        d += (lo[n, 2] - x2) ** 2
    elif x2 > hi[n, 2]:
        d += (x2 - hi[n, 2]) ** 2
    return d


@njit(inline="always")
def _push_children(stack, sp, l, r, dl, dr, best2):
    """Push the children ``l``, ``r`` (squared box distances ``dl``, ``dr``) that can still hold
    a point closer than ``best2``, the farther one first so that the nearer is visited first;
    returns the new stack size."""
    if dl <= dr:
        if dr < best2:
            stack[sp] = r
            sp += 1
        if dl < best2:
            stack[sp] = l
            sp += 1
    else:
        if dl < best2:
            stack[sp] = l
            sp += 1
        if dr < best2:
            stack[sp] = r
            sp += 1
    return sp


@njit(inline="always")
def bvh_nearest_d2(x0, x1, x2, root, m_T, m_degen, m_lo, m_hi, m_left, m_right, m_start, m_count, stack):
    """Exact squared distance [m^2] from (x0, x1, x2) to the triangles of the BVH whose root is
    node ``root``, for compiled callers (the Walk-on-Spheres kernel): the traversal of
    :meth:`TriangleBVH.closest` (nearer child first, boxes farther than the best pruned) on the
    arrays of :meth:`TriangleBVH.compiled_arrays`, possibly several BVHs concatenated (node and
    triangle indices offset). ``stack``: int64 scratch of 256 entries."""
    best2 = np.inf
    sp = 1
    stack[0] = root
    while sp > 0:
        sp -= 1
        nd = stack[sp]
        if _box_d2s(m_lo, m_hi, nd, x0, x1, x2) >= best2:
            continue
        if m_left[nd] < 0:
            for k in range(m_start[nd], m_start[nd] + m_count[nd]):
                d2 = _pt_tri_row(x0, x1, x2, m_T, k, m_degen)[3]
                if d2 < best2:
                    best2 = d2
        else:
            lft = m_left[nd]
            rgt = m_right[nd]
            dl = _box_d2s(m_lo, m_hi, lft, x0, x1, x2)
            dr = _box_d2s(m_lo, m_hi, rgt, x0, x1, x2)
            sp = _push_children(stack, sp, lft, rgt, dl, dr, best2)
    return best2


@njit
def _bvh_closest(q, T, degen, order, bmin, bmax, left, right, start, count):  # pragma: no cover - compiled
    Q = q.shape[0]
    out_p = np.empty((Q, 3))
    out_d = np.empty(Q)
    out_f = np.empty(Q, dtype=np.int64)
    stack = np.empty(256, dtype=np.int64)
    for i in range(Q):
        p = q[i]
        px, py, pz = p[0], p[1], p[2]
        best2 = np.inf
        bk = 0
        bx, by, bz = 0.0, 0.0, 0.0
        sp = 1
        stack[0] = 0
        while sp > 0:
            sp -= 1
            nd = stack[sp]
            if _box_d2(p, bmin[nd], bmax[nd]) >= best2:
                continue
            if left[nd] < 0:
                for k in range(start[nd], start[nd] + count[nd]):
                    qx, qy, qz, d2 = _pt_tri_row(px, py, pz, T, k, degen)
                    if d2 < best2:
                        best2, bk, bx, by, bz = d2, k, qx, qy, qz
            else:
                l, r = left[nd], right[nd]
                dl = _box_d2(p, bmin[l], bmax[l])
                dr = _box_d2(p, bmin[r], bmax[r])
                sp = _push_children(stack, sp, l, r, dl, dr, best2)
        out_p[i, 0], out_p[i, 1], out_p[i, 2] = bx, by, bz
        out_d[i] = np.sqrt(best2)
        out_f[i] = order[bk]
    return out_p, out_d, out_f


class TriangleBVH:
    """Closest-point index over the triangles ``faces`` of ``vertices``.

    Compiled path (numba): a bounding-volume hierarchy over the triangles (axis-aligned boxes,
    median splits on the centroids, built once on first use) traversed nearest box first; a box
    farther than the best distance so far is skipped, and each remaining triangle is tested
    exactly (:func:`closest_points_on_triangles`, scalar form).

    Pure-numpy path (``HEATFIELDS_DISABLE_NUMBA=1``): the ``K`` triangles with the nearest
    centroids (k-d tree) are tested exactly; any other triangle is at least ``d_K - max_t R_t``
    away (``d_K``: the K-th centroid distance, ``R_t``: centroid-to-vertex radius), which
    certifies the answer once it exceeds the best distance; otherwise ``K`` grows fourfold.
    Both paths return the same distances (the face may differ on ties, e.g. a closest point
    on a shared edge).

    Args:
        vertices: ``(V, 3)`` float64 positions [m].
        faces: ``(F, 3)`` int64 vertex indices (validated by the caller, e.g. ``Mesh``).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self._numba_structs = None
        self._numpy_structs = None

    def compiled_arrays(self) -> tuple:
        """The compiled BVH: ``(T (F, 9) triangles in leaf order, degen (F,), order (F,),
        lo (n, 3), hi (n, 3), left (n,), right (n,), start (n,), count (n,))``, root node 0,
        leaves with ``left = -1`` hold ``T[start:start + count]`` (for :func:`bvh_nearest_d2`)."""
        return self._compiled()

    def _compiled(self):
        if self._numba_structs is None:
            tri = self.vertices[self.faces]  # (F, 3, 3)
            order, bmin, bmax, left, right, start, count = _build_bvh(
                np.ascontiguousarray(tri.min(axis=1)), np.ascontiguousarray(tri.max(axis=1)),
                np.ascontiguousarray(tri.mean(axis=1)), 8
            )
            T = np.ascontiguousarray(tri[order].reshape(-1, 9))  # triangles in leaf order
            cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            scale = np.maximum(np.sum((tri[:, 1] - tri[:, 0]) ** 2, axis=1), np.sum((tri[:, 2] - tri[:, 0]) ** 2, axis=1))
            degen = (np.sum(cr * cr, axis=1) <= 1e-24 * scale * scale)[order]
            self._numba_structs = (T, degen, order, bmin, bmax, left, right, start, count)
        return self._numba_structs

    def _centroid_search(self):
        if self._numpy_structs is None:
            tri = self.vertices[self.faces]  # (F, 3, 3)
            cen = tri.mean(axis=1)
            R = np.linalg.norm(tri - cen[:, None, :], axis=2).max(axis=1)  # centroid-to-vertex radius
            F = R.size
            # A few triangles much larger than the rest would inflate the search bound of every
            # query; those are tested against every query directly instead.
            big = np.zeros(F, dtype=bool)
            if F > 16:
                med = float(np.median(R))
                cand = np.argsort(-R)[:64]
                big[cand[R[cand] > 4.0 * med]] = True
            small = np.flatnonzero(~big)
            big = np.flatnonzero(big)
            tree = KDTree(cen[small])
            r_max = float(R[small].max())
            self._numpy_structs = (tree, small, big, r_max)
        return self._numpy_structs

    def closest(self, q: np.ndarray, use_numba: bool | None = None):
        """Exact closest point on the triangles to each query ``q`` ``(Q, 3)`` [m].

        Returns ``(points (Q, 3) [m], dist (Q,) [m], face (Q,) int64)``.
        """
        use_numba = HAVE_NUMBA if use_numba is None else use_numba
        q = np.ascontiguousarray(q, dtype=np.float64)
        if use_numba:
            return _bvh_closest(q, *self._compiled())
        tree, small, big, r_max = self._centroid_search()
        n_small = small.size
        Q = q.shape[0]
        out_p = np.empty((Q, 3))
        out_d = np.empty(Q)
        out_f = np.empty(Q, dtype=np.int64)
        todo = np.arange(Q)
        K = min(16, n_small)
        while todo.size:
            d, i = tree.query(q[todo], k=K)
            if K == 1:
                d, i = d[:, None], i[:, None]
            p, dd, f, ok = _closest_numpy(q[todo], small[i], d, self.vertices, self.faces, r_max, big, K >= n_small)
            done = todo[ok]
            out_p[done], out_d[done], out_f[done] = p[ok], dd[ok], f[ok]
            todo = todo[~ok]
            K = min(4 * K, n_small)
        return out_p, out_d, out_f
