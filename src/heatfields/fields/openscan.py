"""Signed distance and progress that stay meaningful past the open boundary of a partial scan
(issue 9, Ch. 6 contact on real scans).

A single-view scan is an open surface: beyond its rim there is no surface, and the signed
distance of :meth:`~heatfields.fields.FieldScene.signed_distance` used to take its sign from
the nearest sample's normal there. Past the rim the query offset ``v = x - p`` is nearly
tangent at the rim sample ``p``, so ``s = v . n`` is close to zero and its sign flips with
every small move (measured on ``bun270_X.ply``: a sign change every few steps), while the
geodesic progress of the nearest sample freezes (the nearest sample stays the same rim
point). This module gives

* **surface anchors** ``a_i`` (:func:`surface_anchors`): each sample moved along its normal
  onto the quadric fitted to its neighbours; the offsets ``v`` below are taken from them,
  which averages the range noise and removes the nearest-sample selection bias;
* the **outward rim direction** ``b_i`` of each boundary sample: the unit tangent vector
  pointing away from its neighbours, ``b_i = -P_t(mean_j (p_j - p_i)) / |.|`` with ``P_t`` the
  projection on the tangent plane; samples with a boundary sample among their ``k`` nearest
  take that one's direction (the boundary mask of a noisy scan has gaps along the rim); zero
  for the other samples;
* the **open signed distance**: with ``s = v . n`` and lateral offset ``l = |v - s n|``,
  ``d = sign(s) sqrt(s^2 + max(l - h, 0)^2)`` as before, except past the rim -- the nearest
  sample is a rim sample, ``v . b > h / 2`` (the sampled surface reaches about half a
  spacing beyond its last samples) and ``v . b > |s|`` (the query is more beside the rim than
  above or below it) -- where it is the *unsigned* distance ``sqrt(s^2 + max(l - h, 0)^2)``:
  the query is beside the scanned surface, not behind it, and the value grows with the
  distance from the rim whichever side of the tangent plane it is on. Below the rim (``s <
  -v . b``) the sign of ``s`` is kept: a tool dipping under the edge is pushed back up. The
  sign changes only on the cone ``v . b = -s`` below the rim, where ``|d|`` is the distance
  to the rim, so it is small where a contact controller works;
* the **extrapolated progress** ``p(x) = clip(p_i + g_i . P_t v, 0, 1)`` with ``g_i`` the
  tangent gradient of the progress at the nearest sample, so the progress keeps changing when
  the tool moves on past the rim (it used to freeze at the rim sample's value) and is smooth
  over the surface (piecewise constant before).
"""

from __future__ import annotations

import numpy as np

from .._numba import HAVE_NUMBA, njit, prange
from .._smallmat import cholesky_solve_inplace, jacobi_eigen_inplace
from ..operators import surface_gradient_operator

__all__ = ["rim_directions", "surface_anchors", "open_signed_distance", "extrapolated_progress", "progress_gradient"]


def surface_anchors(cloud) -> np.ndarray:
    """``(N, 3)`` each sample moved along its normal onto the quadric fitted to its ``k``
    nearest neighbours: in the sample's tangent frame ``(t1, t2, n)``, least squares
    ``z ~ f + d x + e y + a x^2 + b x y + c y^2`` over the neighbours' offsets, and
    ``a_i = p_i + f n_i``.

    The signed distance measured from ``a_i`` instead of ``p_i`` averages the range noise of
    the neighbourhood and removes a bias of the nearest-sample distance on noisy scans: of the
    samples around the foot of a query, the nearest is preferably one that the noise moved
    towards the query (measured on virtual scans with 0.8 mm noise: a tool hovering at 1 cm
    sat 1.4-1.6 mm too high). The quadric (not a plane) keeps the anchors on curved, coarsely
    sampled surfaces: a plane through the neighbourhood centroid sinks ``~ kappa r_k^2 / 4``
    inside (1.4 mm at the tip of a 1500-point banana). Neighbourhoods too degenerate for a
    quadric (rank < 6) keep ``a_i = p_i``."""
    P, Nrm = cloud.points, cloud.normals
    F = cloud.frames
    idx = cloud.knn[1]
    if HAVE_NUMBA:  # the compiled twin of the numpy fit below (tested equal)
        out = np.array(P, dtype=np.float64, copy=True)
        _anchors_nb(np.ascontiguousarray(P, dtype=np.float64), np.ascontiguousarray(Nrm, dtype=np.float64),
                    np.ascontiguousarray(F, dtype=np.float64), np.ascontiguousarray(idx, dtype=np.int64), out)
        return out
    return _anchors_numpy(P, Nrm, F, idx)


