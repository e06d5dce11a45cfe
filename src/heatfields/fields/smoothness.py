"""Smoothness of frame fields: the Table B.1 metric on a grid slice, neighbour angles on a
surface, and detection of spurious sources / sinks (App. B.2.3, Fig. B.6).

All angles are reported in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._validation import as_finite_array, as_points, check_int, check_positive
from ..errors import InputError

__all__ = [
    "SmoothnessStats",
    "grid_slice",
    "grid_smoothness",
    "neighbour_angles",
    "surface_smoothness",
    "SingularityReport",
    "find_singularities",
    "poincare_index",
    "grid_deviation_map",
]


@dataclass(frozen=True)
class SmoothnessStats:
    """Mean, standard deviation and maximum angle [deg] between neighbouring x-axes over
    ``n_pairs`` neighbour pairs (Table B.1)."""

    mean: float
    std: float
    max: float
    n_pairs: int

    def as_dict(self) -> dict:
        return {"mean_deg": self.mean, "std_deg": self.std, "max_deg": self.max, "n_pairs": self.n_pairs}



def _grid_axes(frames, mask, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``axis`` column ``(H, W, 3)`` of grid ``frames`` ``(H, W, 3, 3)`` and the mask
    ``(H, W)`` (all True when None)."""
    F = as_finite_array(frames, "frames")
    if F.ndim != 4 or F.shape[2:] != (3, 3):
        raise InputError(f"frames must have shape (H, W, 3, 3), got {F.shape}")
    X = F[:, :, :, axis]
    m = np.ones(X.shape[:2], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    return X, m

def _stats(a: np.ndarray) -> SmoothnessStats:
    a = np.asarray(a, dtype=np.float64)
    if a.size == 0:
        raise InputError("no neighbour pairs to measure: the grid mask leaves no two adjacent valid points")
    return SmoothnessStats(float(a.mean()), float(a.std()), float(a.max()), int(a.size))


def grid_slice(center, u_axis, v_axis, extent: float | tuple[float, float], n: int | tuple[int, int]) -> np.ndarray:
    """Query points ``(H, W, 3)`` [m] on a planar grid through ``center`` spanned by the unit
    vectors ``u_axis`` (columns, W) and ``v_axis`` (rows, H), ``extent`` [m] the half-widths."""
    c = as_finite_array(center, "center", shape=(3,))
    u = as_finite_array(u_axis, "u_axis", shape=(3,))
    v = as_finite_array(v_axis, "v_axis", shape=(3,))
    u = u / np.linalg.norm(u)
    v = v - (v @ u) * u
    if np.linalg.norm(v) < 1e-12:
        raise InputError("u_axis and v_axis must not be parallel")
    v = v / np.linalg.norm(v)
    ex, ey = (extent, extent) if np.isscalar(extent) else tuple(extent)  # type: ignore[arg-type]
    nx, ny = (n, n) if np.isscalar(n) else tuple(n)  # type: ignore[arg-type]
    nx = check_int(nx, "n", minimum=2)
    ny = check_int(ny, "n", minimum=2)
    ex, ey = check_positive(ex, "extent"), check_positive(ey, "extent")
    a = np.linspace(-ex, ex, nx)
    b = np.linspace(-ey, ey, ny)
    B, A = np.meshgrid(b, a, indexing="ij")
    return c + A[..., None] * u + B[..., None] * v


def grid_smoothness(frames, mask=None, *, plane: tuple | None = None, axis: int = 0) -> SmoothnessStats:
    """Table B.1 metric: angle between the local x-axes (column ``axis``) of 4-neighbouring
    grid points of a ``(H, W, 3, 3)`` frame grid.

    With ``plane = (e1, e2)`` (two orthonormal world vectors spanning the slice, e.g. the
    x and z axes for an xz slice), each x-axis is projected to the plane and the angle is the
    wrapped difference of the in-plane angles ``atan2(x . e2, x . e1)`` with respect to the
    common reference ``e1``, as in the thesis; without it, the 3-D angle
    ``arccos(x_i . x_j)`` is used. ``mask`` ``(H, W)`` bool excludes points (e.g. inside
    the object); pairs with a masked end are skipped.
    """
    X, m = _grid_axes(frames, mask, axis)
    H, W = X.shape[:2]
    if m.shape != (H, W):
        raise InputError(f"mask must have shape {(H, W)}, got {m.shape}")
    if plane is not None:
        e1 = as_finite_array(plane[0], "plane[0]", shape=(3,))
        e2 = as_finite_array(plane[1], "plane[1]", shape=(3,))
        th = np.arctan2(X @ e2, X @ e1)

        def diff(a, b):
            d = np.abs(a - b)
            return np.minimum(d, 2 * np.pi - d)
    else:
        th = X

        def diff(a, b):
            return np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))

    out = []
    for sl_a, sl_b in (((slice(None), slice(0, -1)), (slice(None), slice(1, None))),
                       ((slice(0, -1), slice(None)), (slice(1, None), slice(None)))):
        ok = m[sl_a] & m[sl_b]
        out.append(diff(th[sl_a], th[sl_b])[ok])
    return _stats(np.degrees(np.concatenate(out)))


