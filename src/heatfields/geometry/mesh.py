"""Triangle meshes: validation and repair, outward vertex normals, Laplacian, exact closest points.

A :class:`Mesh` is built once (validated, cleaned, consistently wound) and caches its derived
quantities (normals, areas, edge lengths, Laplacian, search trees). Queries such as
:meth:`Mesh.closest_point` are batch-first and vectorised.
"""

from __future__ import annotations

from functools import cached_property
import numpy as np
import scipy.sparse as sp

from .._kdtree import KDTree
from .._numba import HAVE_NUMBA, njit
from .._validation import as_finite_array, as_points, as_rng, check_int
from ..errors import GeometryError, InputError

__all__ = ["Mesh", "closest_points_on_triangles", "triangle_areas_normals"]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def triangle_areas_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Areas ``(F,)`` [m^2] and unit normals ``(F, 3)`` of triangles ``faces`` (right-hand rule on
    the winding ``(i, j, k)``: ``n ∝ (v_j - v_i) x (v_k - v_i)``). Zero-area faces get a zero normal."""
    a = vertices[faces[:, 0]]
    cr = np.cross(vertices[faces[:, 1]] - a, vertices[faces[:, 2]] - a)
    dbl = np.linalg.norm(cr, axis=1)
    n = np.zeros_like(cr)
    ok = dbl > 0
    n[ok] = cr[ok] / dbl[ok, None]
    return 0.5 * dbl, n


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


class Mesh:
    """A triangle mesh with validated connectivity and cached geometry.

    Construction validates and repairs, recording what it did in :attr:`repairs`:

    * face indices must be integers in ``[0, V)`` (else :class:`InputError`);
    * faces that repeat a vertex index (zero area by construction) and duplicate faces (same
      vertex set) are removed;
    * unreferenced vertices are removed (``remove_unreferenced=True``, default; the map to the
      input is :attr:`kept_vertex_index`) or, with ``False``, rejected with :class:`GeometryError`
      (they have no area, which makes the lumped mass matrix singular);
    * with ``orient=True`` (default) the winding is made consistent across every manifold edge
      (spanning-tree propagation over the face adjacency) and each connected piece is oriented
      outward: ``sum_f A_f n_f . (c_f - c) > 0`` with ``c`` the piece's area-weighted centroid
      (``3 x volume`` for a closed piece, the same rule as :func:`~heatfields.geometry.pointcloud.orient_normals`
      for open ones). Pass ``orient=False`` to keep the winding as given.

    Args:
        vertices: ``(V, 3)`` positions [m], finite.
        faces: ``(F, 3)`` vertex indices of triangles (polygons must be triangulated first;
            :func:`heatfields.geometry.io.load` does so).
        colors: optional ``(V, 3)`` vertex colours, uint8 0-255 or float 0-1 (stored as float 0-1).
        orient: make the winding consistent and outward (see above).
        remove_unreferenced: drop vertices used by no face (see above).
        name: optional label.

    Attributes: ``vertices`` / ``points`` ``(V, 3)``, ``faces`` ``(F, 3)`` int64 (read-only),
    ``vertex_normals`` / ``normals`` (area-weighted, unit), ``face_normals``, ``face_areas``,
    ``area``, ``h`` (mean edge length [m]), ``edges``, ``boundary`` (vertex mask), ``repairs``.
    """

    def __init__(
        self,
        vertices,
        faces,
        *,
        colors=None,
        orient: bool = True,
        remove_unreferenced: bool = True,
        name: str | None = None,
    ):
        V = as_points(vertices, "vertices", min_points=3)
        F = np.asarray(faces)
        if F.ndim != 2 or F.shape[1] != 3:
            raise InputError(
                f"faces must have shape (F, 3) (triangles), got {F.shape}; triangulate polygons first "
                "(heatfields.load does this for files)"
            )
        if F.shape[0] == 0:
            raise GeometryError("the mesh has no faces; use a PointCloud for vertex-only data")
        if F.dtype.kind not in "iu":
            if F.dtype.kind == "f" and np.all(np.isfinite(F)) and np.all(F == np.round(F)):
                F = F.astype(np.int64)
            else:
                raise InputError(f"face indices must be integers, got dtype {F.dtype}")
        F = F.astype(np.int64)
        bad = (F < 0) | (F >= V.shape[0])
        if np.any(bad):
            rows = np.flatnonzero(bad.any(axis=1))
            raise InputError(
                f"{rows.size} face(s) index vertices outside [0, {V.shape[0]}) (e.g. face {int(rows[0])} = "
                f"{F[rows[0]].tolist()}); indices are 0-based here (OBJ files are 1-based: heatfields.load converts)"
            )
        col = None
        if colors is not None:
            col = as_finite_array(colors, "colors")
            if col.ndim != 2 or col.shape[0] != V.shape[0] or col.shape[1] not in (3, 4):
                raise InputError(f"colors must have shape ({V.shape[0]}, 3), got {col.shape}")
            col = col[:, :3]
            if col.max(initial=0) > 1.0:
                col = col / 255.0
            col = np.clip(col, 0.0, 1.0)

        repairs = {
            "degenerate_faces": 0,
            "duplicate_faces": 0,
            "unreferenced_vertices": 0,
            "flipped_faces": 0,
            "zero_area_faces": 0,
            "inconsistent_edges": 0,
            "nonmanifold_edges": 0,
        }
        degen = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
        repairs["degenerate_faces"] = int(degen.sum())
        F = F[~degen]
        if F.shape[0] == 0:
            raise GeometryError("every face repeats a vertex index (all faces are degenerate); nothing is left")
        _, first = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
        repairs["duplicate_faces"] = int(F.shape[0] - first.size)
        F = F[np.sort(first)]

        used = np.zeros(V.shape[0], dtype=bool)
        used[F.ravel()] = True
        self.kept_vertex_index = np.arange(V.shape[0])
        if not used.all():
            n_unref = int((~used).sum())
            if not remove_unreferenced:
                raise GeometryError(
                    f"{n_unref} vertices are used by no face (e.g. {np.flatnonzero(~used)[:5].tolist()}); they "
                    "make the mass matrix singular. Pass remove_unreferenced=True to drop them"
                )
            repairs["unreferenced_vertices"] = n_unref
            keep = np.flatnonzero(used)
            remap = np.full(V.shape[0], -1, dtype=np.int64)
            remap[keep] = np.arange(keep.size)
            F = remap[F]
            V = V[keep]
            if col is not None:
                col = col[keep]
            self.kept_vertex_index = keep
        if V.shape[0] < 3:
            raise GeometryError(f"a mesh needs at least 3 referenced vertices, got {V.shape[0]}")

        areas, _ = triangle_areas_normals(V, F)
        repairs["zero_area_faces"] = int(np.sum(areas <= 0))
        if np.all(areas <= 0):
            raise GeometryError("every face has zero area (all vertices collinear); a surface needs 2-D extent")
        if orient:
            F, n_flip, n_incons, n_nonman = _orient_faces(V, F)
            repairs["flipped_faces"] = n_flip
            repairs["inconsistent_edges"] = n_incons
            repairs["nonmanifold_edges"] = n_nonman
        else:
            _, _, same, n_nonman = _edge_topology(F)
            repairs["inconsistent_edges"] = int(np.sum(same))
            repairs["nonmanifold_edges"] = n_nonman

        V.setflags(write=False)
        F = np.ascontiguousarray(F)
        F.setflags(write=False)
        if col is not None:
            col.setflags(write=False)
        self._vertices = V
        self._faces = F
        self.colors = col
        self.repairs = repairs
        self.name = name

    # ------------------------------------------------------------------ basics
    @property
    def vertices(self) -> np.ndarray:
        """``(V, 3)`` read-only vertex positions [m]."""
        return self._vertices

    @property
    def points(self) -> np.ndarray:
        """Alias of :attr:`vertices` (so code written for point clouds reads meshes too)."""
        return self._vertices

    @property
    def faces(self) -> np.ndarray:
        """``(F, 3)`` read-only int64 vertex indices, consistently wound (if ``orient``)."""
        return self._faces

    @property
    def n_vertices(self) -> int:
        return self._vertices.shape[0]

    @property
    def n_points(self) -> int:
        return self._vertices.shape[0]

    @property
    def n_faces(self) -> int:
        return self._faces.shape[0]

    def __len__(self) -> int:
        return self.n_vertices

    def __repr__(self) -> str:
        label = f" {self.name!r}" if self.name else ""
        return f"Mesh{label}(n_vertices={self.n_vertices}, n_faces={self.n_faces}, h={self.h:.4g} m)"

    @cached_property
    def _area_normal(self) -> tuple[np.ndarray, np.ndarray]:
        a, n = triangle_areas_normals(self._vertices, self._faces)
        a.setflags(write=False)
        n.setflags(write=False)
        return a, n

    @property
    def face_areas(self) -> np.ndarray:
        """``(F,)`` triangle areas [m^2]."""
        return self._area_normal[0]

    @property
    def face_normals(self) -> np.ndarray:
        """``(F, 3)`` unit face normals (zero for zero-area faces), right-hand rule on the winding."""
        return self._area_normal[1]

    @property
    def area(self) -> float:
        """Total surface area [m^2]."""
        return float(self.face_areas.sum())

    @cached_property
    def face_centroids(self) -> np.ndarray:
        """``(F, 3)`` triangle centroids [m]."""
        c = self._vertices[self._faces].mean(axis=1)
        c.setflags(write=False)
        return c

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """``(V, 3)`` unit vertex normals: area-weighted mean of the incident face normals
        (``sum_f A_f n_f``), outward when the mesh was built with ``orient=True``. A vertex
        whose incident normals cancel takes the normal of its largest incident face."""
        F = self._faces
        w = self.face_areas[:, None] * self.face_normals  # A_f n_f
        acc = np.zeros_like(self._vertices)
        for j in range(3):
            np.add.at(acc, F[:, j], w)
        ln = np.linalg.norm(acc, axis=1)
        bad = ln <= 1e-300
        if np.any(bad):
            # largest incident face of each bad vertex
            order = np.argsort(self.face_areas)  # ascending; later writes win
            fb = np.full(self.n_vertices, -1, dtype=np.int64)
            for j in range(3):
                fb[F[order, j]] = order
            nb = self.face_normals[fb[bad]]
            acc[bad] = nb
            ln = np.linalg.norm(acc, axis=1)
            still = ln <= 1e-300
            acc[still] = np.array([0.0, 0.0, 1.0])
            ln[still] = 1.0
        out = acc / ln[:, None]
        out.setflags(write=False)
        return out

    @property
    def normals(self) -> np.ndarray:
        """Alias of :attr:`vertex_normals`."""
        return self.vertex_normals

    @cached_property
    def edges(self) -> np.ndarray:
        """``(E, 2)`` unique undirected edges (``i < j``)."""
        e = np.sort(self._faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        e = np.unique(e, axis=0)
        e.setflags(write=False)
        return e

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        """``(E,)`` lengths of :attr:`edges` [m]."""
        e = self.edges
        out = np.linalg.norm(self._vertices[e[:, 1]] - self._vertices[e[:, 0]], axis=1)
        out.setflags(write=False)
        return out

    @cached_property
    def h(self) -> float:
        """Mean edge length [m] (the mesh's characteristic spacing)."""
        return float(self.edge_lengths.mean())

    @cached_property
    def boundary_edges(self) -> np.ndarray:
        """``(B, 2)`` edges used by exactly one face (the open boundary)."""
        e = np.sort(self._faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        u, cnt = np.unique(e, axis=0, return_counts=True)
        out = u[cnt == 1]
        out.setflags(write=False)
        return out

    @cached_property
    def boundary(self) -> np.ndarray:
        """``(V,)`` bool: vertices on an open-boundary edge."""
        m = np.zeros(self.n_vertices, dtype=bool)
        m[self.boundary_edges.ravel()] = True
        m.setflags(write=False)
        return m

    @property
    def is_closed(self) -> bool:
        """True when every edge is shared by exactly two faces (watertight, manifold)."""
        return self.boundary_edges.shape[0] == 0 and self.repairs["nonmanifold_edges"] == 0

    @property
    def volume(self) -> float:
        """Signed enclosed volume [m^3] by the divergence theorem, ``sum_f A_f n_f . c_f / 3``;
        positive for an outward-wound closed mesh, meaningless for an open one."""
        return float(np.sum(self.face_areas * _dot(self.face_normals, self.face_centroids)) / 3.0)

    @property
    def centroid(self) -> np.ndarray:
        """Area-weighted surface centroid ``(3,)`` [m]."""
        a = self.face_areas
        return (a[:, None] * self.face_centroids).sum(axis=0) / a.sum()

    @property
    def bbox_diagonal(self) -> float:
        return float(np.linalg.norm(self._vertices.max(axis=0) - self._vertices.min(axis=0)))

    @property
    def tree(self) -> KDTree:
        """k-d tree over the vertices."""
        return self._vertex_tree

    @cached_property
    def _vertex_tree(self) -> KDTree:
        return KDTree(self._vertices)

    # ------------------------------------------------------------------ operators
    def laplacian(self, mollify_factor: float = 1e-5):
        """Cotangent weak Laplacian ``C`` (PSD) and lumped mass ``M`` by
        ``robust_laplacian.mesh_laplacian`` (intrinsic Delaunay, mollified; Sec. 2.3.1, Eq. 2.13).

        ``Delta u = -M^{-1} C u`` (see :mod:`heatfields.operators.laplacian` for the sign).
        Returns a :class:`~heatfields.operators.laplacian.Laplacian` with ``kind="mesh"`` and
        ``h`` the mean edge length. Cached per ``mollify_factor``. Failures of the library
        (it asserts on some degenerate input) are raised as :class:`GeometryError`.
        """
        key = float(mollify_factor)
        cache = self.__dict__.setdefault("_lap_cache", {})
        if key not in cache:
            from ..operators.laplacian import Laplacian

            import robust_laplacian

            if not np.isfinite(key) or key < 0:
                raise InputError(f"mollify_factor must be finite and >= 0, got {mollify_factor!r}")
            try:
                V = np.asarray(self._vertices, dtype=np.float64)
                C, M = robust_laplacian.mesh_laplacian(
                    np.ascontiguousarray(V - V.mean(axis=0)),  # centred: see PointCloud.laplacian
                    np.ascontiguousarray(self._faces, dtype=np.int64),
                    mollify_factor=key,
                )
            except Exception as exc:  # robust_laplacian asserts / raises on degenerate input
                raise GeometryError(
                    f"robust_laplacian.mesh_laplacian failed on this mesh ({type(exc).__name__}: {exc}); "
                    f"repairs so far: {self.repairs}"
                ) from exc
            C = sp.csr_matrix(C)
            M = sp.csr_matrix(M)
            if np.any(M.diagonal() <= 0):
                raise GeometryError(
                    f"{int(np.sum(M.diagonal() <= 0))} vertices received zero mass in the mesh Laplacian "
                    "(they belong only to zero-area faces); remove those faces"
                )
            cache[key] = Laplacian(C=C, M=M, kind="mesh", h=self.h)
        return cache[key]

    # ------------------------------------------------------------------ queries
    @cached_property
    def _query_structs(self):
        cen = self.face_centroids
        tri = self._vertices[self._faces]  # (F, 3, 3)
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
        return tree, small, big, R, r_max

    @cached_property
    def _bvh(self):
        tri = self._vertices[self._faces]  # (F, 3, 3)
        order, bmin, bmax, left, right, start, count = _build_bvh(
            np.ascontiguousarray(tri.min(axis=1)), np.ascontiguousarray(tri.max(axis=1)), np.ascontiguousarray(tri.mean(axis=1)), 8
        )
        T = np.ascontiguousarray(tri[order].reshape(-1, 9))  # triangles in leaf order
        cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        scale = np.maximum(np.sum((tri[:, 1] - tri[:, 0]) ** 2, axis=1), np.sum((tri[:, 2] - tri[:, 0]) ** 2, axis=1))
        degen = (np.sum(cr * cr, axis=1) <= 1e-24 * scale * scale)[order]
        return T, degen, order, bmin, bmax, left, right, start, count

    def closest_point(self, x, *, chunk: int = 8192) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact closest point on the triangles to each query.

        Compiled path (numba): a bounding-volume hierarchy over the triangles (axis-aligned
        boxes, median splits on the centroids, built once and cached) traversed nearest box
        first; a box farther than the best distance so far is skipped, and each remaining
        triangle is tested exactly (:func:`closest_points_on_triangles`, scalar form).

        Pure-numpy path (``HEATFIELDS_DISABLE_NUMBA=1``): the ``K`` triangles with the nearest
        centroids (k-d tree) are tested exactly; any other triangle is at least
        ``d_K - max_t R_t`` away (``d_K``: the K-th centroid distance, ``R_t``: centroid-to-vertex
        radius), which certifies the answer once it exceeds the best distance; otherwise ``K``
        grows fourfold. Both paths return the same distances (the face may differ on ties, e.g.
        a closest point on a shared edge).

        Args:
            x: ``(Q, 3)`` or ``(3,)`` query positions [m].
            chunk: queries processed per batch (bounds memory).

        Returns:
            ``(points (Q, 3) [m], dist (Q,) [m], face (Q,) int64)``.
        """
        q = as_points(x, "query points")
        chunk = check_int(chunk, "chunk", minimum=1)
        Q = q.shape[0]
        out_p = np.empty((Q, 3))
        out_d = np.empty(Q)
        out_f = np.empty(Q, dtype=np.int64)
        for s in range(0, Q, chunk):
            e = min(Q, s + chunk)
            out_p[s:e], out_d[s:e], out_f[s:e] = self._closest_chunk(q[s:e])
        return out_p, out_d, out_f

    def _closest_chunk(self, q: np.ndarray, use_numba: bool | None = None):
        use_numba = HAVE_NUMBA if use_numba is None else use_numba
        if use_numba:
            return _bvh_closest(np.ascontiguousarray(q), *self._bvh)
        tree, small, big, R, r_max = self._query_structs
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
            p, dd, f, ok = _closest_numpy(q[todo], small[i], d, self._vertices, self._faces, r_max, big,
                                          K >= n_small)
            done = todo[ok]
            out_p[done], out_d[done], out_f[done] = p[ok], dd[ok], f[ok]
            todo = todo[~ok]
            K = min(4 * K, n_small)
        return out_p, out_d, out_f

    # ------------------------------------------------------------------ conversions
    def to_pointcloud(self, **kwargs):
        """The vertices as a :class:`~heatfields.PointCloud` with the mesh's vertex normals and
        colours. ``kwargs`` go to the ``PointCloud`` constructor (``k``, ``on_duplicates``, ``name``)."""
        from .pointcloud import PointCloud

        kwargs.setdefault("name", self.name)
        return PointCloud(self._vertices, normals=self.vertex_normals, colors=self.colors, **kwargs)

    def sample_surface(self, n: int, rng=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``n`` points drawn uniformly by area: face ``f`` with probability ``A_f / A``, then a
        uniform point in the triangle (``u = 1 - sqrt(r1)``, ``v = sqrt(r1)(1 - r2)``, ``w = sqrt(r1) r2``).

        Returns ``(points (n, 3) [m], face (n,), bary (n, 3))``.
        """
        n = check_int(n, "n", minimum=1)
        g = as_rng(rng)
        a = self.face_areas
        cdf = np.cumsum(a)
        f = np.searchsorted(cdf, g.random(n) * cdf[-1], side="right")
        f = np.minimum(f, self.n_faces - 1)
        r1 = np.sqrt(g.random(n))
        r2 = g.random(n)
        bary = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
        tri = self._vertices[self._faces[f]]  # (n, 3, 3)
        pts = np.einsum("nk,nkj->nj", bary, tri)
        return pts, f, bary

    def sample_points(self, n: int, rng=None, *, normals: str = "vertex", **kwargs):
        """A :class:`~heatfields.PointCloud` of ``n`` area-uniform samples (see :meth:`sample_surface`).

        Args:
            normals: "vertex" (barycentric interpolation of the vertex normals, smooth) or
                "face" (the exact normal of the sampled triangle).
            kwargs: forwarded to the ``PointCloud`` constructor.
        """
        from .pointcloud import PointCloud

        if normals not in ("vertex", "face"):
            raise InputError(f"normals must be 'vertex' or 'face', got {normals!r}")
        pts, f, bary = self.sample_surface(n, rng)
        if normals == "face":
            nrm = self.face_normals[f]
        else:
            nrm = np.einsum("nk,nkj->nj", bary, self.vertex_normals[self._faces[f]])
        ln = np.linalg.norm(nrm, axis=1)
        bad = ln < 1e-12
        nrm[bad] = self.face_normals[f[bad]]
        col = None
        if self.colors is not None:
            col = np.einsum("nk,nkj->nj", bary, self.colors[self._faces[f]])
        kwargs.setdefault("name", self.name)
        return PointCloud(pts, normals=nrm, colors=col, **kwargs)

    def transformed(self, R, t=None) -> Mesh:
        """Rigidly moved copy ``v' = R v + t``."""
        R = as_finite_array(R, "R", shape=(3, 3))
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
            raise InputError("R must be a proper rotation matrix (orthonormal, det = +1)")
        t = np.zeros(3) if t is None else as_finite_array(t, "t", shape=(3,))
        return Mesh(self._vertices @ R.T + t, self._faces, colors=self.colors, orient=False, name=self.name)


# ---------------------------------------------------------------------- closest-point kernels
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
                if dl <= dr:  # push the farther child first so the nearer one is visited first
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
        out_p[i, 0], out_p[i, 1], out_p[i, 2] = bx, by, bz
        out_d[i] = np.sqrt(best2)
        out_f[i] = order[bk]
    return out_p, out_d, out_f


# ---------------------------------------------------------------------- winding
def _edge_topology(F: np.ndarray):
    """Half-edge bookkeeping. Returns ``(fa, fb, same, n_nonmanifold)``: for every undirected
    edge shared by exactly two faces the face pair ``(fa, fb)`` and whether both traverse it in
    the same direction (``same``: inconsistent winding), plus the number of edges with more
    than two faces (ignored for propagation)."""
    nF = F.shape[0]
    he = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # half-edges, face-major
    face_of = np.repeat(np.arange(nF), 3)
    lo = np.minimum(he[:, 0], he[:, 1])
    hi = np.maximum(he[:, 0], he[:, 1])
    fwd = he[:, 0] < he[:, 1]
    key = lo * (int(F.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    cnt = np.diff(np.r_[starts, ks.size])
    n_nonman = int(np.sum(cnt > 2))
    two = starts[cnt == 2]
    ia, ib = order[two], order[two + 1]
    fa, fb = face_of[ia], face_of[ib]
    ok = fa != fb
    return fa[ok], fb[ok], (fwd[ia] == fwd[ib])[ok], n_nonman


def _n_inconsistent(F: np.ndarray) -> int:
    return int(np.sum(_edge_topology(F)[2]))


def _orient_faces(V: np.ndarray, F: np.ndarray):
    """Consistent, outward winding. Returns ``(faces, n_flipped, n_inconsistent_left, n_nonmanifold)``.

    The relative orientation of two faces sharing a manifold edge is +1 when they traverse it
    in opposite directions (consistent) and -1 otherwise; signs are propagated from a root face
    along a BFS spanning tree of each connected piece (pointer jumping gives every face the
    product of the signs on its tree path). Each piece is then flipped as a whole if its
    outward score ``sum_f A_f n_f . (c_f - c)`` is negative. Non-orientable pieces keep some
    inconsistent edges (counted in the return value)."""
    nF = F.shape[0]
    fa, fb, same, n_nonman = _edge_topology(F)
    rel = np.where(same, -1.0, 1.0)
    pair = np.minimum(fa, fb) * nF + np.maximum(fa, fb)
    _, first = np.unique(pair, return_index=True)  # one entry per face pair
    fa, fb, rel = fa[first], fb[first], rel[first]
    # store rel + 2 (1 or 3) so that no stored value is an explicit zero
    A = sp.csr_matrix((np.r_[rel, rel] + 2.0, (np.r_[fa, fb], np.r_[fb, fa])), shape=(nF, nF))
    n_comp, labels = sp.csgraph.connected_components(A, directed=False)
    roots = np.unique(labels, return_index=True)[1]
    # one BFS from a virtual node linked to the root face of every piece (rel +1)
    S = sp.bmat([[A, sp.csr_matrix((np.full(roots.size, 3.0), (roots, np.zeros(roots.size, dtype=np.int64))),
                                    shape=(nF, 1))],
                 [sp.csr_matrix((np.full(roots.size, 3.0), (np.zeros(roots.size, dtype=np.int64), roots)),
                                shape=(1, nF)), None]], format="csr")
    order, pred = sp.csgraph.breadth_first_order(S, nF, directed=True, return_predecessors=True)
    child = order[1:]
    pred_all = np.arange(nF)
    relp = np.ones(nF)
    inner = child[pred[child] != nF]
    pred_all[inner] = pred[inner]
    if inner.size:
        relp[inner] = np.asarray(A[inner, pred[inner]]).ravel() - 2.0
    s, p = relp, pred_all
    for _ in range(int(np.ceil(np.log2(max(nF, 2)))) + 1):
        s = s * s[p]
        p = p[p]
    Fo = F.copy()
    flip = s < 0
    Fo[flip] = Fo[flip][:, [0, 2, 1]]
    # outward per connected piece: sum_f A_f n_f . (c_f - c_piece) > 0
    a, n = triangle_areas_normals(V, Fo)
    cen = V[Fo].mean(axis=1)
    w = np.bincount(labels, weights=a, minlength=n_comp)
    cc = np.stack([np.bincount(labels, weights=a * cen[:, k], minlength=n_comp) for k in range(3)], axis=1)
    cc = cc / np.where(w > 0, w, 1.0)[:, None]
    score = np.bincount(labels, weights=a * _dot(n, cen - cc[labels]), minlength=n_comp)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    inward = (score < -1e-9 * w * diag)[labels]  # flat or single-face pieces (score ~ 0) stay as given
    Fo[inward] = Fo[inward][:, [0, 2, 1]]
    n_flip = int(np.sum(np.any(Fo != F, axis=1)))
    return Fo, n_flip, _n_inconsistent(Fo), n_nonman
