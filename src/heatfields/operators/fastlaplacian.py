"""A parallel point-cloud Laplacian: the local tangent-plane Delaunay construction of
``robust_laplacian`` (Sharp & Crane 2020) without its intrinsic flips (Sec. 2.3.1), or with
them (``flips=True``, ``method="fast_idt"``).

For each point ``i`` with neighbours ``j`` (its ``n_neighbors`` nearest), projected to the
tangent plane of ``i`` as ``d_j`` (2-D), the triangles of the 2-D Delaunay triangulation of
``{0} u {d_j}`` incident to the centre form its *fan*. They are found without a full
triangulation: under the inversion ``q = d / |d|^2`` circles through the centre become lines,
so ``(0, a, b)`` is Delaunay iff no other ``q_c`` lies beyond the line ``q_a q_b``, i.e. iff
``q_a q_b`` is an edge of the convex hull of ``{0} u {q_j}`` not incident to ``0``. One
monotone-chain hull of at most ``n_neighbors`` points per point, embarrassingly parallel.

All fans together form the triangle soup that ``robust_laplacian`` hands to its tufted cover
(a triangle found by all three of its vertices appears three times). From it::

    l_e <- l_e + eps,  eps = max(0, max_f max_corners (delta - (l_a + l_b - l_c))),
                       delta = mollify_factor * mean(l)                 (mollification)
    C_ij = -(1/3) sum_{f ∋ ij} cot(theta_f^ij) / 2,   C_ii = -sum_j C_ij    (Eq. 2.13)
    M_ii =  (1/3) sum_{f ∋ i} A_f / 3                                    (lumped mass)

with the cotangents from the (mollified) edge lengths, ``cot = (a^2 + b^2 - c^2) / (4 A)``.
The factor 1/3 undoes the triple cover. What is left out is the intrinsic Delaunay flipping of
the tufted cover: the fans are Delaunay in each centre's tangent plane already, and the
difference to ``robust_laplacian`` is measured in the tests (spectrum on a sphere) and by
``heatfields bench fields``.

With ``flips=True`` the missing step is done, in ``robust_laplacian``'s order: the soup's
*tufted cover* (both sides of every soup face; around an edge with ``m`` incident faces, sorted
by their angle about the edge, the ``2m`` sides are glued pairwise, each face's side facing
the next face to that face's side facing back), mollification of its edge lengths
(``delta = mollify_factor x`` the mean length of the distinct soup edges, every length shifted
by ``max(0, max_f (delta - triangle-inequality slack))``), edge-length intrinsic Delaunay flips
(work stack; an edge is flipped while the cotangents of its two opposite angles sum below
``-1e-10``, the new diagonal from the law of cosines on the unfolded pair), then the cotangent
weights and lumped masses of the flipped cover divided by ``2 x 3`` (two sides, triple cover).
Measured against ``robust_laplacian`` (``||dC||_F / ||C||_F``, mass): random-sampled 10k sphere
2.7% / 2.3% (no flips: 74% / 11%), Fibonacci 10k 0.5% / 0.4%, bottle scan 12k 26% / 6.9%
(no flips: 158% / 12%; the rest sits in rows of near-coincident point pairs, 0.1-2% of the
median spacing apart, whose huge weights are sensitive to the tangent planes: without the 60
worst of 12,000 rows the stiffness difference is 2.6%).
The flips are global (a flip's effect travels), so the incremental updater keeps ``flips=False``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .._numba import HAVE_NUMBA, njit, prange
from ..errors import GeometryError

__all__ = ["local_delaunay_fans", "fans_kernel", "fan_triangles", "triangle_soup_laplacian", "pointcloud_fans", "FaceGradient",
           "intrinsic_delaunay_cover"]


def local_delaunay_fans(points, normals, nbr_idx, centres=None):
    """Delaunay fans of every point, or of the points ``centres`` (see module docstring).

    Args:
        points: ``(N, 3)`` positions [m].
        normals: ``(R, 3)`` unit normals of the centres (the tangent planes).
        nbr_idx: ``(R, k)`` int64 neighbour indices of the centres; entries equal to the
            centre's own index are skipped (so a kNN list with self first can be passed as is).
        centres: ``(R,)`` centre indices (default all points, ``R = N``).

    Returns:
        ``(fan, count)``: ``fan`` ``(R, k, 2)`` int64 with the pairs ``(a, b)`` of the
        triangles ``(centre, a, b)`` (counter-clockwise about the normal) in its first
        ``count[r]`` rows.
    """
    if centres is None:
        centres = np.arange(nbr_idx.shape[0], dtype=np.int64)
    return fans_kernel(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(normals, dtype=np.float64),
        np.ascontiguousarray(nbr_idx, dtype=np.int64),
        np.ascontiguousarray(centres, dtype=np.int64),
    )


@njit(inline="always")
def _hull_push(H, h, floor, s, hx, hy):
    """One step of Andrew's monotone chain: pop from the chain ``H[:h]`` (never below ``floor``
    entries) while its last two points and point ``s`` do not turn counter-clockwise, then push
    ``s``; returns the new length."""
    while h >= floor:
        o, a = H[h - 2], H[h - 1]
        cr = (hx[a] - hx[o]) * (hy[s] - hy[o]) - (hy[a] - hy[o]) * (hx[s] - hx[o])
        if cr <= 0.0:
            h -= 1
        else:
            break
    H[h] = s
    return h + 1


@njit(inline="always")
def _sort_by_key(key, val, lo, hi):
    """Stable insertion sort of ``key[lo:hi]`` ascending, ``val[lo:hi]`` carried along (short
    runs: a sparse row, the sides around one soup edge)."""
    for q in range(lo + 1, hi):
        kq, vq = key[q], val[q]
        t = q - 1
        while t >= lo and key[t] > kq:
            key[t + 1] = key[t]
            val[t + 1] = val[t]
            t -= 1
        key[t + 1] = kq
        val[t + 1] = vq


@njit(parallel=True)
def fans_kernel(points, normals, nbr_idx, centres):
    """Compiled body of :func:`local_delaunay_fans` (all arguments required, contiguous)."""
    R, K = nbr_idx.shape
    fan = np.full((R, K, 2), -1, dtype=np.int64)
    count = np.zeros(R, dtype=np.int64)
    for r in prange(R):
        i = centres[r]
        n0, n1, n2 = normals[r, 0], normals[r, 1], normals[r, 2]
        # tangent basis: t1 = projection of the world axis least aligned with n
        ax = 0
        if abs(n1) < abs(n0):
            ax = 1
        if abs(n2) < min(abs(n0), abs(n1)):
            ax = 2
        e0 = 1.0 if ax == 0 else 0.0
        e1 = 1.0 if ax == 1 else 0.0
        e2 = 1.0 if ax == 2 else 0.0
        dn = e0 * n0 + e1 * n1 + e2 * n2
        a0, a1, a2 = e0 - dn * n0, e1 - dn * n1, e2 - dn * n2
        la = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a0, a1, a2 = a0 / la, a1 / la, a2 / la
        b0, b1, b2 = n1 * a2 - n2 * a1, n2 * a0 - n0 * a2, n0 * a1 - n1 * a0
        # inverted projected neighbours, plus the centre (origin) as label -1
        qx = np.empty(K)
        qy = np.empty(K)
        lab = np.empty(K, dtype=np.int64)
        m = 0
        scale = 0.0
        for c in range(K):
            j = nbr_idx[r, c]
            if j == i or j < 0:
                continue
            d0 = points[j, 0] - points[i, 0]
            d1 = points[j, 1] - points[i, 1]
            d2 = points[j, 2] - points[i, 2]
            x = d0 * a0 + d1 * a1 + d2 * a2
            y = d0 * b0 + d1 * b1 + d2 * b2
            r2 = x * x + y * y
            scale = max(scale, r2)
            qx[m] = x
            qy[m] = y
            lab[m] = j
            m += 1
        # drop neighbours projecting (almost) onto the centre; invert the rest
        mm = 0
        for c in range(m):
            r2 = qx[c] * qx[c] + qy[c] * qy[c]
            if r2 > 1e-20 * scale:
                qx[mm] = qx[c] / r2
                qy[mm] = qy[c] / r2
                lab[mm] = lab[c]
                mm += 1
        if mm < 2:
            continue
        # points for the hull: the mm inverted neighbours and the origin
        P = mm + 1
        hx = np.empty(P)
        hy = np.empty(P)
        hl = np.empty(P, dtype=np.int64)
        for c in range(mm):
            hx[c] = qx[c]
            hy[c] = qy[c]
            hl[c] = lab[c]
        hx[mm] = 0.0
        hy[mm] = 0.0
        hl[mm] = -1
        # insertion sort by (x, y)
        for s in range(1, P):
            xs, ys, ls = hx[s], hy[s], hl[s]
            t = s - 1
            while t >= 0 and (hx[t] > xs or (hx[t] == xs and hy[t] > ys)):
                hx[t + 1] = hx[t]
                hy[t + 1] = hy[t]
                hl[t + 1] = hl[t]
                t -= 1
            hx[t + 1] = xs
            hy[t + 1] = ys
            hl[t + 1] = ls
        # Andrew's monotone chain, counter-clockwise, collinear points dropped
        H = np.empty(2 * P, dtype=np.int64)
        h = 0
        for s in range(P):
            h = _hull_push(H, h, 2, s, hx, hy)
        lower = h + 1
        for s in range(P - 2, -1, -1):
            h = _hull_push(H, h, lower, s, hx, hy)
        # H[0..h-1] closes on itself (H[h-1] == H[0]); edges not touching the origin are fan triangles
        f = 0
        for e in range(h - 1):
            la_ = hl[H[e]]
            lb_ = hl[H[e + 1]]
            if la_ < 0 or lb_ < 0:
                continue
            # the origin must lie strictly on the inner (left) side of the hull edge
            ux, uy = hx[H[e + 1]] - hx[H[e]], hy[H[e + 1]] - hy[H[e]]
            cr = ux * (0.0 - hy[H[e]]) - uy * (0.0 - hx[H[e]])
            if cr <= 0.0:
                continue
            fan[r, f, 0] = la_
            fan[r, f, 1] = lb_
            f += 1
        count[r] = f
    return fan, count


def fan_triangles(points: np.ndarray, normals: np.ndarray, nbr_idx: np.ndarray, centres=None) -> np.ndarray:
    """``(T, 3)`` int64 triangle soup ``(i, a, b)`` of the Delaunay fans of all points (or of
    ``centres``, with ``normals`` and ``nbr_idx`` given per centre); each triangle appears once
    per vertex that finds it."""
    if centres is None:
        centres = np.arange(np.shape(nbr_idx)[0], dtype=np.int64)
    centres = np.asarray(centres, dtype=np.int64)
    fan, count = local_delaunay_fans(points, normals, nbr_idx, centres)
    R, K = fan.shape[:2]
    keep = np.arange(K)[None, :] < count[:, None]
    centre = np.broadcast_to(centres[:, None], (R, K))[keep]
    return np.stack([centre, fan[:, :, 0][keep], fan[:, :, 1][keep]], axis=1)


def triangle_soup_laplacian(points: np.ndarray, T: np.ndarray, mollify_factor: float = 1e-5, cover: float = 3.0,
                            flips: bool = False, return_flips: bool = False):
    """Cotangent weak Laplacian ``C`` (PSD) and lumped mass diagonal ``m`` of a triangle soup
    ``T`` ``(F, 3)`` over ``points`` ``(N, 3)``, from mollified edge lengths, both divided by
    ``cover`` (3 for the triple cover of the fans). Returns ``(C csr, m (N,))``: canonical CSR
    (sorted columns, duplicates summed, every diagonal entry stored). Compiled
    (:func:`soup_laplacian_kernel`; :func:`_triangle_soup_laplacian_numpy` is its twin, equal up
    to the order in which duplicate entries are summed).

    With ``flips=True`` the operator is that of the intrinsic Delaunay triangulation of the
    soup's tufted cover (:func:`idt_laplacian_kernel`, ``robust_laplacian``'s construction;
    mollification before the flips, as there); ``return_flips`` appends the number of flips.
    Raises :class:`GeometryError` when the flips do not terminate."""
    if flips:
        P = np.ascontiguousarray(points, dtype=np.float64)
        N = P.shape[0]
        Ti = np.ascontiguousarray(T, dtype=np.int64).reshape(-1, 3)
        indptr, indices, data, m, n_flips = idt_laplacian_kernel(P, Ti, float(mollify_factor), float(cover), 1e-10,
                                                                 _max_flips(6 * Ti.shape[0]))
        if n_flips < 0:
            raise GeometryError("intrinsic Delaunay flipping did not terminate within "
                                f"{_max_flips(6 * Ti.shape[0])} flips (degenerate edge lengths?)")
        C = sp.csr_matrix((data, indices, indptr), shape=(N, N))
        C.has_sorted_indices = True
        C.has_canonical_format = True
        return (C, m, int(n_flips)) if return_flips else (C, m)
    if not HAVE_NUMBA:
        return _triangle_soup_laplacian_numpy(points, T, mollify_factor, cover)
    P = np.ascontiguousarray(points, dtype=np.float64)
    N = P.shape[0]
    indptr, indices, data, m = soup_laplacian_kernel(P, np.ascontiguousarray(T, dtype=np.int64).reshape(-1, 3),
                                                     float(mollify_factor), float(cover))
    C = sp.csr_matrix((data, indices, indptr), shape=(N, N))
    C.has_sorted_indices = True
    C.has_canonical_format = True
    return C, m


@njit
def soup_laplacian_kernel(points, T, mollify_factor, cover):
    """Compiled :func:`triangle_soup_laplacian`: ``(indptr, indices, data, m)`` of ``C``.

    The lengths, mollification, Heron areas and cotangents of the numpy twin, then the CSR
    built directly: entries counted and placed per row, duplicates merged through a column
    map, each row's columns sorted."""
    N = points.shape[0]
    F = T.shape[0]
    la = np.empty(F)
    lb = np.empty(F)
    lc = np.empty(F)
    tot = 0.0
    for f in range(F):
        i, j, k = T[f, 0], T[f, 1], T[f, 2]
        a = 0.0
        b = 0.0
        c = 0.0
        for d in range(3):
            x = points[k, d] - points[j, d]
            a += x * x
            y = points[i, d] - points[k, d]
            b += y * y
            z = points[j, d] - points[i, d]
            c += z * z
        la[f] = np.sqrt(a)
        lb[f] = np.sqrt(b)
        lc[f] = np.sqrt(c)
        tot += la[f] + lb[f] + lc[f]
    if mollify_factor > 0 and F > 0:
        delta = mollify_factor * tot / (3 * F)
        eps = 0.0
        for f in range(F):
            a, b, c = la[f], lb[f], lc[f]
            g = min(min(a + b - c, b + c - a), c + a - b)
            eps = max(eps, delta - g)
        for f in range(F):
            la[f] += eps
            lb[f] += eps
            lc[f] += eps
    w = 0.5 / cover
    off = np.empty((F, 3))  # -w cot at corners i, j, k: entries (j,k), (k,i), (i,j) and transposes
    m = np.zeros(N)
    deg = np.zeros(N + 1, dtype=np.int64)
    for f in range(F):
        a2, b2, c2 = la[f] * la[f], lb[f] * lb[f], lc[f] * lc[f]
        s16 = 2 * (a2 * b2 + b2 * c2 + c2 * a2) - (a2 * a2 + b2 * b2 + c2 * c2)
        area = 0.25 * np.sqrt(max(s16, 0.0))
        inv = 1.0 / max(4.0 * area, 1e-300) if area > 0 else 0.0
        off[f, 0] = -w * ((b2 + c2 - a2) * inv)
        off[f, 1] = -w * ((c2 + a2 - b2) * inv)
        off[f, 2] = -w * ((a2 + b2 - c2) * inv)
        ma = area / (3.0 * cover)
        for v in range(3):
            m[T[f, v]] += ma
            deg[T[f, v] + 1] += 2
    indptr, indices, data = _csr_from_faces(N, T, off, deg)
    return indptr, indices, data, m


