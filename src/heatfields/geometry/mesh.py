"""Triangle meshes: validation and repair, outward vertex normals, Laplacian, exact closest points.

A :class:`Mesh` is built once (validated, cleaned, consistently wound) and caches its derived
quantities (normals, areas, edge lengths, Laplacian, search trees). Queries such as
:meth:`Mesh.closest_point` are batch-first and vectorised.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp

from .._validation import as_finite_array, as_points, as_rng, check_int
from ..errors import GeometryError, InputError
from ..spatial import KDTree, TriangleBVH, closest_points_on_triangles
from ._moved import laplacian_moved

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
    @property
    def operator_cache(self) -> dict:
        """Per-mesh cache of derived operators, filled by :mod:`heatfields.operators`."""
        return self.__dict__.setdefault("_operator_cache", {})

    laplacian = laplacian_moved

    # ------------------------------------------------------------------ queries
    @cached_property
    def _bvh(self) -> TriangleBVH:
        return TriangleBVH(self._vertices, self._faces)

    @property
    def bvh(self) -> TriangleBVH:
        """The cached :class:`heatfields.spatial.TriangleBVH` of the faces (built on first use)."""
        return self._bvh

    def closest_point(self, x, *, chunk: int = 8192) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact closest point on the triangles to each query.

        Uses a :class:`heatfields.spatial.TriangleBVH` over the faces, built once and cached
        (compiled bounding-volume hierarchy; certified k-d search over the centroids without
        numba); see there for the algorithm.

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
        return self._bvh.closest(q, use_numba=use_numba)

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
    pred_all = np.arange(nF)  # int predecessor indices
    relp = np.ones(nF)
    inner = child[pred[child] != nF]
    pred_all[inner] = pred[inner]
    if inner.size:
        relp[inner] = np.asarray(A[inner, pred[inner]]).ravel() - 2.0
    s: np.ndarray = relp  # relative permeability (float)
    p: np.ndarray = pred_all  # predecessor (int)
    for _ in range(int(np.ceil(np.log2(max(nF, 2)))) + 1):
        s = s * s[p]
        p = p[p]
    Fo = F.copy()
    flip = s < 0
    Fo[flip] = Fo[flip][:, [0, 2, 1]]
    # outward per connected piece: sum_f A_f n_f . (c_f - c_piece) > 0
    a, fn = triangle_areas_normals(V, Fo)
    cen = V[Fo].mean(axis=1)
    w = np.bincount(labels, weights=a, minlength=n_comp)
    cc: np.ndarray = np.stack([np.bincount(labels, weights=a * cen[:, k], minlength=n_comp) for k in range(3)], axis=1)
    cc = cc / np.where(w > 0, w, 1.0)[:, None]
    score = np.bincount(labels, weights=a * _dot(fn, cen - cc[labels]), minlength=n_comp)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    inward = (score < -1e-9 * w * diag)[labels]  # flat or single-face pieces (score ~ 0) stay as given
    Fo[inward] = Fo[inward][:, [0, 2, 1]]
    n_flip = int(np.sum(np.any(Fo != F, axis=1)))
    return Fo, n_flip, _n_inconsistent(Fo), n_nonman