def _anchors_numpy(P, Nrm, F, idx) -> np.ndarray:
    """The numpy quadric fit of :func:`surface_anchors` (reference of :func:`_anchors_nb`)."""
    d = P[idx] - P[:, None, :]  # (N, k, 3)
    x = np.einsum("nkj,nj->nk", d, F[:, :, 0])
    y = np.einsum("nkj,nj->nk", d, F[:, :, 1])
    z = np.einsum("nkj,nj->nk", d, Nrm)
    A = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=2)  # (N, k, 6)
    scale = np.maximum(np.sqrt(np.mean(x * x + y * y, axis=1)), 1e-300)  # condition the columns
    S = np.stack([np.ones_like(scale), scale, scale, scale**2, scale**2, scale**2], axis=1)
    A = A / S[:, None, :]
    G = np.einsum("nki,nkj->nij", A, A)
    r = np.einsum("nki,nk->ni", A, z)
    out = np.array(P, dtype=np.float64, copy=True)
    ok = np.linalg.cond(G) < 1e10
    if np.any(ok):
        coef = np.linalg.solve(G[ok], r[ok][..., None])[..., 0]
        out[ok] += coef[:, 0, None] * Nrm[ok]
    return out


@njit(inline="always")
def _sym_eig_range(G, A):
    """``(min |lambda|, max |lambda|)`` of the symmetric ``G`` by cyclic Jacobi rotations on the
    scratch copy ``A`` (same size)."""
    n = G.shape[0]
    for i in range(n):
        for j in range(n):
            A[i, j] = G[i, j]
    jacobi_eigen_inplace(A, A, False, 60, 1e-28)
    lo = np.inf
    hi = 0.0
    for i in range(n):
        v = abs(A[i, i])
        lo = min(lo, v)
        hi = max(hi, v)
    return lo, hi


_COND_MAX = 1e10  # the anchors' quadric fit is kept when cond_2(G) < _COND_MAX


@njit(inline="always")
def _cond_decision(G, A):
    """Decide ``cond_2(G) < _COND_MAX`` for the symmetric positive semi-definite ``G`` without
    its eigenvalues when bounds suffice: +1 (certainly below), -1 (certainly above), 0 (too
    close to tell, or ``G`` not numerically positive definite: ask the eigenvalues).

    With the Cholesky factor ``G = L L^T`` (on the scratch ``A``) and ``X = L^-1``:
    ``||G||_2 <= ||G||_F <= sqrt(n) ||G||_2`` and ``||G^-1||_2 = ||X||_2^2``, ``||X||_2^2 <=
    ||X||_F^2 <= n ||X||_2^2``, so ``cond_2(G) <= u = ||G||_F ||X||_F^2 <= n^1.5 cond_2(G)``.
    A 0.1% margin on either side covers the rounding of the bounds and of the eigenvalues the
    decision would otherwise come from (relative error ~ 1e-16 cond_2 = 1e-6 at the threshold)."""
    n = G.shape[0]
    fro = 0.0
    for i in range(n):
        for j in range(n):
            fro += G[i, j] * G[i, j]
    fro = np.sqrt(fro)
    for j in range(n):
        s = G[j, j]
        for q in range(j):
            s -= A[j, q] * A[j, q]
        if not s > 0.0:
            return 0
        d = np.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, n):
            t = G[i, j]
            for q in range(j):
                t -= A[i, q] * A[j, q]
            A[i, j] = t / d
    # X = L^-1 (lower triangular) into the upper triangle of A: X[i, j] (i > j) at A[j, i], X[j, j] = 1 / L[j, j]
    xf = 0.0
    for j in range(n):
        xjj = 1.0 / A[j, j]
        xf += xjj * xjj
        for i in range(j + 1, n):
            t = A[i, j] * xjj
            for q in range(j + 1, i):
                t += A[i, q] * A[j, q]  # L[i, q] X[q, j], X[q, j] stored at A[j, q]
            x = -t / A[i, i]
            A[j, i] = x
            xf += x * x
    u = fro * xf
    if u < _COND_MAX * (1.0 - 1e-3):
        return 1
    if u > _COND_MAX * (1.0 + 1e-3) * n * np.sqrt(n):
        return -1
    return 0