@njit
def _csr_from_faces(N, T, off, deg):
    """Canonical CSR ``(indptr, indices, data)`` of the weak Laplacian of faces ``T`` with the
    off-diagonal entries ``off[f, c]`` at the edge opposite corner ``c`` (and transposed), rows
    summing to zero; ``deg[v + 1]`` holds ``2 x`` the corners at ``v`` on entry (and is consumed)."""
    F = T.shape[0]
    for v in range(N):
        deg[v + 1] += deg[v] + 1  # + the diagonal
    # raw entries per row (row v gets two entries per face corner at v: the two other corners)
    fill = deg[:N].copy()
    rc = np.empty(deg[N], dtype=np.int64)
    rv = np.empty(deg[N])
    for f in range(F):
        i, j, k = T[f, 0], T[f, 1], T[f, 2]
        for (r, c, x) in ((j, k, off[f, 0]), (k, i, off[f, 1]), (i, j, off[f, 2]),
                          (k, j, off[f, 0]), (i, k, off[f, 1]), (j, i, off[f, 2])):
            rc[fill[r]] = c
            rv[fill[r]] = x
            fill[r] += 1
    pos = np.full(N, -1, dtype=np.int64)
    indptr = np.zeros(N + 1, dtype=np.int64)
    indices = np.empty(deg[N], dtype=np.int32)
    data = np.empty(deg[N])
    out = 0
    for v in range(N):
        start = out
        dsum = 0.0
        # the diagonal first, so the row map holds it
        pos[v] = out
        indices[out] = v
        data[out] = 0.0
        out += 1
        for q in range(deg[v], fill[v]):
            c = rc[q]
            dsum -= rv[q]
            if pos[c] < 0:
                pos[c] = out
                indices[out] = c
                data[out] = rv[q]
                out += 1
            else:
                data[pos[c]] += rv[q]
        data[pos[v]] += dsum
        for q in range(start, out):
            pos[indices[q]] = -1
        _sort_by_key(indices, data, start, out)  # the row by column
        indptr[v + 1] = out
    return indptr, indices[:out].copy(), data[:out].copy()


