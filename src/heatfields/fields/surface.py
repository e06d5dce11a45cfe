"""Diffused orientation fields (thesis Ch. 6): surface frames from keypoints, workspace
frames by Walk on Spheres.

Surface field (Sec. 6.2.2). With heatfields' PSD weak Laplacian ``C`` and lumped mass ``M``
(``Delta = -M^{-1} C``, see :mod:`heatfields.operators.laplacian`)::

    u0 = -1 on the start keypoints, +1 on the goal keypoints, 0 elsewhere   (Eq. 6.2)
    u  = (M + tau C)^{-1} M u0,   tau = beta * h**2                          (Eq. 2.15, 6.3)
    x  = grad u / |grad u|   (tangent: points from start towards goal)
    z  = n                   (oriented normal: out of the object, towards the tool)
    y  = z cross x           (right-handed, det = +1)

Workspace field (Sec. 6.2.3): at a query point the frame is the Markley mean (Eq. 6.4-6.6) of
the surface frames where random walks on spheres started at the query exit the domain —
the harmonic extension of the surface frames. See :class:`heatfields.fields.FieldScene` for
scenes with several surfaces and primitives.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from .._numba import HAVE_NUMBA, njit
from .._validation import as_points, check_int, check_positive
from ..errors import DegenerateResultWarning, GeometryError, HeatfieldsWarning, InputError
from ..operators import laplacian, surface_gradient_operator
from .keypoints import AutoKeypoints, Keypoints, auto_keypoints, boundary_keypoints, check_pieces, resolve_keypoints

if TYPE_CHECKING:  # scene imports this module; imported lazily at run time
    from .scene import FieldScene

__all__ = ["OrientationField", "frames_from_directions", "orthonormal_check", "SINGULAR_WARN_FRACTION",
           "SINGULAR_FAIL_FRACTION"]

#: a field whose singular-point share exceeds this warns (:class:`DegenerateResultWarning`):
#: a smooth field has isolated critical points only (a handful in thousands)
SINGULAR_WARN_FRACTION = 0.05
#: above this share the field is unusable (the command line exits 1: the directions are
#: copied from the few regular points, i.e. mostly made up)
SINGULAR_FAIL_FRACTION = 0.5

# |grad u| below this fraction of its maximum counts as vanishing (a singular point).
_GRAD_TOL = 1e-9


@njit
def knn_graph_adjacency(d, idx):
    """``(indptr, indices, weights)`` of the symmetric k-NN graph of :attr:`OrientationField._graph`
    (self loops left out: they never shorten a path): edge ``{i, j}`` listed by ``i`` and/or
    ``j`` weighs the larger of its listed lengths ``d + 1e-300``, like ``A.maximum(A.T)``."""
    N, k = idx.shape
    ei = np.empty(N * k, dtype=np.int64)
    ej = np.empty(N * k, dtype=np.int64)
    ew = np.empty(N * k)
    deg = np.zeros(N + 1, dtype=np.int64)
    e = 0
    for i in range(N):
        for a in range(k):
            j = idx[i, a]
            if j == i:
                continue
            w = d[i, a] + 1e-300
            back = -1
            for b in range(k):
                if idx[j, b] == i:
                    back = b
                    break
            if back >= 0:
                if j < i:
                    continue  # emitted from j's row
                w = max(w, d[j, back] + 1e-300)
            ei[e] = i
            ej[e] = j
            ew[e] = w
            deg[i + 1] += 1
            deg[j + 1] += 1
            e += 1
    for v in range(N):
        deg[v + 1] += deg[v]
    fill = deg[:N].copy()
    nbr = np.empty(2 * e, dtype=np.int64)
    wt = np.empty(2 * e)
    for q in range(e):
        nbr[fill[ei[q]]] = ej[q]
        wt[fill[ei[q]]] = ew[q]
        fill[ei[q]] += 1
        nbr[fill[ej[q]]] = ei[q]
        wt[fill[ej[q]]] = ew[q]
        fill[ej[q]] += 1
    return deg, nbr, wt


@njit
def dijkstra_kernel(indptr, nbr, wt, sources):
    """``(N,)`` distance to the nearest source (all at 0) by Dijkstra with a binary heap (lazy
    deletion); ``inf`` where unreachable. Each distance is the minimum over paths of the
    left-to-right float sum of their edge weights, as in any Dijkstra with ``d_u + w < d_v``
    relaxations and positive weights."""
    N = indptr.shape[0] - 1
    dist = np.full(N, np.inf)
    done = np.zeros(N, dtype=np.bool_)
    cap = nbr.shape[0] + sources.shape[0] + 1
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    n = 0
    for s in sources:
        if dist[s] > 0.0:
            dist[s] = 0.0
            # push (0, s)
            c = n
            n += 1
            while c > 0 and hk[(c - 1) // 2] > 0.0:
                hk[c] = hk[(c - 1) // 2]
                hv[c] = hv[(c - 1) // 2]
                c = (c - 1) // 2
            hk[c] = 0.0
            hv[c] = s
    while n > 0:
        du = hk[0]
        u = hv[0]
        # pop: move the last entry down from the root
        n -= 1
        lk = hk[n]
        lv = hv[n]
        c = 0
        while True:
            ch = 2 * c + 1
            if ch >= n:
                break
            if ch + 1 < n and hk[ch + 1] < hk[ch]:
                ch += 1
            if hk[ch] < lk:
                hk[c] = hk[ch]
                hv[c] = hv[ch]
                c = ch
            else:
                break
        if n > 0:
            hk[c] = lk
            hv[c] = lv
        if done[u] or du > dist[u]:
            continue
        done[u] = True
        for q in range(indptr[u], indptr[u + 1]):
            v = nbr[q]
            nd = du + wt[q]
            if nd < dist[v]:
                dist[v] = nd
                c = n
                n += 1
                while c > 0 and hk[(c - 1) // 2] > nd:
                    hk[c] = hk[(c - 1) // 2]
                    hv[c] = hv[(c - 1) // 2]
                    c = (c - 1) // 2
                hk[c] = nd
                hv[c] = v
    return dist


def frames_from_directions(x_dir: np.ndarray, normals: np.ndarray, tree_points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Right-handed frames ``(N, 3, 3)`` with columns ``(x, y, z)`` from tangent directions.

    ``x`` is ``x_dir`` projected to the plane normal to ``normals`` and normalised,
    ``z = normals``, ``y = z cross x``. Points where the projected direction vanishes
    (relative to the largest one, or not finite) are *singular*: they take the direction of
    the nearest regular point (projected to their own tangent plane) instead of NaN, and are
    returned in the mask.

    Returns:
        ``(frames (N, 3, 3), singular (N,) bool)``.
    """
    z = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    v = np.asarray(x_dir, dtype=np.float64)
    v = np.where(np.isfinite(v), v, 0.0)
    v = v - np.einsum("ij,ij->i", v, z)[:, None] * z
    mag = np.linalg.norm(v, axis=1)
    top = float(mag.max()) if mag.size else 0.0
    singular = mag <= _GRAD_TOL * top if top > 0 else np.ones(mag.shape, dtype=bool)
    good = ~singular
    if not np.any(good):
        raise GeometryError(
            "the direction field vanishes everywhere (no keypoint reached any point?): cannot build frames"
        )
    x = np.zeros_like(v)
    x[good] = v[good] / mag[good, None]
    if np.any(singular):
        from ..spatial import KDTree

        pts = tree_points if tree_points is not None else None
        if pts is None:
            raise GeometryError("singular directions need the point positions to fill them")
        gi = np.flatnonzero(good)
        _, j = KDTree(pts[gi]).query(pts[singular], k=1)
        cand = x[gi[np.atleast_1d(j)]]
        zs = z[singular]
        cand = cand - np.einsum("ij,ij->i", cand, zs)[:, None] * zs
        cm = np.linalg.norm(cand, axis=1)
        bad = cm < 1e-9
        if np.any(bad):  # the neighbour's direction is normal here: use the least-aligned world axis
            from ..geometry.pointcloud import tangent_frames_from_normals

            cand[bad] = tangent_frames_from_normals(zs[bad])[:, :, 0]
            cm[bad] = 1.0
        x[singular] = cand / cm[:, None]
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2), singular