@njit(inline="always")
def _cholesky_first(G, r):
    """First component of the solution of ``G c = r`` (``G`` symmetric positive definite; both
    overwritten) by Cholesky."""
    cholesky_solve_inplace(G, r)
    return r[0]


@njit(parallel=True)
def _anchors_nb(P, Nrm, F, idx, out):
    """Compiled twin of :func:`_anchors_numpy`: the same scaled 6 x 6 normal equations per
    sample, the same condition test (2-norm, < 1e10, from Jacobi eigenvalues) and a Cholesky solve
    (LAPACK calls per sample cost more than the fit itself)."""
    N, k = idx.shape
    for i in prange(N):
        x = np.empty(k)
        y = np.empty(k)
        z = np.empty(k)
        ss = 0.0
        for t in range(k):
            j = idx[i, t]
            d0, d1, d2 = P[j, 0] - P[i, 0], P[j, 1] - P[i, 1], P[j, 2] - P[i, 2]
            x[t] = d0 * F[i, 0, 0] + d1 * F[i, 1, 0] + d2 * F[i, 2, 0]
            y[t] = d0 * F[i, 0, 1] + d1 * F[i, 1, 1] + d2 * F[i, 2, 1]
            z[t] = d0 * Nrm[i, 0] + d1 * Nrm[i, 1] + d2 * Nrm[i, 2]
            ss += x[t] * x[t] + y[t] * y[t]
        sc = max(np.sqrt(ss / k), 1e-300)
        G = np.zeros((6, 6))
        r = np.zeros((6, 1))
        row = np.empty(6)
        A = np.empty((6, 6))
        for t in range(k):
            xs = x[t] / sc
            ys = y[t] / sc
            row[0], row[1], row[2], row[3], row[4], row[5] = 1.0, xs, ys, xs * xs, xs * ys, ys * ys
            for a in range(6):
                r[a, 0] += row[a] * z[t]
                for b in range(6):
                    G[a, b] += row[a] * row[b]
        dec = _cond_decision(G, A)  # cond_2(G) < 1e10 from Cholesky bounds, else from eigenvalues
        if dec == 0:
            lo, hi = _sym_eig_range(G, A)  # 2-norm condition number of the symmetric G
            dec = 1 if (lo > 0.0 and hi < _COND_MAX * lo) else -1
        if dec > 0:
            f = _cholesky_first(G, r[:, 0])
            out[i, 0] += f * Nrm[i, 0]
            out[i, 1] += f * Nrm[i, 1]
            out[i, 2] += f * Nrm[i, 2]


def rim_directions(cloud) -> np.ndarray:
    """``(N, 3)`` outward unit tangent at the boundary samples of ``cloud`` (``cloud.boundary``)
    and their neighbours, zero rows elsewhere (module docstring)."""
    P, Nrm = cloud.points, cloud.normals
    bi = np.flatnonzero(cloud.boundary)
    if bi.size == 0:
        return np.zeros_like(P)
    if HAVE_NUMBA:  # the compiled twin of the numpy steps below (equal up to rounding, tested)
        return _rim_nb(np.ascontiguousarray(P, dtype=np.float64), np.ascontiguousarray(Nrm, dtype=np.float64),
                       np.ascontiguousarray(cloud.knn[1], dtype=np.int64), np.ascontiguousarray(cloud.boundary))
    return _rim_numpy(P, Nrm, cloud.knn[1], np.asarray(cloud.boundary))