def _triangle_soup_laplacian_numpy(points: np.ndarray, T: np.ndarray, mollify_factor: float = 1e-5,
                                   cover: float = 3.0):
    """The numpy twin of :func:`triangle_soup_laplacian` (scipy assembly)."""
    N = points.shape[0]
    i, j, k = T[:, 0], T[:, 1], T[:, 2]
    # edge lengths opposite each corner: a = |jk| (opposite i), b = |ki|, c = |ij|
    a = np.linalg.norm(points[k] - points[j], axis=1)
    b = np.linalg.norm(points[i] - points[k], axis=1)
    c = np.linalg.norm(points[j] - points[i], axis=1)
    if mollify_factor > 0 and T.shape[0]:
        delta = mollify_factor * float(np.mean(np.concatenate([a, b, c])))
        eps = max(0.0, float(np.max(delta - np.minimum(np.minimum(a + b - c, b + c - a), c + a - b))))
        a, b, c = a + eps, b + eps, c + eps
    a2, b2, c2 = a * a, b * b, c * c
    # Heron in the stable (Kahan) form is unnecessary after mollification; 16 A^2 = ...
    s16 = 2 * (a2 * b2 + b2 * c2 + c2 * a2) - (a2 * a2 + b2 * b2 + c2 * c2)
    area = 0.25 * np.sqrt(np.maximum(s16, 0.0))
    inv = np.where(area > 0, 1.0 / np.maximum(4.0 * area, 1e-300), 0.0)
    cot_i = (b2 + c2 - a2) * inv  # angle at i, opposite edge jk
    cot_j = (c2 + a2 - b2) * inv
    cot_k = (a2 + b2 - c2) * inv
    w = 0.5 / cover
    off = -w * np.concatenate([cot_i, cot_j, cot_k])
    diag = np.bincount(np.concatenate([j, k, i, k, i, j]), weights=-np.concatenate([off, off]), minlength=N)
    rows = np.concatenate([j, k, i, k, i, j, np.arange(N)])
    cols = np.concatenate([k, i, j, j, k, i, np.arange(N)])
    C = sp.csr_matrix((np.concatenate([off, off, diag]), (rows, cols)), shape=(N, N))
    C.sum_duplicates()
    m = np.bincount(T.reshape(-1), weights=np.repeat(area / (3.0 * cover), 3), minlength=N)
    return C, m