def neighbour_angles(points, directions, normals=None, *, k: int = 8) -> np.ndarray:
    """``(N,)`` mean angle [deg] between each point's direction and its ``k`` nearest
    neighbours' directions. With ``normals``, neighbour directions are first projected to the
    point's tangent plane (comparing tangent vectors at nearby points)."""
    from ..spatial import KDTree

    P = as_points(points)
    D = as_finite_array(directions, "directions", shape=(P.shape[0], 3))
    k = check_int(k, "k", minimum=1, maximum=P.shape[0] - 1)
    _, idx = KDTree(P).query(P, k=k + 1)
    nb = D[idx[:, 1:]]  # (N, k, 3)
    if normals is not None:
        n = as_finite_array(normals, "normals", shape=(P.shape[0], 3))
        nb = nb - np.einsum("nkj,nj->nk", nb, n)[:, :, None] * n[:, None, :]
    nb = nb / np.maximum(np.linalg.norm(nb, axis=2, keepdims=True), 1e-300)
    d0 = D / np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
    c = np.clip(np.einsum("nkj,nj->nk", nb, d0), -1.0, 1.0)
    return np.degrees(np.arccos(c)).mean(axis=1)


def surface_smoothness(points, directions, normals=None, *, k: int = 8) -> SmoothnessStats:
    """Statistics of :func:`neighbour_angles` over all points."""
    return _stats(neighbour_angles(points, directions, normals, k=k))


@dataclass(frozen=True)
class SingularityReport:
    """Singularities of a tangent direction field (App. B.2.3, Fig. B.6).

    Attributes:
        index: ``(N,)`` int, the Poincare index of the field around each point's ring of
            neighbours (+1 source / sink, -1 saddle, 0 regular; 0 on open-boundary points,
            whose ring is not closed).
        deviation: ``(N,)`` mean neighbour angle [deg] (the thesis' marker, for plots).
        clusters: list of index arrays, connected groups of points with non-zero index (one
            per singularity).
        at_keypoints: bool per cluster, True when the cluster lies within the exclusion radius
            of a keypoint (the expected sources and sinks).
    """

    index: np.ndarray
    deviation: np.ndarray
    clusters: list
    at_keypoints: np.ndarray

    @property
    def flagged(self) -> np.ndarray:
        return self.index != 0

    @property
    def n_spurious(self) -> int:
        """Number of singular clusters away from every keypoint (spurious sources / sinks)."""
        return int(np.sum(~self.at_keypoints))

    @property
    def n_total(self) -> int:
        return len(self.clusters)


def poincare_index(points, directions, normals, *, k: int = 10) -> np.ndarray:
    """``(N,)`` Poincare index of a tangent direction field around each point.

    The ``k`` nearest neighbours of point ``i`` are ordered by their angle in ``i``'s tangent
    plane, forming a ring around it; the index is the winding number of the neighbours'
    directions (projected to that plane) along the ring: the sum of the wrapped angle
    increments over ``2 pi``. It is 0 wherever the field is continuous inside the ring, +1 at
    a source or sink, -1 at a saddle. Points whose ring has an angular gap above ``pi/2``
    (open boundary) get 0.
    """
    from ..geometry.pointcloud import tangent_frames_from_normals
    from ..spatial import KDTree

    P = as_points(points)
    D = as_finite_array(directions, "directions", shape=(P.shape[0], 3))
    Nrm = as_finite_array(normals, "normals", shape=(P.shape[0], 3))
    k = check_int(k, "k", minimum=3, maximum=P.shape[0] - 1)
    _, idx = KDTree(P).query(P, k=k + 1)
    nb = idx[:, 1:]
    F = tangent_frames_from_normals(Nrm)
    t1, t2 = F[:, :, 0], F[:, :, 1]
    off = P[nb] - P[:, None, :]
    phi = np.arctan2(np.einsum("nkj,nj->nk", off, t2), np.einsum("nkj,nj->nk", off, t1))
    order = np.argsort(phi, axis=1)
    ring = np.take_along_axis(nb, order, axis=1)
    V = D[ring]
    psi = np.arctan2(np.einsum("nkj,nj->nk", V, t2), np.einsum("nkj,nj->nk", V, t1))
    dpsi = np.diff(np.concatenate([psi, psi[:, :1]], axis=1), axis=1)
    dpsi = (dpsi + np.pi) % (2 * np.pi) - np.pi
    winding = dpsi.sum(axis=1) / (2 * np.pi)
    ph = np.take_along_axis(phi, order, axis=1)
    gaps = np.diff(np.concatenate([ph, ph[:, :1] + 2 * np.pi], axis=1), axis=1)
    closed = gaps.max(axis=1) < np.pi / 2
    return np.where(closed, np.rint(winding), 0).astype(np.int64)


