"""Point clouds: spacing, consistently oriented normals, boundary, tangent frames, kd-tree.

A :class:`PointCloud` is built once from raw (possibly partial, noisy) points and caches
everything derived from them; every derived quantity is computed lazily on first use.
"""

from __future__ import annotations

import warnings
from functools import cached_property
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._numba import HAVE_NUMBA
from .._validation import as_finite_array, as_index_array, as_points, check_int
from ..errors import GeometryError, HeatfieldsWarning, InputError, RenamedArgumentError
from ..spatial import SMALL_BATCH, KDTree
from ._moved import laplacian_moved

#: neighbours per point that :attr:`PointCloud.knn` fetches in its one query (the fast Laplacian
#: takes 30 + self, the walker's neighbour lists 31): the cloud is queried once, not twice
SHARED_NEIGHBOURS = 31

__all__ = ["PointCloud", "pca_normals", "orient_normals", "oriented_normals_with_rule", "boundary_mask",
           "tangent_frames_from_normals"]


def pca_normals(points: np.ndarray, nbr_idx: np.ndarray) -> np.ndarray:
    """Unoriented unit normals ``(N, 3)``: smallest-eigenvalue eigenvector of the covariance
    of each point's neighbourhood ``points[nbr_idx[i]]`` (``nbr_idx`` of shape ``(N, k)``)."""
    if HAVE_NUMBA:
        from ._orient import covariances_kernel

        cov = covariances_kernel(np.ascontiguousarray(points, dtype=np.float64),
                                 np.ascontiguousarray(nbr_idx, dtype=np.int64))
    else:
        cov = _covariances_numpy(points, nbr_idx)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues, batched
    return np.ascontiguousarray(vecs[:, :, 0])


def _covariances_numpy(points: np.ndarray, nbr_idx: np.ndarray) -> np.ndarray:
    """The numpy twin of :func:`._orient.covariances_kernel`."""
    nb = points[nbr_idx]  # (N, k, 3)
    centred = nb - nb.mean(axis=1, keepdims=True)
    return np.einsum("nki,nkj->nij", centred, centred)