def pointcloud_fans(cloud, n_neighbors: int = 30) -> np.ndarray:
    """``(T, 3)`` Delaunay-fan triangle soup of a :class:`~heatfields.PointCloud` (its normals as
    tangent planes, ``n_neighbors`` nearest points), cached in ``cloud.operator_cache``."""
    key = ("fan_triangles", int(n_neighbors))
    cache = cloud.operator_cache
    if key not in cache:
        nn = int(n_neighbors)
        P = cloud.points
        idx = cloud.neighbours(nn + 1)[1]  # the cloud's shared neighbour table (self first)
        T = fan_triangles(P, cloud.normals, idx)
        T.setflags(write=False)
        cache[key] = T
    return cache[key]


class FaceGradient:
    """Piecewise-linear gradient on a triangle soup ``T`` ``(F, 3)``: ``G`` ``(3F, N)`` sparse with
    rows ``[x; y; z]`` components, ``grad u |_f = sum_{v in f} u_v (n_f x e_v) / (2 A_f)`` (``e_v``
    the edge opposite ``v``, counter-clockwise). With face weights ``w_f = A_f / cover`` the
    un-mollified cotangent Laplacian is ``C = G^T W G`` (the Laplacian of
    :func:`triangle_soup_laplacian` up to the mollification shift), so the divergence
    ``G^T W X`` is consistent with it; zero-area faces get zero rows.

    Attributes:
        G: the sparse operator; ``area``: ``(F,)`` face areas [m^2]; ``weight``: ``(F,)``
        ``area / cover``; ``mean_edge``: mean edge length of the soup [m].
    """

    def __init__(self, points: np.ndarray, T: np.ndarray, cover: float = 3.0):
        P = np.asarray(points, dtype=np.float64)
        T = np.asarray(T, dtype=np.int64)
        i, j, k = T[:, 0], T[:, 1], T[:, 2]
        e_i, e_j, e_k = P[k] - P[j], P[i] - P[k], P[j] - P[i]
        nrm = np.cross(e_k, P[k] - P[i])
        a2 = np.linalg.norm(nrm, axis=1)  # twice the area
        ok = a2 > 1e-14 * np.max(a2, initial=0.0)
        inv = np.where(ok, 1.0 / np.where(ok, a2, 1.0), 0.0)
        nu = nrm * inv[:, None]
        F = T.shape[0]
        grads = [np.cross(nu, e) * inv[:, None] for e in (e_i, e_j, e_k)]  # (F, 3) each
        rows = np.concatenate([np.tile(np.arange(F) + c * F, 3) for c in range(3)])
        cols = np.tile(np.concatenate([i, j, k]), 3)
        vals = np.concatenate([np.concatenate([g[:, c] for g in grads]) for c in range(3)])
        self.G = sp.csr_matrix((vals, (rows, cols)), shape=(3 * F, P.shape[0]))
        self.n = P.shape[0]
        self.n_faces = F
        self.area = 0.5 * a2
        self.weight = self.area / cover
        self.mean_edge = float(np.mean(np.linalg.norm(np.concatenate([e_i, e_j, e_k]), axis=1))) if F else 0.0

    def apply(self, u: np.ndarray) -> np.ndarray:
        """``(F, 3)`` face gradients of ``u`` ``(N,)``."""
        return np.ascontiguousarray((self.G @ np.asarray(u, dtype=np.float64)).reshape(3, self.n_faces).T)

    def weak_divergence(self, X: np.ndarray) -> np.ndarray:
        """``(N,)`` ``G^T W X`` for face vectors ``X`` ``(F, 3)``: the right-hand side of
        ``C phi = ...`` in the weak form of ``Delta phi = div X`` (C PSD)."""
        return self.G.T @ (np.asarray(X) * self.weight[:, None]).T.reshape(-1)