def find_singularities(
    points,
    directions,
    normals,
    *,
    keypoints=None,
    k: int = 10,
    exclude_radius: float | None = None,
) -> SingularityReport:
    """Locate sources, sinks and saddles of a tangent direction field (Fig. B.6).

    Points with a non-zero :func:`poincare_index` are grouped by the k-NN graph; each group
    is one singularity. Groups with a point within ``exclude_radius`` [m] (default 8 mean
    nearest-neighbour spacings) of a keypoint position ``(K, 3)`` are the expected ones
    (every source or sink of the diffused field is a keypoint); the others are spurious.
    (The thesis marks singularities by the neighbour-angle deviation, which also fires on
    strongly curved regions; the index is a topological test.)
    """
    from ..spatial import KDTree

    P = as_points(points)
    ind = poincare_index(P, directions, normals, k=k)
    dev = neighbour_angles(P, directions, normals, k=min(8, P.shape[0] - 1))
    dist, idx = KDTree(P).query(P, k=9)
    h = float(dist[:, 1].mean())
    r = 8.0 * h if exclude_radius is None else check_positive(exclude_radius, "exclude_radius")
    clusters = []
    near_kp = []
    fi = np.flatnonzero(ind != 0)
    if fi.size:
        pos = -np.ones(P.shape[0], dtype=np.int64)
        pos[fi] = np.arange(fi.size)
        sub = idx[fi]
        rows = np.repeat(np.arange(fi.size), sub.shape[1])
        cols = pos[sub.ravel()]
        ok = cols >= 0
        G = sp.coo_matrix((np.ones(int(ok.sum())), (rows[ok], cols[ok])), shape=(fi.size, fi.size))
        nc, lab = sp.csgraph.connected_components(G, directed=False)
        kp = None if keypoints is None else as_points(keypoints, "keypoints")
        for c in range(nc):
            members = fi[lab == c]
            clusters.append(members)
            if kp is None:
                near_kp.append(False)
            else:
                d = np.linalg.norm(P[members][:, None, :] - kp[None, :, :], axis=2)
                near_kp.append(bool(d.min() <= r))
    return SingularityReport(ind, dev, clusters, np.asarray(near_kp, dtype=bool))


def grid_deviation_map(frames, mask=None, *, plane: tuple | None = None, axis: int = 0) -> np.ndarray:
    """``(H, W)`` mean angle [deg] between each grid point's x-axis and its valid
    4-neighbours' (NaN where masked or isolated): the heat maps of Fig. B.5 ii."""
    X, m = _grid_axes(frames, mask, axis)
    H, W = X.shape[:2]
    if plane is not None:
        e1 = as_finite_array(plane[0], "plane[0]", shape=(3,))
        e2 = as_finite_array(plane[1], "plane[1]", shape=(3,))
        th = np.arctan2(X @ e2, X @ e1)
    total = np.zeros((H, W))
    count = np.zeros((H, W))
    for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0)):
        a = (slice(max(di, 0), H + min(di, 0)), slice(max(dj, 0), W + min(dj, 0)))
        b = (slice(max(-di, 0), H + min(-di, 0)), slice(max(-dj, 0), W + min(-dj, 0)))
        if plane is not None:
            d = np.abs(th[a] - th[b])
            d = np.minimum(d, 2 * np.pi - d)
        else:
            d = np.arccos(np.clip(np.sum(X[a] * X[b], axis=-1), -1.0, 1.0))
        ok = m[a] & m[b]
        total[a] += np.where(ok, d, 0.0)
        count[a] += ok
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.degrees(total / count)
    out[~m | (count == 0)] = np.nan
    return out