def _rim_numpy(P, Nrm, knn_idx, boundary) -> np.ndarray:
    """The numpy steps of :func:`rim_directions` (reference of :func:`_rim_nb`)."""
    out = np.zeros_like(P)
    bi = np.flatnonzero(boundary)
    idx = knn_idx[bi, 1:]
    d = P[idx] - P[bi, None, :]
    m = d.mean(axis=1)
    n = Nrm[bi]
    m = m - np.einsum("ij,ij->i", m, n)[:, None] * n
    ln = np.linalg.norm(m, axis=1)
    ok = ln > 1e-12
    out[bi[ok]] = -m[ok] / ln[ok, None]
    # the boundary mask of a noisy scan has gaps along the rim: samples next to a boundary
    # sample take its direction, so a rim sample missed by the mask still counts
    idx = knn_idx
    isb = boundary[idx]
    near = ~boundary & isb.any(axis=1)
    first = np.argmax(isb[near], axis=1)
    out[near] = out[idx[near, first]]
    return out


@njit
def _rim_nb(P, Nrm, idx, boundary):
    """Compiled :func:`_rim_numpy`: the mean offset to the neighbours (self excluded), its
    tangent part and direction at boundary samples; then interior samples with a boundary
    sample among their neighbours copy the first one's direction."""
    N, k = idx.shape
    out = np.zeros((N, 3))
    for i in range(N):
        if not boundary[i]:
            continue
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        for t in range(1, k):
            j = idx[i, t]
            m0 += P[j, 0] - P[i, 0]
            m1 += P[j, 1] - P[i, 1]
            m2 += P[j, 2] - P[i, 2]
        m0 /= k - 1
        m1 /= k - 1
        m2 /= k - 1
        dn = m0 * Nrm[i, 0] + m1 * Nrm[i, 1] + m2 * Nrm[i, 2]
        m0 = m0 - dn * Nrm[i, 0]
        m1 = m1 - dn * Nrm[i, 1]
        m2 = m2 - dn * Nrm[i, 2]
        ln = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        if ln > 1e-12:
            out[i, 0] = -m0 / ln
            out[i, 1] = -m1 / ln
            out[i, 2] = -m2 / ln
    for i in range(N):
        if boundary[i]:
            continue
        for t in range(k):
            j = idx[i, t]
            if boundary[j]:
                out[i, 0] = out[j, 0]
                out[i, 1] = out[j, 1]
                out[i, 2] = out[j, 2]
                break
    return out


def open_signed_distance(v: np.ndarray, normals: np.ndarray, rim: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ``(Q,)`` [m] of queries with offsets ``v`` ``(Q, 3)`` from their nearest
    samples (normals ``(Q, 3)``, outward rim directions ``rim`` ``(Q, 3)``, zero for interior
    samples; spacing ``h`` [m]) and the ``(Q,)`` mask of queries past the rim (module docstring)."""
    s = np.einsum("ij,ij->i", v, normals)
    lat = np.sqrt(np.maximum(np.einsum("ij,ij->i", v, v) - s * s, 0.0))
    mag = np.sqrt(s * s + np.maximum(lat - h, 0.0) ** 2)
    out = np.einsum("ij,ij->i", v, rim)
    past = (out > 0.5 * h) & (out > np.abs(s))
    return np.where(past, mag, np.sign(s) * mag), past


def progress_gradient(field) -> np.ndarray:
    """``(N, 3)`` tangent gradient of ``field.progress`` [1/m] at the samples (least-squares
    surface gradient of :mod:`heatfields.operators.gradient`)."""
    return surface_gradient_operator(field.cloud).apply(np.asarray(field.progress, dtype=np.float64))


def extrapolated_progress(progress: np.ndarray, grad: np.ndarray, v: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``clip(p_i + g_i . (v - (v . n_i) n_i), 0, 1)`` for ``(Q,)`` sample progress, ``(Q, 3)``
    gradients, offsets and normals (module docstring)."""
    vt = v - np.einsum("ij,ij->i", v, normals)[:, None] * normals
    return np.clip(progress + np.einsum("ij,ij->i", grad, vt), 0.0, 1.0)
