"""Geodesic distance by the heat method (Sec. 2.3.4) and parallel transport by the vector heat
method (Sec. 2.3.5).

Heat method (Crane et al.) on heatfields' operators, for a point cloud:

1. diffuse a source indicator for a short time ``t``: ``(M + t C) u = M delta``;
2. normalise its gradient: ``X = -grad u / |grad u|`` (unit, pointing away from sources);
3. integrate: ``Delta phi = div X``, in weak form ``C phi = G^T (W X)`` (C PSD), then shift so
   that ``phi = 0`` on the sources.

Two discretisations (``scheme``):

* ``"faces"`` (default): the Delaunay-fan triangle soup of the fast Laplacian
  (:mod:`heatfields.operators.fastlaplacian`): ``C`` its cotangent Laplacian, ``G`` its
  piecewise-linear face gradient with face weights ``W = A_f / 3``, so ``C = G^T W G`` and the
  divergence is the adjoint of the gradient the Laplacian is built from; ``t = h_e^2`` with
  ``h_e`` the mean edge length (Crane's choice). Measured on 10k-point unit spheres, 3
  sources, mean relative error against great circles (distances > 0.05): Fibonacci 1.0-1.5%
  (potpourri3d's point-cloud heat method 1.0-1.5%), uniform random 1.5-1.8% (potpourri3d
  1.7-2.0%).
* ``"points"``: robust_laplacian's ``C`` with the tangent-plane least-squares gradient of
  :func:`~heatfields.operators.surface_gradient_operator` and ``t = h^2`` (``h`` the mean
  nearest-neighbour spacing): 2.6-2.8% on the same spheres. Both causes were measured: the
  face-consistent divergence alone (at ``t = h^2``) gives 1.2-1.8% on the Fibonacci sphere;
  the nearest-neighbour ``h`` is shorter than an edge, so ``t = h^2`` is a too short time
  step (4.6-4.8% on the random sphere with face operators), ``t = h_e^2`` fixes it.

Parallel transport uses potpourri3d's vector heat method (its tangent frames are converted
to and from world-space 3-vectors here).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_index_array, check_positive
from ..errors import InputError, RenamedArgumentError
from ..operators import laplacian
from ..operators.fastlaplacian import FaceGradient, pointcloud_fans
from ..operators.gradient import surface_gradient_operator
from .factor import SPDFactor

__all__ = ["GeodesicSolver", "geodesic_distance", "transport_tangent_vectors"]


class GeodesicSolver:
    """Heat-method geodesic distances on a point cloud, factorisations cached.

    Args:
        cloud: a :class:`~heatfields.PointCloud`.
        beta: short diffusion time in units of ``h^2``, ``t = beta h^2`` (``h`` = ``cloud.h``,
            the units of :class:`~heatfields.HeatSolver`'s ``beta``). Default: Crane's
            ``t = h_e^2`` (``h_e`` the mean edge length of the fan triangles) for
            ``scheme="faces"``, ``beta = 1`` for ``scheme="points"``.
        k_gradient: neighbours of the tangent-gradient fit of ``scheme="points"`` (default 12).
        scheme: ``"faces"`` (default; gradient, divergence and Laplacian of one triangle soup)
            or ``"points"`` (robust_laplacian with a least-squares point gradient); see the
            module docstring for the measured errors.
        n_neighbors: neighbourhood of the fan triangles / Laplacian (default 30).
    """

    def __init__(
        self,
        cloud,
        beta: float | None = None,
        k_gradient: int = 12,
        *,
        scheme: str = "faces",
        n_neighbors: int = 30,
        t_factor=None,
    ):
        from ..geometry.pointcloud import PointCloud

        if t_factor is not None:
            raise RenamedArgumentError(
                "GeodesicSolver(t_factor=...) was renamed beta (diffusion time in h² units, as in HeatSolver); "
                f"pass beta={t_factor!r}"
            )
        if not isinstance(cloud, PointCloud):
            raise InputError(f"GeodesicSolver takes a PointCloud, got {type(cloud).__name__}")
        if scheme not in ("faces", "points"):
            raise InputError(f"scheme must be 'faces' or 'points', got {scheme!r}")
        self.cloud = cloud
        self.scheme = scheme
        self._face_grad: FaceGradient | None = None
        if scheme == "faces":
            L = laplacian(cloud, n_neighbors=n_neighbors, method="fast")
            self._face_grad = FaceGradient(cloud.points, pointcloud_fans(cloud, n_neighbors))
            default_beta = (self._face_grad.mean_edge / cloud.h) ** 2
        else:
            L = laplacian(cloud, n_neighbors=n_neighbors)
            self._G = surface_gradient_operator(cloud, k=k_gradient)
            default_beta = 1.0
        self.beta = default_beta if beta is None else check_positive(beta, "beta")
        self.t = self.beta * cloud.h**2
        self.L = L
        self._m = L.mass
        self._heat = SPDFactor((L.M + self.t * L.C).tocsr())
        # C is singular (constants); a tiny mass shift makes it SPD without visibly biasing phi
        eps = 1e-10 * float(np.mean(L.C.diagonal() / self._m))
        self._poisson = SPDFactor((L.C + eps * L.M).tocsr())
        # pieces the diffusion cannot cross: connected components of the Laplacian's graph
        self.n_components, self.labels = _components(L.C)

    def distance(self, sources) -> np.ndarray:
        """``(N,)`` geodesic distance [m] from the nearest of the ``sources`` (point indices).

        Points on a piece of the cloud that holds no source (the Laplacian's graph has
        several connected components) are unreachable: their distance is ``inf``, with a
        :class:`~heatfields.errors.DegenerateResultWarning` giving the unreachable share."""
        src = as_index_array(sources, self.cloud.n_points, "sources")
        n = self.cloud.n_points
        delta = np.zeros(n)
        delta[src] = 1.0
        u = self._heat.solve(self._m * delta)
        if self._face_grad is not None:
            g = self._face_grad.apply(u)
        else:
            g = self._G.apply(u)
        norm = np.linalg.norm(g, axis=1)
        X = np.zeros_like(g)
        ok = norm > 1e-300
        X[ok] = -g[ok] / norm[ok, None]
        if self._face_grad is not None:
            rhs = self._face_grad.weak_divergence(X)
        else:
            rhs = self._G.weak_divergence(X, self._m)
        rhs -= self._m * (rhs.sum() / self._m.sum())  # exact compatibility with the Neumann problem
        phi = self._poisson.solve(rhs)
        return _shift_and_mark(phi, src, self.labels, self.n_components)


def geodesic_distance(geom, sources, **kwargs) -> np.ndarray:
    """Geodesic distance [m] from ``sources`` (indices) to every point of ``geom``.

    Point clouds use the heat method on heatfields' own operators (:class:`GeodesicSolver`);
    meshes (anything with ``vertices`` and ``faces``) use potpourri3d's mesh heat method.
    For repeated queries build a :class:`GeodesicSolver` once.
    """
    from ..geometry.pointcloud import PointCloud

    if isinstance(geom, PointCloud):
        return GeodesicSolver(geom, **kwargs).distance(sources)
    if hasattr(geom, "vertices") and hasattr(geom, "faces"):
        import potpourri3d as pp3d

        V = np.asarray(geom.vertices, dtype=np.float64)
        src = as_index_array(sources, V.shape[0], "sources")
        F = np.asarray(geom.faces, dtype=np.int64)
        solver = pp3d.MeshHeatMethodDistanceSolver(V, F)
        d = np.asarray(solver.compute_distance_multisource(src.tolist()), dtype=np.float64)
        import scipy.sparse as sp

        e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        A = sp.coo_matrix((np.ones(e.shape[0]), (e[:, 0], e[:, 1])), shape=(V.shape[0],) * 2)
        n_comp, labels = _components(A)
        return _mark_unreachable(d, src, labels, n_comp)
    raise InputError(f"geodesic_distance takes a PointCloud or a Mesh, got {type(geom).__name__}")


def _components(A) -> tuple[int, np.ndarray]:
    import scipy.sparse as sp

    n, labels = sp.csgraph.connected_components(sp.csr_matrix(A), directed=False)
    return int(n), labels


def _shift_and_mark(phi: np.ndarray, src: np.ndarray, labels: np.ndarray, n_comp: int) -> np.ndarray:
    """Shift ``phi`` so it is 0 on the sources of each piece (pieces are independent blocks
    of the Poisson problem), then mark pieces without a source unreachable."""
    if n_comp <= 1:
        return phi - phi[src].mean()
    out = phi.copy()
    for c in np.unique(labels[src]):
        m = labels == c
        out[m] -= phi[src[labels[src] == c]].mean()
    return _mark_unreachable(out, src, labels, n_comp)


def _mark_unreachable(d: np.ndarray, src: np.ndarray, labels: np.ndarray, n_comp: int) -> np.ndarray:
    if n_comp <= 1:
        return d
    reach = np.isin(labels, labels[src])
    if reach.all():
        return d
    import warnings

    from ..errors import DegenerateResultWarning

    d = np.array(d, dtype=np.float64, copy=True)
    d[~reach] = np.inf
    sizes = np.bincount(labels, minlength=n_comp)
    warnings.warn(
        f"{int((~reach).sum())} of {d.size} points ({100 * float(np.mean(~reach)):.1f}%) are unreachable from the "
        f"sources: the geometry has {n_comp} disconnected pieces (sizes {sorted(sizes.tolist(), reverse=True)[:8]}) and "
        "only the sources' piece(s) are connected to them; their distance is inf",
        DegenerateResultWarning,
        stacklevel=3,
    )
    return d


def transport_tangent_vectors(geom, sources, vectors) -> np.ndarray:
    """Parallel-transport tangent vectors from ``sources`` to every point (vector heat method).

    Args:
        geom: PointCloud or Mesh.
        sources: ``(S,)`` point indices.
        vectors: ``(S, 3)`` world-space vectors at the sources (projected to the tangent plane).

    Returns:
        ``(N, 3)`` world-space tangent vectors: the smooth field interpolating the sources.
    """
    import potpourri3d as pp3d

    from ..geometry.pointcloud import PointCloud

    if isinstance(geom, PointCloud):
        P = geom.points
        solver = pp3d.PointCloudHeatSolver(P)
    elif hasattr(geom, "vertices") and hasattr(geom, "faces"):
        P = np.asarray(geom.vertices, dtype=np.float64)
        solver = pp3d.MeshVectorHeatSolver(P, np.asarray(geom.faces, dtype=np.int64))
    else:
        raise InputError(f"transport_tangent_vectors takes a PointCloud or a Mesh, got {type(geom).__name__}")
    src = as_index_array(sources, P.shape[0], "sources")
    V = as_finite_array(vectors, "vectors", shape=(src.size, 3))
    bx, by, _ = solver.get_tangent_frames()
    v2 = np.stack([np.einsum("ij,ij->i", V, bx[src]), np.einsum("ij,ij->i", V, by[src])], axis=1)
    if np.any(np.linalg.norm(v2, axis=1) < 1e-14):
        raise InputError("a source vector is (nearly) normal to the surface: its tangent part vanishes")
    if src.size == 1:
        out2 = solver.transport_tangent_vector(int(src[0]), v2[0])
    else:
        out2 = solver.transport_tangent_vectors(src.tolist(), v2)
    out2 = np.asarray(out2)
    out = out2[:, :1] * bx + out2[:, 1:2] * by
    if isinstance(geom, PointCloud):
        # potpourri3d estimates its own normals; express the result in heatfields' tangent planes
        n = geom.normals
        out = out - np.einsum("ij,ij->i", out, n)[:, None] * n
    return out