def orthonormal_check(frames: np.ndarray) -> tuple[float, float]:
    """``(max |R^T R - I|, min det R)`` over a stack of frames ``(..., 3, 3)``."""
    F = np.asarray(frames)
    RtR = np.einsum("...ji,...jk->...ik", F, F)
    err = float(np.abs(RtR - np.eye(3)).max()) if F.size else 0.0
    det = float(np.linalg.det(F).min()) if F.size else 1.0
    return err, det


@dataclass
class _Timer:
    timings: dict

    def __call__(self, name, fn):
        t0 = time.perf_counter()
        out = fn()
        self.timings[name] = self.timings.get(name, 0.0) + (time.perf_counter() - t0)
        return out


def _as_surface(geom):
    """``(cloud, laplacian_fn, source)`` for a PointCloud or a Mesh."""
    from ..geometry.pointcloud import PointCloud

    if isinstance(geom, PointCloud):
        return geom, lambda: laplacian(geom), geom
    if hasattr(geom, "faces") and hasattr(geom, "to_pointcloud"):
        return geom.to_pointcloud(), lambda: laplacian(geom), geom
    raise InputError(
        f"OrientationField takes a heatfields.PointCloud or Mesh, got {type(geom).__name__}; wrap raw (N, 3) "
        "points with heatfields.PointCloud(points)"
    )


