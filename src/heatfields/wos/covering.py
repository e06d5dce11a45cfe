"""Covering radius of a point cloud: how far the sampled surface can be from every sample.

Walk on Spheres needs, at each step, a ball that does not cross the boundary. For a point
cloud only the samples are known. If every point of the underlying surface ``S`` lies within
``delta`` of some sample (``delta`` is the *covering radius*), then for any walker position
``x`` with nearest-sample distance ``d_s``::

    dist(x, S) >= d_s - delta          (triangle inequality through the sample nearest to s)

so ``r = d_s - delta`` is a safe step radius, and a walk never jumps through the sampled
surface. Gaps wider than about ``2 delta`` (open boundaries, holes of a partial scan) are
treated as openings: walkers may pass through them, as they should for a genuinely open
surface.

:func:`estimate_covering_radius` estimates ``delta`` from the cloud alone by probing the
surface: for up to ``max_samples`` evenly spread samples it fits the tangent plane of the
``k`` nearest neighbours (PCA) and places ``n_probes`` probe points in the tangent disc that
reaches the k-th neighbour (a golden-angle spiral, so the pattern is deterministic and even);
the distance from each probe to its nearest sample (k-d tree) is the radius of an empty ball
centred on (nearly) the surface. The covering radius is a high quantile (default 0.999) of
the probe distances: the max would be a single irregular spot. Samples on an open boundary
(an angular gap > pi/2 between neighbours in the tangent plane, the boundary test of
Sec. 2.3.1) are skipped, since probes beyond the edge would measure the opening, not the
sampling. Curvature puts probes slightly off the surface (by about ``r^2 / 2R`` for a disc of
radius ``r`` on a surface of curvature radius ``R``), which errs on the large (safe) side.

Measured with dense ground-truth surface samples (ratio to the mean nearest-neighbour spacing
h; 99.9% quantile / max over the surface): Fibonacci sphere 0.70 / 0.79 h; voxel-down-sampled
bunny scan 1.0-1.1 / 1.1-1.4 h; uniformly random (Poisson) sphere samples 3.0 / 4.1 h (random
sampling leaves holes much larger than its spacing; with the default epsilon = 2 h walkers can
then pass through the largest holes, and the solver warns).
"""

from __future__ import annotations

import numpy as np

from .._numba import HAVE_NUMBA, njit
from .._validation import check_int
from ..errors import InputError

__all__ = ["estimate_covering_radius", "covering_probe_distances", "cloud_forest"]


def _spiral(n: int) -> np.ndarray:
    """``(n, 2)`` golden-angle (Vogel) spiral points filling the unit disc evenly."""
    i = np.arange(n) + 0.5
    r = np.sqrt(i / n)
    th = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


def covering_probe_distances(points: np.ndarray, tree, sel: np.ndarray, k: int = 8, n_probes: int = 16,
                             knn: tuple | None = None, forest=None) -> np.ndarray:
    """Nearest-sample distances ``(S', n_probes)`` [m] of probe points in the tangent discs of
    the interior samples ``points[sel]`` (boundary samples dropped); see the module doc.
    ``knn``: precomputed ``(dist, idx)`` of every sample with at least ``k + 1`` columns (the
    cloud's shared table); ``forest``: a :class:`~heatfields.spatial.KDForest` of the points
    for the probe queries (same distances as ``tree``, warm-started probe to probe)."""
    P = np.asarray(points, dtype=np.float64)
    if knn is not None:
        dk, idx = np.asarray(knn[0])[sel, : k + 1], np.asarray(knn[1])[sel, : k + 1]
    else:
        dk, idx = tree.query(P[sel], k=k + 1)
    nb = P[idx[:, 1:]] - P[sel][:, None, :]  # (S, k, 3)
    if HAVE_NUMBA:
        cov = _offset_covariances(nb)
    else:
        cen = nb - nb.mean(axis=1, keepdims=True)
        cov = np.einsum("ski,skj->sij", cen, cen)
    _, vecs = np.linalg.eigh(cov)
    t1 = vecs[:, :, 2]
    t2 = vecs[:, :, 1]
    qx = np.einsum("skj,sj->sk", nb, t1)
    qy = np.einsum("skj,sj->sk", nb, t2)
    ang = np.sort(np.arctan2(qy, qx), axis=1)
    gaps = np.concatenate([np.diff(ang, axis=1), ang[:, :1] + 2 * np.pi - ang[:, -1:]], axis=1)
    interior = gaps.max(axis=1) <= np.pi / 2
    if not np.any(interior):
        return np.zeros((0, n_probes))
    t1, t2 = t1[interior], t2[interior]
    rad = dk[interior, -1]
    base = P[sel][interior]
    sp = _spiral(n_probes)  # (m, 2)
    # rotate the pattern per sample by a deterministic angle so probes do not line up
    rot = (np.arange(base.shape[0]) * 2.399963229728653) % (2 * np.pi)
    c, s = np.cos(rot), np.sin(rot)
    px = c[:, None] * sp[None, :, 0] - s[:, None] * sp[None, :, 1]
    py = s[:, None] * sp[None, :, 0] + c[:, None] * sp[None, :, 1]
    probes = base[:, None, :] + rad[:, None, None] * (px[:, :, None] * t1[:, None, :] + py[:, :, None] * t2[:, None, :])
    flat = probes.reshape(-1, 3)
    if forest is not None and knn is not None and HAVE_NUMBA and np.shape(knn[1])[1] >= k + 2:
        # most probes are answered exactly from their sample's neighbour table; the rest by the forest
        rows = np.asarray(sel)[interior]
        d, done = _table_min_distances(P, np.ascontiguousarray(np.asarray(knn[1])[rows], dtype=np.int64),
                                       np.ascontiguousarray(np.asarray(knn[0])[rows], dtype=np.float64),
                                       np.ascontiguousarray(probes))
        if not done.all():
            d[~done] = forest.min_distance(flat[~done])
    elif forest is not None:
        d = forest.min_distance(flat)
    else:
        d, _ = tree.query(flat, k=1)
    return np.asarray(d).reshape(base.shape[0], n_probes)