def orient_normals(
    points: np.ndarray,
    normals: np.ndarray,
    nbr_idx: np.ndarray,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """Consistently orient ``normals`` ``(N, 3)`` (returns a flipped copy).

    * With ``viewpoint`` (a camera position ``(3,)`` [m], for single-view scans): every normal
      is flipped to face the camera, ``n . (viewpoint - p) >= 0``.
    * Without: signs are propagated along a minimum spanning tree of the k-NN graph with
      weights ``1 - |n_i . n_j|`` (Hoppe et al. 1992), so neighbouring normals agree; then the
      global sign of each connected piece is chosen so that normals point **outward**:
      ``sum_i n_i . (p_i - c) > 0`` with ``c`` the piece's centroid. This is right for closed
      and convex-ish open shapes (spheres, fruit, bunny scans); for an open scan whose
      centroid lies on the wrong side (e.g. a shallow bowl seen from inside), pass the
      camera ``viewpoint``.
    """
    n = np.array(normals, dtype=np.float64, copy=True)
    if viewpoint is not None:
        v = as_finite_array(viewpoint, "viewpoint", shape=(3,))
        flip = np.einsum("ij,ij->i", n, v[None, :] - points) < 0
        n[flip] *= -1
        return n
    sign, labels, n_comp = _mst_signs(n, nbr_idx)
    for c in range(n_comp):
        members = np.flatnonzero(labels == c)
        nc = n[members] * sign[members, None]
        centroid = points[members].mean(axis=0)
        if np.sum(np.einsum("ij,ij->i", nc, points[members] - centroid)) < 0:
            sign[members] *= -1
    return n * sign[:, None]


def _mst_signs(n: np.ndarray, nbr_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Relative signs ``(N,)`` that make ``n`` consistent along a minimum spanning tree of the
    k-NN graph (weights ``1 - |n_i . n_j|``), the tree's piece labels ``(N,)`` and count.
    Compiled (:mod:`._orient`: the same tree, signs and labels as :func:`_mst_signs_scipy`)."""
    if not HAVE_NUMBA:
        return _mst_signs_scipy(n, nbr_idx)
    from ._orient import knn_edges, mst_signs_kernel

    n = np.ascontiguousarray(n, dtype=np.float64)
    ei, ej = knn_edges(np.ascontiguousarray(nbr_idx, dtype=np.int64))
    w = 1.0 - np.abs(np.einsum("ij,ij->i", n[ei], n[ej])) + 1e-9
    order = np.argsort(w).astype(np.int64)  # ties are put in scipy's order by the kernel
    sign, labels, n_comp = mst_signs_kernel(n, ei, ej, w, order, n.shape[0])
    return sign, labels.astype(np.int32), int(n_comp)


def _mst_signs_scipy(n: np.ndarray, nbr_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`_mst_signs` through scipy's minimum spanning tree and breadth-first order."""
    N, k = nbr_idx.shape
    rows = np.repeat(np.arange(N), k)
    cols = nbr_idx.ravel()
    keep = rows != cols
    rows, cols = rows[keep], cols[keep]
    w = 1.0 - np.abs(np.einsum("ij,ij->i", n[rows], n[cols])) + 1e-9
    G = sp.coo_matrix((w, (rows, cols)), shape=(N, N)).tocsr()
    G = G.maximum(G.T)
    T = sp.csgraph.minimum_spanning_tree(G)
    T = T.maximum(T.T).tocsr()
    n_comp, labels = sp.csgraph.connected_components(T, directed=False)
    sign = np.ones(N)
    for c in range(n_comp):
        members = np.flatnonzero(labels == c)
        root = int(members[0])
        order, pred = sp.csgraph.breadth_first_order(T, root, directed=False, return_predecessors=True)
        # relative flip of each node w.r.t. its tree parent; accumulate along BFS order
        rel = np.ones(N)
        child = order[1:]
        rel[child] = np.sign(np.einsum("ij,ij->i", n[child], n[pred[child]]))
        rel[rel == 0] = 1.0
        s = sign  # alias, filled in BFS order so parents are done before children
        s[root] = 1.0
        pred_list = pred.tolist()
        rel_list = rel.tolist()
        s_list = s.tolist()
        for node in order[1:].tolist():
            s_list[node] = s_list[pred_list[node]] * rel_list[node]
        sign[:] = s_list
    return sign, labels, n_comp


def oriented_normals_with_rule(points, normals, nbr_idx, viewpoint=None, viewpoint_source: str = "user",
                               min_piece: int = 50) -> tuple[np.ndarray, dict]:
    """Orient ``normals`` like :func:`orient_normals`, choosing the camera side by the rules of
    :mod:`heatfields.geometry.viewpoint`; returns ``(normals, report)``.

    ``report``: ``rule`` ("file", "user", "auto"), ``detail`` (one line saying what was done),
    ``ambiguous`` (an open scan whose side is a guess), ``viewpoint`` (the camera position used,
    or None), ``agreement`` (with a viewpoint: the fraction of normals on which facing it agrees
    with a consistent orientation of the surface; low values mean a merged multi-view cloud or
    a wrong viewpoint). Pieces under ``min_piece`` points point outward.
    """
    out, report, _, _ = _orient_with_rule(points, normals, nbr_idx, viewpoint, viewpoint_source, min_piece)
    return out, report


def _orient_with_rule(points, normals, nbr_idx, viewpoint, viewpoint_source: str, min_piece: int = 50):
    """:func:`oriented_normals_with_rule`, the spanning tree's pieces ``(n_comp, labels)`` (the
    connected components of the k-NN graph, numbered like scipy's, by smallest index) and the
    boundary mask of the automatic rule (None with a viewpoint). The mask does not depend on
    the normals' signs: flipping ``n`` keeps ``t1`` and negates ``t2`` exactly, so the angles
    negate and the gaps are the same (the wrap-around gap up to its last bit)."""
    from .viewpoint import camera_side

    n0 = np.asarray(normals, dtype=np.float64)
    sign, labels, n_comp = _mst_signs(n0, nbr_idx)
    pieces = (int(n_comp), labels)
    mst = n0 * sign[:, None]
    if viewpoint is not None:
        v = as_finite_array(viewpoint, "viewpoint", shape=(3,))
        out = orient_normals(points, n0, nbr_idx, v)
        agree = 0
        for c in range(n_comp):
            m = labels == c
            same = int(np.sum(np.einsum("ij,ij->i", out[m], mst[m]) > 0))
            agree += max(same, int(m.sum()) - same)
        frac = agree / max(n0.shape[0], 1)
        detail = (f"normals face the camera at {np.round(v, 4).tolist()} ({viewpoint_source} viewpoint; "
                  f"{100 * frac:.1f}% agree with a consistent orientation)")
        return out, {"rule": viewpoint_source, "detail": detail, "ambiguous": False, "viewpoint": v.tolist(),
                     "agreement": frac}, pieces, None
    sizes = np.bincount(labels, minlength=n_comp)
    # the boundary test does not depend on the normals' signs: pieces without open boundary
    # (closed surfaces) point outward without the visibility programme
    edge = boundary_mask(points, tangent_frames_from_normals(n0), nbr_idx)
    rules: list = []
    amb: list = []
    cams: list = []
    for c in np.argsort(-sizes):
        members = np.flatnonzero(labels == c)
        if members.size < min_piece:
            centroid = points[members].mean(axis=0)
            if np.sum(np.einsum("ij,ij->i", mst[members], points[members] - centroid)) < 0:
                sign[members] *= -1
            continue
        if np.mean(edge[members]) < 0.002:
            centroid = points[members].mean(axis=0)
            if np.sum(np.einsum("ij,ij->i", mst[members], points[members] - centroid)) < 0:
                sign[members] *= -1
            rules.append("closed")
            continue
        d = camera_side(points[members], mst[members])
        sign[members] *= d.sign
        rules.append(d.rule)
        if d.ambiguous:
            amb.append(int(members.size))
        if d.camera is not None and not cams:
            cams.append(d.camera)
    names = sorted(set(rules), key=rules.index) or ["outward"]
    detail = "normals by the automatic rule: " + ", ".join(names)
    if amb:
        detail += (f" ({len(amb)} open single-view piece(s) of {amb[:3]} points: the camera side cannot be told from "
                   "the points, the convex side was assumed)")
    return n0 * sign[:, None], {"rule": "auto", "detail": detail, "ambiguous": bool(amb), "viewpoint": None,
                                "agreement": None, "pieces": names}, pieces, edge


def tangent_frames_from_normals(normals: np.ndarray) -> np.ndarray:
    """Right-handed orthonormal frames ``(N, 3, 3)`` whose columns are (t1, t2, n).

    ``t1`` is the projection of the world axis least aligned with ``n``; deterministic and
    smooth except where that choice switches.
    """
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    ax = np.zeros_like(n)
    ax[np.arange(n.shape[0]), np.argmin(np.abs(n), axis=1)] = 1.0
    t1 = ax - np.einsum("ij,ij->i", ax, n)[:, None] * n
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=2)


def boundary_mask(points: np.ndarray, frames: np.ndarray, nbr_idx: np.ndarray, max_gap: float = np.pi / 2) -> np.ndarray:
    """Boundary points (Sec. 2.3.1): the largest angular gap between consecutive neighbours,
    projected to the tangent plane, exceeds ``max_gap`` (default pi/2). For pi/2 compiled
    without angles (:func:`._orient.boundary_gap_kernel`, equal to the angle version up to
    rounding, tested), else vectorised."""
    if HAVE_NUMBA and max_gap == np.pi / 2 and np.shape(nbr_idx)[1] >= 2:
        from ._orient import boundary_gap_kernel

        return boundary_gap_kernel(np.ascontiguousarray(points, dtype=np.float64),
                                   np.ascontiguousarray(frames, dtype=np.float64),
                                   np.ascontiguousarray(nbr_idx, dtype=np.int64), float(max_gap))
    return _boundary_mask_angles(points, frames, nbr_idx, max_gap)


def _boundary_mask_angles(points: np.ndarray, frames: np.ndarray, nbr_idx: np.ndarray,
                          max_gap: float = np.pi / 2) -> np.ndarray:
    """:func:`boundary_mask` by sorted ``arctan2`` angles (vectorised; any ``max_gap``)."""
    d = points[nbr_idx[:, 1:]] - points[:, None, :]  # (N, k-1, 3), exclude self
    x = np.einsum("nkj,nj->nk", d, frames[:, :, 0])
    y = np.einsum("nkj,nj->nk", d, frames[:, :, 1])
    ang = np.sort(np.arctan2(y, x), axis=1)
    gaps = np.diff(ang, axis=1)
    wrap = ang[:, 0] + 2 * np.pi - ang[:, -1]
    largest = np.maximum(gaps.max(axis=1) if gaps.shape[1] else 0.0, wrap)
    return largest > max_gap


def _warn_normals(report: dict, name, ambiguous: bool) -> None:
    label = f"{name}: " if name else ""
    if ambiguous and report.get("ambiguous"):
        warnings.warn(
            f"{label}{report['detail']}. For a concave scan (plate, bowl, inside of a box) seen from its open side "
            "this is the wrong side: pass the camera position (viewpoint=, --viewpoint x,y,z, or a PCD VIEWPOINT / PLY "
            "camera element in the file)",
            HeatfieldsWarning,
            stacklevel=4,
        )
    agree = report.get("agreement")
    if agree is not None and agree < 0.9:
        warnings.warn(
            f"{label}only {100 * agree:.0f}% of the normals facing the {report['rule']} viewpoint agree with a consistent "
            "orientation of the surface: the cloud is not a single view from there (merged views or a wrong viewpoint?)",
            HeatfieldsWarning,
            stacklevel=4,
        )


class PointCloud:
    """A raw point cloud with lazily computed, cached geometry.

    Args:
        points: ``(N, 3)`` positions [m]. Must be finite; N > ``k``.
        normals: optional ``(N, 3)`` normals to use as given (normalised, signs kept).
        colors: optional ``(N, 3)`` colours, uint8 0-255 or float 0-1 (stored as float 0-1).
        k: neighbourhood size for normals, boundary and gradients (default 16).
        viewpoint: optional camera position ``(3,)`` [m]; normals then face it (single-view scans).
            Without one, the camera side is chosen by the rules of
            :mod:`heatfields.geometry.viewpoint` (a warning says when it is a guess);
            :attr:`normals_report` says which rule was used.
        on_duplicates: "raise" (default) or "merge": coincident points (which make the
            Laplacian degenerate) either raise :class:`GeometryError` or are merged, keeping
            the first occurrence (``self.kept_index`` maps back to the input).
        name: optional label.
        viewpoint_source: where ``viewpoint`` came from, "user" (default) or "file" (reported).
        warn_ambiguous: warn (:class:`~heatfields.errors.HeatfieldsWarning`) when the camera
            side of an open scan had to be guessed (default False; ``load`` turns it on for
            files, i.e. real scans); :attr:`normals_report` records it either way.

    Cached attributes: ``h`` (mean nearest-neighbour spacing [m]), ``normals``,
    ``boundary`` (bool mask), ``frames`` (``(N, 3, 3)`` columns t1, t2, n), ``tree``.
    """

    def __init__(
        self,
        points,
        normals=None,
        colors=None,
        *,
        k: int = 16,
        viewpoint=None,
        on_duplicates: str = "raise",
        name: str | None = None,
        viewpoint_source: str = "user",
        warn_ambiguous: bool = False,
    ):
        pts = as_points(points, "points")
        self.k = check_int(k, "k", minimum=4)
        if pts.shape[0] <= self.k:
            raise GeometryError(
                f"a point cloud needs more than k={self.k} points for its neighbourhoods, got {pts.shape[0]}; "
                "pass a smaller k or more points"
            )
        if on_duplicates not in ("raise", "merge"):
            raise InputError(f"on_duplicates must be 'raise' or 'merge', got {on_duplicates!r}")
        extent = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
        if extent == 0:
            raise GeometryError("all points coincide; a point cloud needs spatial extent")
        # collinearity: second singular value of the centred cloud
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if sv[1] <= 1e-9 * sv[0]:
            raise GeometryError(
                "the points are collinear (they lie on one line): a surface Laplacian needs a 2-D spread; "
                "use a 1-D method or add points off the line"
            )
        self.kept_index = np.arange(pts.shape[0])
        #: rows of the file each point came from (set by :func:`heatfields.geometry.load`), or None
        self.file_rows: np.ndarray | None = None
        self.voxel_size: float | None = None
        self.file_n_rows: int | None = None  # rows in the file (set by load)
        tree = KDTree(pts)
        d2, i2 = tree.query(pts, k=2)
        tol = 1e-12 * extent
        dup = d2[:, 1] <= tol
        if np.any(dup):
            if on_duplicates == "raise":
                first = np.flatnonzero(dup)[:3]
                raise GeometryError(
                    f"{int(dup.sum())} points coincide with another point (e.g. indices {first.tolist()} and "
                    f"{i2[first, 1].tolist()}); the Laplacian is degenerate on duplicates. Pass "
                    "on_duplicates='merge' to merge them"
                )
            keep = self._first_occurrences(pts, tol)
            self.kept_index = keep
            pts = pts[keep]
            if normals is not None:
                normals = np.asarray(normals)[keep]
            if colors is not None:
                colors = np.asarray(colors)[keep]
            if pts.shape[0] <= self.k:
                raise GeometryError(f"after merging duplicates only {pts.shape[0]} points remain (k={self.k})")
            tree = KDTree(pts)
            d2, i2 = tree.query(pts, k=2)
        pts.setflags(write=False)
        self._points = pts
        self._tree = tree
        self._nn_dist = d2[:, 1]
        self.name = name
        self.viewpoint = None if viewpoint is None else as_finite_array(viewpoint, "viewpoint", shape=(3,))
        if viewpoint_source not in ("user", "file"):
            raise InputError(f"viewpoint_source must be 'user' or 'file', got {viewpoint_source!r}")
        self.viewpoint_source = viewpoint_source
        self.warn_ambiguous = bool(warn_ambiguous)
        self.normals_report: Any = None  # dict once the normals exist
        self._given_report: dict | None = None
        self._given_normals = None
        if normals is not None:
            nrm = as_finite_array(normals, "normals", shape=(pts.shape[0], 3))
            ln = np.linalg.norm(nrm, axis=1)
            if np.any(ln < 1e-12):
                raise InputError(f"{int(np.sum(ln < 1e-12))} given normals have zero length")
            self._given_normals = nrm / ln[:, None]
        self.colors = None
        if colors is not None:
            is_int = np.asarray(colors).dtype.kind in "iub"
            col = as_finite_array(colors, "colors")
            if col.ndim != 2 or col.shape[0] != pts.shape[0] or col.shape[1] not in (3, 4):
                raise InputError(f"colors must have shape ({pts.shape[0]}, 3), got {col.shape}")
            col = col[:, :3]
            # integer colours are 0-255; float colours are 0-1 unless they clearly are 0-255
            if is_int or col.max(initial=0) > 1.0:
                col = col / 255.0
            self.colors = np.clip(col, 0.0, 1.0)

    @staticmethod
    def _first_occurrences(pts: np.ndarray, tol: float) -> np.ndarray:
        q = np.round(pts / max(tol, 1e-300)).astype(np.int64) if tol > 0 else pts
        _, first = np.unique(q, axis=0, return_index=True)
        return np.sort(first)

    # ------------------------------------------------------------------ basics
    @property
    def points(self) -> np.ndarray:
        """``(N, 3)`` read-only positions [m]."""
        return self._points

    @property
    def n_points(self) -> int:
        return self._points.shape[0]

    def __len__(self) -> int:
        return self.n_points

    def __repr__(self) -> str:
        label = f" {self.name!r}" if self.name else ""
        return f"PointCloud{label}(n_points={self.n_points}, h={self.h:.4g} m)"

    @property
    def has_normals(self) -> bool:
        """True when normals were given or have already been estimated (no work triggered)."""
        return self._given_normals is not None or "normals" in self.__dict__

    @property
    def tree(self) -> KDTree:
        return self._tree

    @cached_property
    def h(self) -> float:
        """Mean neighbour spacing [m]: mean distance from each point to its nearest neighbour."""
        return float(np.mean(self._nn_dist))

    @cached_property
    def knn(self) -> tuple[np.ndarray, np.ndarray]:
        """``(dist, idx)`` of the ``k`` nearest points of each point (self first), ``(N, k)``.

        One query fetches :data:`SHARED_NEIGHBOURS` neighbours and fills the shared table of
        :meth:`neighbours` (the fast Laplacian's fans and the walker's neighbour lists); its
        first ``k`` columns are the ``k``-query's answer when the ``k``-th and ``(k+1)``-th
        distances differ in every row (the ``k`` nearest are then unique) and equidistant
        neighbours among them come in the same order: always for pykdtree, which visits the
        nodes of both queries in one depth-first order and inserts equal distances after the
        earlier ones; for scipy's tree (batches up to ``SMALL_BATCH``) only when no distances
        tie. Otherwise a ``k``-query answers, as before."""
        k = self.k
        K = min(max(k, SHARED_NEIGHBOURS), self.n_points)
        if K > k and "_neighbour_table" not in self.__dict__:
            d, i = self._tree.query(self._points, k=K)
            d, i = np.asarray(d, dtype=np.float64), np.asarray(i, dtype=np.int64)
            stable = self._tree.backend == "pykdtree" and self.n_points > SMALL_BATCH
            if np.all(d[:, k] > d[:, k - 1]) and (stable or np.all(d[:, 1:k] > d[:, :k - 1])):
                d.setflags(write=False)
                i.setflags(write=False)
                self.__dict__["_neighbour_table"] = (d, i)
                return np.ascontiguousarray(d[:, :k]), np.ascontiguousarray(i[:, :k])
        return self._tree.query(self._points, k=k)

    @cached_property
    def normals(self) -> np.ndarray:
        """``(N, 3)`` unit normals, consistently oriented (see :func:`orient_normals`)."""
        if self._given_normals is not None:
            out = self._given_normals
            self.normals_report = getattr(self, "_given_report", None) or {
                "rule": "given", "detail": "normals as given (from the file or the caller)", "ambiguous": False,
                "viewpoint": None, "agreement": None}
        else:
            idx = self.knn[1]
            out, self.normals_report, pieces, edge = _orient_with_rule(
                self._points, pca_normals(self._points, idx), idx, self.viewpoint, self.viewpoint_source)
            # the spanning forest's pieces are the k-NN graph's components, and the rule's boundary
            # mask is the boundary of the oriented frames: no second graph search or angle sort
            self.__dict__.setdefault("components", pieces)
            if edge is not None and "boundary" not in self.__dict__:
                edge.setflags(write=False)
                self.__dict__["boundary"] = edge
            _warn_normals(self.normals_report, self.name, self.warn_ambiguous)
        out = np.ascontiguousarray(out)
        out.setflags(write=False)
        return out

    @property
    def normals_rule(self) -> str:
        """How the normals were oriented: "given", "file", "user" or "auto" (computes the
        normals if needed); :attr:`normals_report` has the details."""
        _ = self.normals
        return self.normals_report["rule"]

    @cached_property
    def frames(self) -> np.ndarray:
        """``(N, 3, 3)`` tangent frames, columns (t1, t2, n), right-handed."""
        f = tangent_frames_from_normals(self.normals)
        f.setflags(write=False)
        return f

    @property
    def tangent_basis(self) -> np.ndarray:
        """``(N, 3, 2)`` orthonormal tangent-plane basis (t1, t2) at each point."""
        return self.frames[:, :, :2]

    @cached_property
    def boundary(self) -> np.ndarray:
        """``(N,)`` bool: open-boundary points (largest tangent angular gap > pi/2, Sec. 2.3.1)."""
        b = boundary_mask(self._points, self.frames, self.knn[1])
        b.setflags(write=False)
        return b

    @property
    def bbox_diagonal(self) -> float:
        return float(np.linalg.norm(self._points.max(axis=0) - self._points.min(axis=0)))

    @property
    def centroid(self) -> np.ndarray:
        return self._points.mean(axis=0)

    # ------------------------------------------------------------------ queries
    def nearest(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Nearest cloud point of each query: ``(dist (Q,) [m], idx (Q,))`` (the order of
        :meth:`query` and of :class:`heatfields.spatial.KDTree`)."""
        q = as_points(x, "query points")
        return self._tree.query(q, k=1)

    def query(self, x, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``k`` nearest cloud points of each query: ``(dist (Q, k), idx (Q, k))``."""
        q = as_points(x, "query points")
        k = check_int(k, "k", minimum=1, maximum=self.n_points)
        d, i = self._tree.query(q, k=k)
        if k == 1:
            d, i = d[:, None], i[:, None]
        return d, i

    def neighbours(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(dist, idx)`` ``(N, k)`` of the ``k`` nearest points of each point (self first),
        sliced from one cached table: a call with a larger ``k`` than before queries once more,
        smaller ones slice, so the fast Laplacian's fans, the WoS surface fits and the walker's
        neighbour lists share one k-d query (read-only arrays)."""
        k = check_int(k, "k", minimum=1, maximum=self.n_points)
        t = self.__dict__.get("_neighbour_table")
        if t is None or t[0].shape[1] < k:
            if k <= self.k and "knn" in self.__dict__:
                d, i = self.knn
            else:
                d, i = self._tree.query(self._points, k=k)
            d, i = np.atleast_2d(np.asarray(d, dtype=np.float64)), np.atleast_2d(np.asarray(i, dtype=np.int64))
            d.setflags(write=False)
            i.setflags(write=False)
            t = self.__dict__["_neighbour_table"] = (d, i)
        return t[0][:, :k], t[1][:, :k]

    def closest_point(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Closest cloud point to each query: ``(points (Q, 3), dist (Q,))``."""
        d, i = self.nearest(x)
        return self._points[i], d

    def index_of(self, x) -> np.ndarray:
        """Indices of the cloud points nearest to positions ``x`` (``(Q, 3)`` or ``(3,)``)."""
        return self.nearest(x)[1]

    def check_indices(self, idx, name: str = "indices") -> np.ndarray:
        return as_index_array(idx, self.n_points, name)

    def rows_to_indices(self, rows, name: str = "rows") -> np.ndarray:
        """Point indices of file rows ``rows`` (int or int array): through :attr:`file_rows`
        for a loaded cloud (non-finite rows dropped, duplicates merged, voxel cells), the
        identity otherwise. A row that is not a point of this cloud (out of range, dropped,
        merged into another row) raises :class:`InputError` naming it."""
        r = np.atleast_1d(np.asarray(rows))
        if r.dtype.kind == "f" and np.all(np.isfinite(r)) and np.all(r == np.round(r)) and np.all(np.abs(r) < 2**62):
            r = r.astype(np.int64)
        if r.dtype.kind not in "iu" or r.size == 0:
            raise InputError(f"{name} must be integer file rows (0-based), got {rows!r:.80}")
        r = r.astype(np.int64)
        if self.file_rows is None:
            return as_index_array(r, self.n_points, name)
        fr = np.asarray(self.file_rows)
        order = np.argsort(fr, kind="stable")
        srt = fr[order]
        j = np.searchsorted(srt, r.ravel())
        jj = np.minimum(j, srt.size - 1)
        ok = (j < srt.size) & (srt[jj] == r.ravel())
        if not ok.all():
            bad = int(r.ravel()[np.flatnonzero(~ok)[0]])
            label = f"{self.name or 'the file'}"
            if bad < 0:
                raise InputError(f"{name}: row {bad} is negative; file rows count from 0")
            n_rows = getattr(self, "file_n_rows", None)
            last = int(n_rows) - 1 if n_rows is not None else int(srt[-1])
            if bad > last:
                raise InputError(f"{name}: row {bad} is not a point of {label} (its rows are 0..{last})")
            why = ("it was merged into a voxel cell represented by another row" if self.voxel_size is not None
                   else "non-finite coordinates or a duplicate merged into an earlier row")
            raise InputError(f"{name}: row {bad} of the file was dropped when loading {label} ({why}); pick another "
                             "point, or give it by position")
        return order[jj].reshape(r.shape).astype(np.int64)

    @cached_property
    def components(self) -> tuple[int, np.ndarray]:
        """``(n_components, labels (N,))`` of the symmetric k-NN graph."""
        N = self.n_points
        idx = self.knn[1]
        rows = np.repeat(np.arange(N), idx.shape[1])
        G = sp.coo_matrix((np.ones(rows.size), (rows, idx.ravel())), shape=(N, N)).tocsr()
        return sp.csgraph.connected_components(G, directed=False)

    # ------------------------------------------------------------------ derived clouds
    def subset(self, idx, name: str | None = None) -> PointCloud:
        """A new cloud with the points ``idx`` (normals and colours carried over)."""
        i = self.check_indices(idx)
        out = PointCloud(
            self._points[i],
            normals=self.normals[i] if self.has_normals else None,
            colors=None if self.colors is None else self.colors[i],
            k=self.k,
            viewpoint=self.viewpoint,
            name=name or self.name,
            viewpoint_source=self.viewpoint_source,
            warn_ambiguous=self.warn_ambiguous,
        )
        out._given_report = self.normals_report if self.has_normals else None
        if self.file_rows is not None:
            out.file_rows = np.asarray(self.file_rows)[i]
            out.file_n_rows = self.file_n_rows
            out.voxel_size = self.voxel_size
        return out

    def transformed(self, R, t=None) -> PointCloud:
        """Rigidly moved copy ``p' = R p + t`` (normals rotated if already known)."""
        R = as_finite_array(R, "R", shape=(3, 3))
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
            raise InputError("R must be a proper rotation matrix (orthonormal, det = +1)")
        t = np.zeros(3) if t is None else as_finite_array(t, "t", shape=(3,))
        nrm = None
        if self.has_normals:
            nrm = self.normals @ R.T
        vp = None if self.viewpoint is None else R @ self.viewpoint + t
        out = PointCloud(self._points @ R.T + t, normals=nrm, colors=self.colors, k=self.k, viewpoint=vp, name=self.name,
                         viewpoint_source=self.viewpoint_source)
        out._given_report = self.normals_report if self.has_normals else None
        return out

    # ------------------------------------------------------------------ operators
    @property
    def operator_cache(self) -> dict:
        """Per-cloud cache of derived operators, filled by :mod:`heatfields.operators`."""
        return self.__dict__.setdefault("_operator_cache", {})

    laplacian = laplacian_moved

    @property
    def gradient_operator(self):
        """Moved: use :func:`heatfields.surface_gradient_operator` (cached in :attr:`operator_cache`)."""
        raise RenamedArgumentError(
            "PointCloud.gradient_operator moved to heatfields.surface_gradient_operator(cloud) "
            "(heatfields.operators.gradient); it caches on the cloud"
        )