class OrientationField:
    """A diffused orientation field on a surface and, through Walk on Spheres, in the workspace.

    Args:
        geom: a :class:`~heatfields.PointCloud` or :class:`~heatfields.geometry.mesh.Mesh`.
        keypoints: one of

            * ``(start, goal)``: each an index, an index array, a position ``(3,)`` [m] or
              positions ``(m, 3)`` (snapped to the nearest surface point). On a cloud read
              from a file (``cloud.file_rows`` set by :func:`~heatfields.geometry.load`) integer
              indices are **file rows**, translated through the rows dropped (non-finite) or
              merged when loading; a dropped row is an error naming it;
            * ``"auto"``: the two ends of an elongated object by two-stage diffusion
              (App. B.1.1, :func:`~heatfields.fields.auto_keypoints`), reusing this field's
              factorisation;
            * ``"boundary"``: the open boundary as the start set, so x points inward (coverage);
            * ``{"start": ..., "goal": ...}`` or ``{"indices": ..., "weights": ...}`` (signed
              weights: negative = start side) or a :class:`~heatfields.fields.Keypoints`.
        beta: diffusion time factor, ``tau = beta * h**2`` (Eq. 6.3). Large values (1000, the
            thesis default) follow the global symmetry of the object; small ones (~10) follow
            geodesics to the keypoints.
        n_steps: backward-Euler sub-steps (1 = the thesis' single step).
        snap_tolerance: largest distance [m] from a keypoint position to the surface (default
            ``max(5 h, 5% of the bounding-box diagonal)``).
        disconnected: what to do when the cloud has several disconnected pieces: "raise"
            (default, :class:`GeometryError` naming the piece sizes and the keypoints' piece) or
            "keypoint_piece" (build the field on the piece(s) holding the keypoints only -- the
            largest piece for ``"auto"`` and ``"boundary"`` keypoints; :attr:`kept_index` maps
            back to the input points, :attr:`dropped_sizes` lists the pieces left out).
        min_elongation: elongation check of ``keypoints="auto"`` (see
            :func:`~heatfields.fields.auto_keypoints`).
        solver: an existing :class:`~heatfields.HeatSolver` on this geometry's Laplacian with the
            same ``beta`` (e.g. after an isometric deformation, whose Laplacian is unchanged).

    Attributes:
        cloud: the :class:`~heatfields.PointCloud` the field lives on.
        keypoints: the resolved :class:`~heatfields.fields.Keypoints`.
        u: ``(N,)`` diffused scalar field.
        surface_frames: ``(N, 3, 3)`` frames, columns (x, y, z) in world coordinates.
        singular: ``(N,)`` bool, points where ``grad u`` vanishes (filled from the nearest
            regular point, never NaN); :attr:`singular_indices` lists them.
        timings: seconds per preprocessing stage.

    Example:
        >>> field = OrientationField(cloud, keypoints=(0, 500), beta=1000)   # doctest: +SKIP
        >>> R = field.frames([[0.0, 0.0, 0.2]], n_walks=256, rng=0)          # (1, 3, 3)
    """

    def __init__(
        self,
        geom,
        keypoints="auto",
        beta: float = 1000.0,
        *,
        n_steps: int = 1,
        snap_tolerance: float | None = None,
        disconnected: str = "raise",
        min_elongation: float | None = 1.2,
        solver=None,
    ):
        from ..diffusion.heat import HeatSolver

        self.timings: dict[str, float] = {}
        timer = _Timer(self.timings)
        cloud, lap_fn, source = _as_surface(geom)
        self.geometry = source
        self.beta = check_positive(beta, "beta")
        self.n_steps = check_int(n_steps, "n_steps", minimum=1)
        if disconnected not in ("raise", "keypoint_piece"):
            raise InputError(f"disconnected must be 'raise' or 'keypoint_piece', got {disconnected!r}")
        self.kept_index = np.arange(cloud.n_points)
        self.dropped_sizes: list[int] = []  # sizes of the pieces left out (disconnected="keypoint_piece")
        tol = snap_tolerance if snap_tolerance is not None else max(5 * cloud.h, 0.05 * cloud.bbox_diagonal)
        tol = check_positive(tol, "snap_tolerance")

        # normals (k-NN + PCA + orientation) and connectivity
        timer("normals", lambda: cloud.normals)
        n_comp, labels = cloud.components

        kp_spec: str | Keypoints
        if isinstance(keypoints, str):
            if keypoints not in ("auto", "boundary"):
                raise InputError(f"keypoints string must be 'auto' or 'boundary', got {keypoints!r}")
            kp_spec = keypoints
        else:
            rows = cloud.rows_to_indices if getattr(cloud, "file_rows", None) is not None else None
            kp_spec = resolve_keypoints(keypoints, cloud.points, cloud.tree, tolerance=tol, rows=rows)

        if n_comp > 1:
            sizes = np.bincount(labels)
            if isinstance(kp_spec, Keypoints):
                check_pieces(labels, kp_spec)
                pieces = np.unique(labels[kp_spec.indices])
            elif kp_spec == "boundary" and disconnected == "raise":
                b = timer("boundary", lambda: boundary_keypoints(cloud))
                pieces = np.unique(labels[b])
            else:  # automatic keypoints: the largest piece (stray fragments have open boundaries too)
                pieces = np.array([int(np.argmax(sizes))])
            missing = np.setdiff1d(np.arange(n_comp), pieces)
            if missing.size:
                if disconnected == "raise":
                    raise GeometryError(
                        f"the cloud has {n_comp} disconnected pieces (sizes {sizes.tolist()[:8]}); the keypoints are on "
                        f"piece(s) {pieces.tolist()} ({sizes[pieces].tolist()} points) and no field can reach piece(s) "
                        f"{missing.tolist()[:8]} ({sizes[missing].tolist()[:8]} points). Pass "
                        "disconnected='keypoint_piece' (--fragments keep on the command line) to keep only the keypoints' "
                        "piece, or repair the scan"
                    )
                keep = np.flatnonzero(np.isin(labels, pieces))
                self.dropped_sizes = sorted(sizes[missing].tolist(), reverse=True)
                remap = -np.ones(cloud.n_points, dtype=np.int64)
                remap[keep] = np.arange(keep.size)
                if isinstance(kp_spec, Keypoints):
                    kp_spec = Keypoints(remap[kp_spec.indices], kp_spec.values, kind=kp_spec.kind)
                self.kept_index = keep
                cloud = cloud.subset(keep)
                lap_fn = lambda: laplacian(cloud)  # noqa: E731
                timer("normals", lambda: cloud.normals)
                if solver is not None:
                    raise InputError("a given solver cannot be reused when disconnected='keypoint_piece' drops points")
        self.cloud = cloud

        # Laplacian and factorisation
        if solver is None:
            with warnings.catch_warnings():
                # disconnected pieces were handled above, with a better message
                warnings.filterwarnings("ignore", message=".*disconnected pieces.*", category=HeatfieldsWarning)
                L = timer("laplacian", lap_fn)
            solver = timer("factorisation", lambda: HeatSolver(L, beta=self.beta, n_steps=self.n_steps))
        else:
            if solver.n != cloud.n_points:
                raise InputError(f"solver is for {solver.n} points, the geometry has {cloud.n_points}")
            self.beta = float(solver.tau / cloud.h**2)
        self.solver = solver
        self.tau = float(solver.tau)

        # keypoints
        self.auto: AutoKeypoints | None = None
        if isinstance(kp_spec, str) and kp_spec == "auto":
            self.auto = timer(
                "keypoints", lambda: auto_keypoints(cloud, solver, min_elongation=min_elongation)
            )
            kp = self.auto.as_keypoints()
        elif isinstance(kp_spec, str):
            b = timer("boundary", lambda: boundary_keypoints(cloud))
            kp = Keypoints(b, -np.ones(b.size), kind="boundary")
        else:
            kp = kp_spec
        self.keypoints = kp

        # diffusion and frames
        u0 = kp.initial_condition(cloud.n_points)
        self.u = timer("diffusion", lambda: solver.solve(u0))
        self.u.setflags(write=False)

        def _frames():
            g = surface_gradient_operator(cloud).apply(self.u)
            F, sing = frames_from_directions(g, cloud.normals, cloud.points)
            return g, F, sing

        g, F, sing = timer("surface_frames", _frames)
        for a in (g, F, sing):
            a.setflags(write=False)
        self.gradient = g
        self._frames = F
        self.singular = sing
        self._scene: FieldScene | None = None
        self.kind = "diffused"
        frac = self.singular_fraction
        if frac > SINGULAR_WARN_FRACTION:
            warnings.warn(
                f"{int(sing.sum())} of {sing.size} points ({100 * frac:.1f}%) are singular (grad u vanishes; their "
                f"frames are copied from the nearest regular point): the diffusion time tau = {self.tau:.3g} m^2 "
                f"(beta {self.beta:g}) is probably too short for the heat to reach most of the cloud from the "
                "keypoints (beta ~ 10-1000 is typical)",
                DegenerateResultWarning,
                stacklevel=2,
            )

    # ------------------------------------------------------------------ surface
    @property
    def surface_frames(self) -> np.ndarray:
        """``(N, 3, 3)`` surface frames, columns (x, y, z) in world coordinates, right-handed."""
        return self._frames

    @property
    def points(self) -> np.ndarray:
        return self.cloud.points

    @property
    def n_points(self) -> int:
        return self.cloud.n_points

    @property
    def singular_fraction(self) -> float:
        """Share of the points that are singular (0..1); see :data:`SINGULAR_WARN_FRACTION`."""
        return float(np.mean(self.singular)) if self.singular.size else 0.0

    @property
    def singular_indices(self) -> np.ndarray:
        """Indices of points where the gradient vanished (their frames were filled in)."""
        return np.flatnonzero(self.singular)

    @property
    def preprocessing_time(self) -> float:
        """Total preprocessing time [s] of this field (sum of :attr:`timings`)."""
        return float(sum(self.timings.values()))

    @cached_property
    def progress(self) -> np.ndarray:
        """``(N,)`` geodesic progress in ``[0, 1]``: ``d_start / (d_start + d_goal)`` with graph
        geodesic distances (Dijkstra on the k-NN graph, Euclidean edge lengths); for a field
        with only a start set (boundary keypoints) ``d_start / max(d_start)``; for one with
        only a goal set ``1 - d_goal / max(d_goal)``. 0 at the start, 1 at the goal."""
        t0 = time.perf_counter()
        kp = self.keypoints
        if kp is None:
            raise InputError("this field has no keypoints, so it has no geodesic progress")
        ds: np.ndarray | None = None
        dg: Any = None  # a Keypoints has at least one start or goal point, so dg is set whenever ds is None
        if kp.start.size:
            ds = self._geodesic(kp.start)
        if kp.goal.size:
            dg = self._geodesic(kp.goal)
        if ds is not None and dg is not None:
            tot = ds + dg
            out = np.where(tot > 0, ds / np.where(tot > 0, tot, 1.0), 0.0)
        elif ds is not None:
            out = ds / max(float(ds[np.isfinite(ds)].max()), 1e-300)
        else:
            out = 1.0 - dg / max(float(dg[np.isfinite(dg)].max()), 1e-300)
        if not np.all(np.isfinite(out)):
            bad = int(np.sum(~np.isfinite(out)))
            raise GeometryError(f"{bad} points are not reachable from the keypoints along the surface")
        out = np.clip(out, 0.0, 1.0)
        out.setflags(write=False)
        self.timings["progress"] = time.perf_counter() - t0
        return out

    def _geodesic(self, sources: np.ndarray) -> np.ndarray:
        """``(N,)`` graph geodesic distance [m] to the nearest of ``sources`` on the symmetric
        k-NN graph of :attr:`_graph`: compiled (:func:`knn_graph_adjacency`,
        :func:`dijkstra_kernel`: the same float sums, so the same distances as scipy's
        ``dijkstra(_graph, min_only=True)``, which answers without numba)."""
        if not HAVE_NUMBA:
            return sp.csgraph.dijkstra(self._graph, directed=False, indices=sources, min_only=True)
        adj = self.__dict__.get("_adjacency")
        if adj is None:
            d, idx = self.cloud.knn
            adj = self.__dict__["_adjacency"] = knn_graph_adjacency(
                np.ascontiguousarray(d, dtype=np.float64), np.ascontiguousarray(idx, dtype=np.int64))
        return dijkstra_kernel(adj[0], adj[1], adj[2], np.ascontiguousarray(sources, dtype=np.int64))

    @cached_property
    def _graph(self) -> sp.csr_matrix:
        d, idx = self.cloud.knn
        N = self.cloud.n_points
        rows = np.repeat(np.arange(N), idx.shape[1])
        A = sp.csr_matrix((d.ravel() + 1e-300, (rows, idx.ravel())), shape=(N, N))
        return A.maximum(A.T).tocsr()

    @cached_property
    def keypoint_positions(self) -> np.ndarray:
        """``(K, 3)`` positions of the keypoints [m]."""
        return self.cloud.points[self.keypoints.indices]

    def nearest_index(self, x) -> np.ndarray:
        """``(Q,)`` index of the nearest surface point of each query ``(Q, 3)`` [m]."""
        X = as_points(x, "query points")
        return np.atleast_1d(self.cloud.tree.query(X, k=1)[1]).astype(np.int64)

    def nearest_frames(self, x) -> np.ndarray:
        """``(Q, 3, 3)`` frame of the nearest surface point (the nearest-frame baseline, App. B.2.3)."""
        return self._frames[self.nearest_index(x)]

    # ------------------------------------------------------------------ workspace
    @property
    def scene(self):
        """The :class:`~heatfields.fields.FieldScene` holding just this surface (built lazily)."""
        if self._scene is None:
            from .scene import FieldScene

            self._scene = FieldScene([self])
        return self._scene

    @scene.setter
    def scene(self, scene) -> None:
        """Use a prepared :class:`~heatfields.fields.FieldScene` (e.g. one built with other
        surfaces or timed separately) for this field's workspace queries."""
        from .scene import FieldScene

        if not isinstance(scene, FieldScene):
            raise InputError(f"scene must be a heatfields FieldScene, got {type(scene).__name__}")
        self._scene = scene

    def frames(self, x, n_walks: int = 256, rng=None) -> np.ndarray:
        """Workspace frames ``(Q, 3, 3)`` at query points ``x`` ``(Q, 3)`` [m] by Walk on Spheres
        (Sec. 6.2.3): the Markley mean of the surface frames where the walks exit.

        See :meth:`FieldScene.query` for the distance, progress and statistics, and for what
        happens to queries inside the object or far outside.
        """
        return self.scene.frames(x, n_walks=n_walks, rng=rng)

    def query(self, x, n_walks: int = 256, rng=None, **kwargs):
        """Full workspace query (frames, smoothed distance, progress, ...): see :meth:`FieldScene.query`."""
        return self.scene.query(x, n_walks=n_walks, rng=rng, **kwargs)

    # ------------------------------------------------------------------ variants
    @classmethod
    def from_surface_frames(cls, geom, frames, *, keypoints: Keypoints | None = None, singular=None, beta: float | None = None, kind: str = "frames") -> OrientationField:
        """A field whose surface frames are given (directed / oriented keypoints, App. B.1.3);
        workspace queries work as for a diffused field.

        Args:
            geom: PointCloud or Mesh.
            frames: ``(N, 3, 3)`` rotation matrices (columns x, y, z), one per surface point.
            keypoints: optional :class:`Keypoints` (used for the progress scalar and plots).
            singular: optional ``(N,)`` bool mask of filled-in frames.
        """
        from ..lie.validation import as_rotations

        cloud, _, source = _as_surface(geom)
        F = as_rotations(frames, "frames", atol=1e-6)
        if F.shape != (cloud.n_points, 3, 3):
            raise InputError(f"frames must have shape ({cloud.n_points}, 3, 3), got {F.shape}")
        self = cls.__new__(cls)
        self.timings = {}
        self.geometry = source
        self.cloud = cloud
        self.kept_index = np.arange(cloud.n_points)
        self.dropped_sizes = []
        self.beta = float("nan") if beta is None else check_positive(beta, "beta")
        self.tau = float("nan") if beta is None else beta * cloud.h**2
        self.n_steps = 1
        self.solver = None
        self.auto = None
        self.keypoints = keypoints
        self.u = None
        self.gradient = None
        F = np.ascontiguousarray(F, dtype=np.float64)
        F.setflags(write=False)
        self._frames = F
        sg = np.zeros(cloud.n_points, dtype=bool) if singular is None else np.asarray(singular, dtype=bool)
        sg.setflags(write=False)
        self.singular = sg
        self._scene = None
        self.kind = kind
        return self

    def with_points(self, points) -> OrientationField:
        """The same field after an *isometric* deformation (rigid motion or bending without
        stretching) of the cloud: the Laplacian and its factorisation are reused (thesis
        Sec. B.2.2), normals and gradients are recomputed on the moved points.

        Args:
            points: ``(N, 3)`` moved positions [m], same order as :attr:`points`.
        """
        from ..geometry.pointcloud import PointCloud

        P = as_points(points, "points")
        if P.shape != self.cloud.points.shape:
            raise InputError(f"points must have shape {self.cloud.points.shape} (same points, moved), got {P.shape}")
        moved = PointCloud(P, k=self.cloud.k, viewpoint=None, name=self.cloud.name)
        return OrientationField(moved, self.keypoints, beta=self.beta, n_steps=self.n_steps, solver=self.solver)

    def __repr__(self) -> str:
        return (
            f"OrientationField(n_points={self.n_points}, beta={self.beta:g}, keypoints={self.keypoints!r}, "
            f"singular={int(self.singular.sum())})"
        )