@njit
def _offset_covariances(nb):
    """``(S, 3, 3)`` covariances of the offsets ``nb`` ``(S, k, 3)`` about their means: numpy's
    ``einsum("ski,skj->sij", c, c)`` of ``c = nb - nb.mean(axis=1)``, summed in the same order."""
    S, k = nb.shape[0], nb.shape[1]
    cov = np.empty((S, 3, 3))
    c = np.empty((k, 3))
    for s in range(S):
        for a in range(3):
            m = 0.0
            for t in range(k):
                m += nb[s, t, a]
            m /= k
            for t in range(k):
                c[t, a] = nb[s, t, a] - m
        for a in range(3):
            for b in range(a, 3):
                v = 0.0
                for t in range(k):
                    v += c[t, a] * c[t, b]
                cov[s, a, b] = v
                cov[s, b, a] = v
    return cov


@njit
def _table_min_distances(P, nbr, nd, probes):
    """Nearest-sample distances of the probes ``(S, m, 3)`` around samples whose neighbour table
    rows are ``nbr`` / ``nd`` ``(S, W)`` (self first, ascending distances), and ``(S m,)`` the
    probes answered exactly.

    A sample ``q`` outside the table of the probe's sample ``b`` has ``|q - b| >= nd[W-1]``, so
    ``|q - p| >= nd[W-1] - |p - b|``: when the best table distance ``d`` has ``|p - b| + d <
    nd[W-1]`` (with a 1e-9 relative margin), no sample beyond the table is nearer and ``d`` is
    the exact nearest distance -- the same squared sum and square root as the forest's, so the
    same number. The table is scanned by increasing ``|q - b|`` and left once ``|q - b| -
    |p - b|`` exceeds the best distance found. Other probes are flagged for the forest."""
    S, m = probes.shape[0], probes.shape[1]
    W = nbr.shape[1]
    out = np.empty(S * m)
    done = np.zeros(S * m, dtype=np.bool_)
    for s in range(S):
        b = nbr[s, 0]
        far = nd[s, W - 1]
        for t in range(m):
            x0 = probes[s, t, 0]
            x1 = probes[s, t, 1]
            x2 = probes[s, t, 2]
            e0 = P[b, 0] - x0
            e1 = P[b, 1] - x1
            e2 = P[b, 2] - x2
            r = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            best = np.inf
            bd = np.inf
            for c in range(W):
                if nd[s, c] - r > bd * (1.0 + 1e-9):
                    break
                j = nbr[s, c]
                d0 = P[j, 0] - x0
                d1 = P[j, 1] - x1
                d2 = P[j, 2] - x2
                dd = d0 * d0 + d1 * d1 + d2 * d2
                if dd < best:
                    best = dd
                    bd = np.sqrt(best)
            q = s * m + t
            out[q] = bd
            done[q] = (r + bd) * (1.0 + 1e-9) < far
    return out, done


def cloud_forest(cloud, leafsize: int = 32):
    """The :class:`~heatfields.spatial.KDForest` of one cloud's points (``leafsize``), built once
    and cached in ``cloud.operator_cache``: the covering-radius probes and the walker's forest
    of a one-cloud scene are the same tree (read-only; the forest keeps no query state)."""
    from ..spatial import KDForest

    key = ("kdforest", int(leafsize))
    cache = cloud.operator_cache
    if key not in cache:
        cache[key] = KDForest.build([cloud.points], leafsize=int(leafsize))
    return cache[key]


def estimate_covering_radius(cloud, *, quantile: float = 0.999, k: int = 8, n_probes: int = 16,
                             max_samples: int = 4000) -> float:
    """Covering radius ``delta`` [m] of a :class:`~heatfields.geometry.pointcloud.PointCloud`
    (module doc): the ``quantile`` of the nearest-sample distances of ``n_probes`` tangent-disc
    probes around each of up to ``max_samples`` evenly spread interior samples.

    Deterministic (no randomness). Falls back to the largest nearest-neighbour distance when
    every probed sample is on an open boundary.
    """
    if not 0.0 < quantile <= 1.0:
        raise InputError(f"quantile must be in (0, 1], got {quantile}")
    P = cloud.points
    n = P.shape[0]
    k = check_int(k, "k", minimum=3, maximum=n - 1)
    n_probes = check_int(n_probes, "n_probes", minimum=1)
    max_samples = check_int(max_samples, "max_samples", minimum=1)
    sel = np.unique(np.linspace(0, n - 1, min(n, max_samples)).round().astype(np.int64))
    # the cloud's shared neighbour table when it is already there (the fast Laplacian's), and the
    # compiled forest for the probes: the same numbers, 2-3x faster than k-d tree batches
    table = cloud.__dict__.get("_neighbour_table")
    knn = table if (table is not None and table[0].shape[1] >= k + 1) else None
    forest = cloud_forest(cloud, 32) if HAVE_NUMBA else None
    d = covering_probe_distances(P, cloud.tree, sel, k=k, n_probes=n_probes, knn=knn, forest=forest)
    if d.size == 0:
        dd, _ = cloud.tree.query(P, k=2)
        return float(np.max(dd[:, 1]))
    return float(np.quantile(d, quantile))