# --- intrinsic Delaunay flips of the tufted cover (``flips=True``) ----------------------------------
#
# The cover: soup face f = (i, j, k) becomes two cover faces, 2f = (i, j, k) and 2f + 1 = (i, k, j)
# (its two sides). Cover halfedge 3 g + c runs from corner c to corner c + 1 of cover face g. Around
# every soup edge {u, v} with m incident soup faces the 2m sides are glued in the order of the faces'
# angles about the edge (Sharp & Crane 2020, Sec. 4.1): the side of face a facing the wedge towards
# face a + 1 to the side of face a + 1 facing back (cyclically; m = 1 glues a face's two sides).


@njit
def tufted_cover_kernel(points, T):
    """``(V, tw, L, mean_edge)`` of the tufted cover of soup ``T`` (embedded lengths, not mollified):
    ``V`` ``(2F, 3)`` cover faces, ``tw`` ``(6F,)`` twin halfedges, ``L`` ``(6F,)`` halfedge lengths,
    ``mean_edge`` the mean length of the distinct soup edges."""
    N = points.shape[0]
    F = T.shape[0]
    V = np.empty((2 * F, 3), dtype=np.int64)
    for f in range(F):
        V[2 * f, 0], V[2 * f, 1], V[2 * f, 2] = T[f, 0], T[f, 1], T[f, 2]
        V[2 * f + 1, 0], V[2 * f + 1, 1], V[2 * f + 1, 2] = T[f, 0], T[f, 2], T[f, 1]
    # soup sides (f, c) bucketed by their smaller vertex, then sorted by the larger one
    cnt = np.zeros(N + 1, dtype=np.int64)
    for f in range(F):
        for c in range(3):
            cnt[min(T[f, c], T[f, (c + 1) % 3]) + 1] += 1
    for v in range(N):
        cnt[v + 1] += cnt[v]
    fill = cnt[:N].copy()
    side = np.empty(3 * F, dtype=np.int64)
    other = np.empty(3 * F, dtype=np.int64)  # the larger vertex of each bucketed side
    for f in range(F):
        for c in range(3):
            u = min(T[f, c], T[f, (c + 1) % 3])
            side[fill[u]] = 3 * f + c
            other[fill[u]] = max(T[f, c], T[f, (c + 1) % 3])
            fill[u] += 1
    tw = np.full(6 * F, -1, dtype=np.int64)
    L = np.empty(6 * F)
    tot = 0.0
    n_edges = 0
    ang = np.empty(3 * F)
    for u in range(N):
        s0, s1 = cnt[u], cnt[u + 1]
        _sort_by_key(other, side, s0, s1)  # the bucket by the other vertex
        q = s0
        while q < s1:
            v = other[q]
            r = q + 1
            while r < s1 and other[r] == v:
                r += 1
            # the edge u -> v, an orthonormal frame (b1, b2) with b1 x b2 along it
            e0 = points[v, 0] - points[u, 0]
            e1 = points[v, 1] - points[u, 1]
            e2 = points[v, 2] - points[u, 2]
            le = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            tot += le
            n_edges += 1
            ex, ey, ez = e0 / le, e1 / le, e2 / le
            if abs(ex) <= abs(ey) and abs(ex) <= abs(ez):
                ax, ay, az = 1.0, 0.0, 0.0
            elif abs(ey) <= abs(ez):
                ax, ay, az = 0.0, 1.0, 0.0
            else:
                ax, ay, az = 0.0, 0.0, 1.0
            d = ax * ex + ay * ey + az * ez
            b10, b11, b12 = ax - d * ex, ay - d * ey, az - d * ez
            nb = np.sqrt(b10 * b10 + b11 * b11 + b12 * b12)
            b10, b11, b12 = b10 / nb, b11 / nb, b12 / nb
            b20, b21, b22 = ey * b12 - ez * b11, ez * b10 - ex * b12, ex * b11 - ey * b10
            for p in range(q, r):
                s = side[p]
                w = T[s // 3, (s % 3 + 2) % 3]
                w0 = points[w, 0] - points[u, 0]
                w1 = points[w, 1] - points[u, 1]
                w2 = points[w, 2] - points[u, 2]
                ang[p] = np.arctan2(w0 * b20 + w1 * b21 + w2 * b22, w0 * b10 + w1 * b11 + w2 * b12)
            _sort_by_key(ang, side, q, r)  # the faces about the edge by angle
            m = r - q
            for p in range(m):
                sa = side[q + p]
                sb = side[q + (p + 1) % m]
                fa, ca = sa // 3, sa % 3
                fb, cb = sb // 3, sb % 3
                # the halfedge u -> v of face a and v -> u of face b (copy 0 keeps the soup's
                # direction; soup side c is reversed in copy 1 at slot 2 - c)
                if T[fa, ca] == u:
                    ha = 6 * fa + ca
                else:
                    ha = 6 * fa + 3 + (2 - ca)
                if T[fb, cb] == u:
                    hb = 6 * fb + 3 + (2 - cb)
                else:
                    hb = 6 * fb + cb
                tw[ha] = hb
                tw[hb] = ha
                L[ha] = le
                L[hb] = le
            q = r
    return V, tw, L, tot / max(n_edges, 1)


@njit(inline="always")
def _cot_opp(la, lb, lc):
    """Cotangent of the angle opposite ``lc`` in the triangle with sides ``la, lb, lc``."""
    a2, b2, c2 = la * la, lb * lb, lc * lc
    s16 = 2 * (a2 * b2 + b2 * c2 + c2 * a2) - (a2 * a2 + b2 * b2 + c2 * c2)
    ar4 = np.sqrt(max(s16, 0.0))  # 4 * area
    if ar4 <= 0.0:
        return 0.0
    return (a2 + b2 - c2) / ar4


@njit(inline="always")
def _cot_sum(L, tw, h):
    """Cotangent weight sum of the two angles opposite halfedge ``h`` and its twin."""
    t = tw[h]
    gh, ch = h // 3, h % 3
    gt, ct = t // 3, t % 3
    return (_cot_opp(L[3 * gh + (ch + 1) % 3], L[3 * gh + (ch + 2) % 3], L[h])
            + _cot_opp(L[3 * gt + (ct + 1) % 3], L[3 * gt + (ct + 2) % 3], L[t]))


@njit
def flip_to_delaunay_kernel(V, tw, L, eps, max_flips):
    """Intrinsic Delaunay flips of the cover ``(V, tw, L)`` in place (edge-length based, a work
    stack of edges): an edge is flipped while the cotangents of its two opposite angles sum to
    less than ``-eps``. Returns the number of flips, ``-1`` when ``max_flips`` was reached."""
    H = tw.shape[0]
    cap = H + 16
    stack = np.empty(cap, dtype=np.int64)
    top = 0
    for h in range(H):
        if h < tw[h]:
            stack[top] = h
            top += 1
    flips = 0
    while top > 0:
        top -= 1
        h = stack[top]
        t = tw[h]
        gA, gB = h // 3, t // 3
        if gA == gB:
            continue
        if _cot_sum(L, tw, h) >= -eps:
            continue
        if flips >= max_flips:
            return -1
        cA, cB = h % 3, t % 3
        # A = [a, b, x] from h = a -> b; B = [b, a, y] from t = b -> a
        a = V[gA, cA]
        b = V[gA, (cA + 1) % 3]
        x = V[gA, (cA + 2) % 3]
        y = V[gB, (cB + 2) % 3]
        hn, hp = 3 * gA + (cA + 1) % 3, 3 * gA + (cA + 2) % 3
        tn, tp = 3 * gB + (cB + 1) % 3, 3 * gB + (cB + 2) % 3
        l_ab, l_bx, l_xa = L[h], L[hn], L[hp]
        l_ay, l_yb = L[tn], L[tp]
        o_bx, o_xa, o_ay, o_yb = tw[hn], tw[hp], tw[tn], tw[tp]
        # the new diagonal x - y: the two triangles unfolded about ab (law of cosines at a)
        ca1 = (l_ab * l_ab + l_xa * l_xa - l_bx * l_bx) / (2 * l_ab * l_xa)
        ca2 = (l_ab * l_ab + l_ay * l_ay - l_yb * l_yb) / (2 * l_ab * l_ay)
        ca1 = min(1.0, max(-1.0, ca1))
        ca2 = min(1.0, max(-1.0, ca2))
        sa1 = np.sqrt(1.0 - ca1 * ca1)
        sa2 = np.sqrt(1.0 - ca2 * ca2)
        cs = ca1 * ca2 - sa1 * sa2  # cos(alpha1 + alpha2)
        l_xy = np.sqrt(max(l_xa * l_xa + l_ay * l_ay - 2 * l_xa * l_ay * cs, 0.0))
        # A' = [y, x, a]: y->x, x->a, a->y;  B' = [x, y, b]: x->y, y->b, b->x
        V[gA, 0], V[gA, 1], V[gA, 2] = y, x, a
        V[gB, 0], V[gB, 1], V[gB, 2] = x, y, b
        hA, hB = 3 * gA, 3 * gB
        # the outer halfedges' twins; a twin may itself be one of the four rewritten slots
        outer = ((hA + 1, o_xa, l_xa), (hA + 2, o_ay, l_ay), (hB + 1, o_yb, l_yb), (hB + 2, o_bx, l_bx))
        for (slot, o, lo) in outer:
            # map an old slot to its new place
            if o == hp:
                o = hA + 1
            elif o == tn:
                o = hA + 2
            elif o == tp:
                o = hB + 1
            elif o == hn:
                o = hB + 2
            tw[slot] = o
            tw[o] = slot
            L[slot] = lo
        tw[hA] = hB
        tw[hB] = hA
        L[hA] = l_xy
        L[hB] = l_xy
        flips += 1
        for slot in (hA + 1, hA + 2, hB + 1, hB + 2):
            if top >= cap:
                grown = np.empty(2 * cap, dtype=np.int64)
                grown[:cap] = stack
                stack = grown
                cap *= 2
            stack[top] = slot
            top += 1
    return flips


@njit
def idt_laplacian_kernel(points, T, mollify_factor, cover, eps, max_flips):
    """Compiled :func:`triangle_soup_laplacian` with ``flips=True``: ``(indptr, indices, data, m,
    flips)``. Tufted cover, mollification (``delta = mollify_factor x`` the mean distinct-edge
    length, every length shifted by ``max(0, max_f (delta - triangle-inequality slack))``),
    intrinsic Delaunay flips, then cotangent weights and lumped masses of the cover divided by
    ``2 cover`` (the cover holds both sides of every soup face)."""
    N = points.shape[0]
    V, tw, L, mean_edge = tufted_cover_kernel(points, T)
    G = V.shape[0]
    if mollify_factor > 0 and G > 0:
        delta = mollify_factor * mean_edge
        shift = 0.0
        for g in range(G):
            a, b, c = L[3 * g], L[3 * g + 1], L[3 * g + 2]
            shift = max(shift, delta - min(min(a + b - c, b + c - a), c + a - b))
        for h in range(3 * G):
            L[h] += shift
    flips = flip_to_delaunay_kernel(V, tw, L, eps, max_flips)
    w = 0.5 / (2.0 * cover)
    off = np.empty((G, 3))
    m = np.zeros(N)
    deg = np.zeros(N + 1, dtype=np.int64)
    for g in range(G):
        la, lb, lc = L[3 * g + 1], L[3 * g + 2], L[3 * g]  # opposite corners 0, 1, 2
        a2, b2, c2 = la * la, lb * lb, lc * lc
        s16 = 2 * (a2 * b2 + b2 * c2 + c2 * a2) - (a2 * a2 + b2 * b2 + c2 * c2)
        area = 0.25 * np.sqrt(max(s16, 0.0))
        inv = 1.0 / (4.0 * area) if area > 0 else 0.0
        off[g, 0] = -w * ((b2 + c2 - a2) * inv)
        off[g, 1] = -w * ((c2 + a2 - b2) * inv)
        off[g, 2] = -w * ((a2 + b2 - c2) * inv)
        ma = area / (3.0 * 2.0 * cover)
        for v in range(3):
            m[V[g, v]] += ma
            deg[V[g, v] + 1] += 2
    indptr, indices, data = _csr_from_faces(N, V, off, deg)
    return indptr, indices, data, m, flips


def intrinsic_delaunay_cover(points: np.ndarray, T: np.ndarray, mollify_factor: float = 1e-5, eps: float = 1e-10):
    """The tufted cover of soup ``T`` after mollification and intrinsic Delaunay flips (the
    triangulation :func:`triangle_soup_laplacian` uses with ``flips=True``), for inspection.

    Returns ``(V, tw, L, flips)``: cover faces ``(2F, 3)``, twin halfedges ``(6F,)`` (halfedge
    ``3 g + c`` runs from corner ``c`` to ``c + 1`` of face ``g``), halfedge lengths ``(6F,)`` and the
    number of flips."""
    P = np.ascontiguousarray(points, dtype=np.float64)
    T = np.ascontiguousarray(T, dtype=np.int64).reshape(-1, 3)
    V, tw, L, mean_edge = tufted_cover_kernel(P, T)
    if mollify_factor > 0 and V.shape[0]:
        a, b, c = L[0::3], L[1::3], L[2::3]
        slack = np.minimum(np.minimum(a + b - c, b + c - a), c + a - b)
        L = L + max(0.0, float(np.max(mollify_factor * mean_edge - slack)))
    flips = _checked_flips(V, tw, L, eps)
    return V, tw, L, flips


def _max_flips(n_halfedges: int) -> int:
    return 50 * n_halfedges + 1000


def _checked_flips(V, tw, L, eps):
    flips = int(flip_to_delaunay_kernel(V, tw, L, float(eps), _max_flips(tw.shape[0])))
    if flips < 0:
        raise GeometryError("intrinsic Delaunay flipping did not terminate within "
                            f"{_max_flips(tw.shape[0])} flips (degenerate edge lengths?)")
    return flips
