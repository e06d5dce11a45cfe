"""Sensing imperfections for robustness studies (Sec. 6.3.4) and voxel downsampling.

* geometric noise: :func:`gaussian_noise` (isotropic position noise, sigma absolute [m] or
  relative to the spacing ``h``);
* topological noise: :func:`random_holes` (remove every point within ``radius`` of random
  centres), :func:`remove_half` (keep one side of a random or given plane), and
  :func:`topological_noise` (the thesis setting: half removed plus ten 5 mm holes);
* keypoint noise: :func:`perturb_keypoints` (Gaussian noise, then back onto the nearest point);
* :func:`voxel_downsample` (one point per occupied voxel: the centroid of its points).

Every function takes an explicit ``rng`` where it is random, returns a new cloud of the same
kind (a :class:`~heatfields.geometry.shapes.ShapeCloud` keeps its target and landmarks), and
has a ``*_mask`` twin returning the boolean keep-mask where that is useful.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_points, as_rng, check_int, check_nonnegative, check_positive
from ..errors import GeometryError, InputError
from .pointcloud import PointCloud

__all__ = [
    "gaussian_noise",
    "holes_mask",
    "random_holes",
    "half_mask",
    "remove_half",
    "topological_noise",
    "perturb_keypoints",
    "voxel_downsample",
]


def _points_of(geom) -> np.ndarray:
    if isinstance(geom, PointCloud):
        return np.asarray(geom.points)
    return as_points(geom, "points")


def _subset(cloud: PointCloud, keep: np.ndarray, what: str) -> PointCloud:
    from .shapes.cloud import _known_normals, _rebuild_like

    idx = np.flatnonzero(keep)
    if idx.size <= cloud.k:
        raise GeometryError(
            f"{what} leaves {idx.size} of {cloud.n_points} points, not enough for a cloud with k={cloud.k}; "
            "use fewer / smaller holes or a denser cloud"
        )
    nrm = _known_normals(cloud)
    return _rebuild_like(
        cloud,
        np.asarray(cloud.points)[idx],
        normals=None if nrm is None else nrm[idx],
        colors=None if cloud.colors is None else cloud.colors[idx],
        index=idx,
    )


def _require_cloud(cloud, fn: str) -> PointCloud:
    if not isinstance(cloud, PointCloud):
        raise InputError(f"{fn} takes a PointCloud, got {type(cloud).__name__}; wrap points with heatfields.PointCloud")
    return cloud


def gaussian_noise(cloud, sigma: float, rng=None, *, relative: bool = False, keep_normals: bool = False):
    """Add isotropic Gaussian noise ``N(0, sigma^2 I)`` to every position.

    Args:
        cloud: a ``PointCloud``.
        sigma: standard deviation per coordinate [m], or in units of the spacing ``h`` when
            ``relative=True`` (thesis: 3 mm absolute on the banana).
        rng: ``numpy.random.Generator`` or seed.
        keep_normals: keep the clean normals (e.g. as ground truth); by default the noisy cloud
            re-estimates them.
    """
    from .shapes.cloud import _known_normals, _rebuild_like

    cloud = _require_cloud(cloud, "gaussian_noise")
    s = check_nonnegative(sigma, "sigma")
    if relative:
        s *= cloud.h
    g = as_rng(rng)
    P = np.asarray(cloud.points) + g.normal(scale=s, size=(cloud.n_points, 3))
    return _rebuild_like(cloud, P, normals=_known_normals(cloud) if keep_normals else None, colors=cloud.colors)


def holes_mask(geom, n_holes: int, radius: float, rng=None, *, centers=None) -> np.ndarray:
    """Keep-mask ``(N,)``: False for points within ``radius`` [m] of a hole centre.

    Centres are ``n_holes`` distinct points of the cloud drawn uniformly by ``rng``, or the
    given ``centers`` ``(K, 3)`` [m] (then ``n_holes`` is ignored)."""
    P = _points_of(geom)
    r = check_positive(radius, "radius")
    if centers is None:
        k = check_int(n_holes, "n_holes", minimum=0, maximum=P.shape[0])
        C = P[as_rng(rng).choice(P.shape[0], size=k, replace=False)]
    else:
        C = as_points(centers, "centers")
    keep = np.ones(P.shape[0], dtype=bool)
    if C.shape[0] == 0:
        return keep
    from ..spatial import KDTree

    for lst in KDTree(P).query_ball(C, r):
        keep[np.asarray(lst, dtype=np.int64)] = False
    return keep


def random_holes(cloud, n_holes: int, radius: float, rng=None, *, centers=None):
    """The cloud without the points within ``radius`` of random centres (see :func:`holes_mask`)."""
    cloud = _require_cloud(cloud, "random_holes")
    return _subset(cloud, holes_mask(cloud, n_holes, radius, rng, centers=centers), "random_holes")


def half_mask(geom, rng=None, *, normal=None, point=None) -> np.ndarray:
    """Keep-mask ``(N,)`` of the points on the positive side of a plane, ``(p - point) . normal >= 0``.

    Args:
        normal: ``(3,)`` plane normal (default: a uniformly random direction from ``rng``).
        point: ``(3,)`` a point on the plane [m] (default: the centroid, so about half is kept).
    """
    P = _points_of(geom)
    if normal is None:
        v = as_rng(rng).normal(size=3)
    else:
        v = as_finite_array(normal, "normal", shape=(3,))
    ln = np.linalg.norm(v)
    if ln == 0:
        raise InputError("the plane normal must be non-zero")
    v = v / ln
    o = P.mean(axis=0) if point is None else as_finite_array(point, "point", shape=(3,))
    return (P - o) @ v >= 0


def remove_half(cloud, rng=None, *, normal=None, point=None):
    """The part of the cloud on one side of a random (or given) plane through the centroid,
    simulating a single limited viewpoint (Sec. 6.3.4). See :func:`half_mask`."""
    cloud = _require_cloud(cloud, "remove_half")
    return _subset(cloud, half_mask(cloud, rng, normal=normal, point=point), "remove_half")


def topological_noise(cloud, rng=None, *, n_holes: int = 10, radius: float = 0.005, half: bool = True):
    """Topological noise of Sec. 6.3.4: remove half the cloud (random plane through the
    centroid), then ``n_holes`` holes of ``radius`` [m] centred on remaining points."""
    cloud = _require_cloud(cloud, "topological_noise")
    g = as_rng(rng)
    keep = half_mask(cloud, g) if half else np.ones(cloud.n_points, dtype=bool)
    idx = np.flatnonzero(keep)
    k = check_int(n_holes, "n_holes", minimum=0, maximum=max(idx.size, 0))
    P = np.asarray(cloud.points)
    C = P[g.choice(idx, size=k, replace=False)] if k else np.zeros((0, 3))
    keep &= holes_mask(P, 0, radius, centers=C) if k else keep
    return _subset(cloud, keep, "topological_noise")


def perturb_keypoints(cloud, keypoints, sigma: float, rng=None) -> np.ndarray:
    """Keypoint noise (Sec. 6.3.4): add ``N(0, sigma^2 I)`` to keypoint positions and project them
    back onto the nearest cloud points. ``keypoints``: ``(K, 3)`` positions [m] or ``(K,)``
    point indices. Returns ``(K,)`` indices of the perturbed keypoints."""
    cloud = _require_cloud(cloud, "perturb_keypoints")
    kp = np.asarray(keypoints)
    if kp.ndim == 1 and kp.dtype.kind in "iu":
        X = np.asarray(cloud.points)[cloud.check_indices(kp, "keypoints")]
    else:
        X = as_points(kp, "keypoints")
    s = check_nonnegative(sigma, "sigma")
    X = X + as_rng(rng).normal(scale=s, size=X.shape)
    return cloud.nearest(X)[1]


def voxel_downsample(cloud, voxel: float, *, origin=None):
    """One point per occupied voxel of edge ``voxel`` [m]: the centroid of the points in it.

    Colours (and a ShapeCloud's target) are averaged over the voxel; known normals are averaged
    and renormalised (a voxel whose normals cancel takes the normal of its point nearest the
    centroid). Voxel ``(i, j, k)`` covers ``origin + voxel * [i, i+1) x [j, j+1) x [k, k+1)``,
    ``origin`` defaulting to the cloud's minimum corner.
    """
    from .shapes.cloud import ShapeCloud, _known_normals, _rebuild_like

    cloud = _require_cloud(cloud, "voxel_downsample")
    h = check_positive(voxel, "voxel")
    P = np.asarray(cloud.points)
    o = P.min(axis=0) if origin is None else as_finite_array(origin, "origin", shape=(3,))
    key = np.floor((P - o) / h).astype(np.int64)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    m = cnt.size
    if m <= cloud.k:
        raise GeometryError(
            f"voxel={h:g} m leaves {m} occupied voxels, not enough for a cloud with k={cloud.k}; use a smaller voxel"
        )

    def mean(a):
        out = np.zeros((m,) + a.shape[1:])
        np.add.at(out, inv, a)
        return out / cnt.reshape((-1,) + (1,) * (a.ndim - 1))

    C = mean(P)
    cols = None if cloud.colors is None else mean(np.asarray(cloud.colors))
    nrm = _known_normals(cloud)
    N = None
    if nrm is not None:
        N = mean(nrm)
        ln = np.linalg.norm(N, axis=1)
        bad = ln < 1e-6
        if np.any(bad):
            d = np.sum((P - C[inv]) ** 2, axis=1)
            order = np.lexsort((d, inv))
            first = order[np.r_[True, inv[order][1:] != inv[order][:-1]]]
            N[bad] = nrm[first][bad]
            ln = np.linalg.norm(N, axis=1)
        N = N / ln[:, None]
    tgt = None
    if isinstance(cloud, ShapeCloud) and cloud.target is not None:
        tgt = mean(np.asarray(cloud.target))
    return _rebuild_like(cloud, C, normals=N, colors=cols, target=tgt, index=None)
