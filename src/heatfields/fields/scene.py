"""Workspace orientation fields over scenes of several surfaces and primitives (Sec. 6.2.3,
6.3.5, Fig. 6.6).

A :class:`FieldScene` combines surface orientation fields (point clouds or meshes, each with
its diffused :attr:`~heatfields.fields.OrientationField.surface_frames`) with analytic
primitives (planes, spheres, lines, capsules, boxes), each carrying frames: the primitive's
analytic frames by default (z = outward normal, x = tangent projection of its primary axis,
see :mod:`heatfields.geometry.primitives`), or a constant rotation, or a callable. The frame at
a workspace point ``x`` is the harmonic extension of all these boundary frames, estimated by
Walk on Spheres (:class:`heatfields.wos.WalkOnSpheres`, unbiased, exact exterior): the
Markley mean (Eq. 6.4-6.6) of the frames where the walks from ``x`` end.

The same walks also give, at no extra cost:

* the **smoothed distance** to the surfaces, ``d~(x) = E[(x - P) . (n(P) + z(x)) / 2]`` over
  the exit points ``P`` of the walks, with ``n(P)`` the normal there and ``z(x)`` the local
  z-axis (a harmonic-measure average of the offset from the surface; exact for a plane,
  smooth in ``x``, and below the true distance on convex surfaces: on a sphere of radius
  ``R`` at distance ``d`` it is ``d (1 + E[cos theta]) / 2``);
* the **geodesic progress** ``s(x) = E[s(P)]`` (harmonic extension of the surface progress
  of :attr:`OrientationField.progress`), which the local action primitives use for their
  phase changes.

The exact (closest-point) signed distance to the object surfaces is returned too; it is what
the primitives regulate.

Queries inside an object are part of the Laplace problem (the interior of a closed cloud is
a bounded domain) and are answered; :attr:`FieldQuery.inside` flags them, and
``inside="raise"`` refuses them. Queries farther than ``max_distance`` from the scene raise
:class:`~heatfields.errors.InputError` (default: 100 radii of the enclosing ball, usually a
unit mistake); between, walks that escape to infinity are topped up until each query has
``min_terminated`` terminated walks, so far queries never come back as NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import as_finite_array, as_points, as_rng, check_int, check_positive, raise_first
from ..errors import GeometryError, InputError
from ..wos import WalkStatus
from .openscan import extrapolated_progress, open_signed_distance, progress_gradient, rim_directions, surface_anchors

__all__ = ["FieldScene", "FieldQuery", "numba_threads"]


class numba_threads:
    """Context manager setting numba's thread count for a block (no-op without numba or for
    ``None``).

    A query of one point with 256 walks is too little work to split across threads, and on a
    busy machine a parallel region waits for its slowest thread: measured here under load,
    a peeling loop ran at 440-470 steps/s on one thread against 83 on two.
    """

    def __init__(self, n: int | None):
        self.n = n
        self.old = None

    def __enter__(self):
        from .._numba import HAVE_NUMBA

        if self.n is not None and HAVE_NUMBA:
            import numba

            self.old = numba.get_num_threads()
            numba.set_num_threads(max(1, min(int(self.n), numba.config.NUMBA_NUM_THREADS)))
        return self

    def __exit__(self, *exc):
        if self.old is not None:
            import numba

            numba.set_num_threads(self.old)

TERMINATED, ESCAPED, CAPPED = WalkStatus.TERMINATED, WalkStatus.ESCAPED, WalkStatus.CAPPED

_SERIAL_WALKERS = 2048  # walkers below which one thread is faster than a parallel region
_FIELD_INTERFACE = ("cloud", "surface_frames", "progress", "keypoints")
_FILLER = -1  # status of padding walks (top-up rows that needed no more walks)


@dataclass
class FieldQuery:
    """Result of :meth:`FieldScene.query` at ``Q`` points.

    Attributes:
        frames: ``(Q, 3, 3)`` local frames (columns x, y, z), right-handed orthonormal.
        distance: ``(Q,)`` exact signed distance [m] to the nearest object surface (> 0
            outside, along its normal); primitives marked ``enclosing`` are left out.
        smoothed_distance: ``(Q,)`` harmonic-measure distance (module doc) [m].
        progress: ``(Q,)`` harmonic extension of the geodesic progress in [0, 1].
        surface_progress: ``(Q,)`` progress of the nearest surface point, extrapolated along
            its tangent gradient (:func:`~heatfields.fields.openscan.extrapolated_progress`;
            NaN when the nearest surface is a primitive): the phase-change signal of the primitives,
            since the harmonic average drifts towards the middle value away from the surface.
        inside: ``(Q,)`` bool, the point lies inside an object (signed distance below
            minus the boundary's epsilon-shell).
        angular_stderr: ``(Q,)`` standard error of the frame [rad] (from the Markley
            concentration).
        n_terminated, n_escaped: ``(Q,)`` walk counts (after top-up).
        concentration: ``(Q,)`` Markley concentration in [1/4, 1].
        boundary_fraction: ``(Q, B)`` fraction of terminated walks per boundary.
        rim_direction: ``(Q, 3)`` outward rim direction of the nearest sample when it lies on
            the open boundary of a scan, zero rows otherwise (:mod:`heatfields.fields.openscan`).
        past_rim: ``(Q,)`` bool, the query lies beyond that rim (its distance is then unsigned).
    """

    frames: np.ndarray
    distance: np.ndarray
    smoothed_distance: np.ndarray
    progress: np.ndarray
    surface_progress: np.ndarray
    inside: np.ndarray
    angular_stderr: np.ndarray
    n_terminated: np.ndarray
    n_escaped: np.ndarray
    concentration: np.ndarray
    boundary_fraction: np.ndarray
    rim_direction: np.ndarray | None = None
    past_rim: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.frames.shape[0])


class FieldScene:
    """Surfaces with orientation fields plus primitives with frames, queried by Walk on Spheres.

    Args:
        fields: :class:`~heatfields.fields.OrientationField` objects (point clouds or meshes).
        primitives: primitives or ``(primitive, frames)`` pairs, with ``frames`` one of
            ``"analytic"`` (default: the primitive's own frames), a ``(3, 3)`` rotation
            (constant), or a callable ``f(points (M, 3)) -> (M, 3, 3)`` of the closest points.
        enclosing: optional primitive (typically a :class:`~heatfields.geometry.primitives.Sphere`
            around everything, Fig. 6.6B-C) that bounds the workspace: walks end on it, it is
            left out of :attr:`FieldQuery.distance`, and queries outside it are refused. Its
            frames are given like those of ``primitives`` (default analytic); pass e.g.
            ``(Sphere(...), np.eye(3))`` to regularise the far field towards a constant frame.
        epsilon: WoS shell width [m] for primitives (default: 1e-3 scene radius; for the
            ``enclosing`` primitive the widest point-cloud shell when the scene has clouds). Point clouds
            use ``max(2 h, covering radius / 0.7)``: 2 h as in Table B.3, wider for scans whose
            sampling leaves larger gaps (the estimated covering radius of
            :func:`heatfields.wos.covering.estimate_covering_radius`), so walks cannot slip
            through them.
        max_distance: largest allowed distance of a query from the scene centre [m] (default
            100 x the enclosing-ball radius).
        backend: WoS backend ("auto", "numba", "numpy").
        fit_shell: point clouds: walks near the cloud end on its local surface fits within
            ``fit_shell x h`` (default 0.5; :mod:`heatfields.wos.surface_fit`), so queries that
            close (a tool in contact) take the nearest sample's frame without Monte Carlo noise,
            and the shell bias is a quarter of the 2 h sample shell's (3,000-point sphere, z / R
            data, 100k walks: +1.8% / +3.2% at 0.5 R / 1.3 R against +9.5% / +16.7%; 0.1, the
            solver's default: +0.4% / +0.6%). Measured on ``surface-cover`` of bun270_X, seeds
            0-3: contact error 0.19-0.25 mm RMS with 0.5, against spikes to 2.8 mm RMS (20 mm
            max) in one or two of the four runs with the sample shell or with 0.1.
        mesh_closest: fields on a :class:`~heatfields.geometry.mesh.Mesh`: "exact" (default)
            walks to the exact closest points of the triangles (shell ``1e-3`` x the scene
            radius, or ``epsilon``; the frame is that of the nearest vertex of the closest
            point's triangle; such scenes run on the numpy backend), or "vertices" (walk the
            vertex cloud like a point cloud, on the compiled kernel).

    Raises:
        InputError: an empty scene (no field and no primitive).
    """

    def __init__(self, fields=(), primitives=(), *, enclosing=None, epsilon: float | None = None,
                 max_distance: float | None = None, backend: str = "auto", mesh_closest: str = "exact",
                 fit_shell: float = 0.5):
        from ..geometry.primitives import Primitive
        from ..wos.scene import Scene
        from ..wos.solver import WalkOnSpheres
        self.fields = list(fields)
        for f in self.fields:
            # any surface field with the OrientationField interface (duck-typed: the surface
            # module builds scenes for its fields, so this module does not import it back)
            # (looked up without evaluating the lazy properties)
            if not all(hasattr(type(f), a) or a in getattr(f, "__dict__", {}) for a in _FIELD_INTERFACE):
                raise InputError(f"fields must be OrientationField objects, got {type(f).__name__}")
        prims = []
        for p in primitives:
            prim, data = (p, "analytic") if isinstance(p, Primitive) else tuple(p)
            if not isinstance(prim, Primitive):
                raise InputError(f"primitives must be heatfields primitives or (primitive, frames) pairs, got {p!r}")
            prims.append((prim, data, False))
        if enclosing is not None:
            prim, data = (enclosing, "analytic") if isinstance(enclosing, Primitive) else tuple(enclosing)
            if not isinstance(prim, Primitive):
                raise InputError(f"enclosing must be a primitive or (primitive, frames), got {enclosing!r}")
            prims.append((prim, data, True))
        if not self.fields and not prims:
            raise InputError(
                "the scene is empty: give at least one OrientationField (a surface with keypoints) or one primitive"
            )
        self.primitives = prims
        scene = Scene()
        self._kinds: list[Any] = []  # per boundary: ("field", field) or ("primitive", prim, enclosing)
        from ..wos.covering import estimate_covering_radius

        self.covering = []
        fit_shell = check_positive(fit_shell, "fit_shell")
        if mesh_closest not in ("exact", "vertices"):
            raise InputError(f"mesh_closest must be 'exact' or 'vertices', got {mesh_closest!r}")
        cloud_eps = []
        for i, f in enumerate(self.fields):
            mesh = self._exact_mesh(f) if mesh_closest == "exact" else None
            if mesh is not None:
                scene.add(mesh, f.surface_frames, kind="rotation", epsilon=epsilon,
                          name=f"field{i}:{f.cloud.name or 'mesh'}")
                self.covering.append(0.0)
                self._kinds.append(("field", f))
                continue
            # the shell is 2 h (Table B.3) unless the sampling has wider gaps (noisy or irregular
            # scans): then it grows so that the step radius keeps a margin over the covering radius
            cov = estimate_covering_radius(f.cloud)
            eps_i = max(2.0 * f.cloud.h, cov / 0.7)
            self.covering.append(cov)
            cloud_eps.append(eps_i)
            scene.add(f.cloud, f.surface_frames, kind="rotation", epsilon=eps_i, covering_radius=cov,
                      name=f"field{i}:{f.cloud.name or 'cloud'}", fit_epsilon=fit_shell * f.cloud.h)
            self._kinds.append(("field", f))
        for j, (prim, data, enc) in enumerate(prims):
            if isinstance(data, str):
                if data != "analytic":
                    raise InputError(f"primitive frames must be 'analytic', a (3, 3) rotation or a callable, got {data!r}")
                payload: Any = "frames"
            else:
                payload = data if callable(data) else as_finite_array(data, "primitive frames", shape=(3, 3))
            # an enclosing primitive gets the objects' shell width by default (not 1e-3 of the
            # scene radius): walks that reach it would otherwise spend several extra steps, each
            # with exact cloud queries, closing in on a 0.2 mm shell far from the object
            # (measured: 17.4 -> 13.5 steps per walk on a banana in a sphere of twice its radius)
            e_prim = epsilon if (epsilon is not None or not enc or not cloud_eps) else max(cloud_eps)
            scene.add(prim, payload, kind="rotation", epsilon=e_prim,
                      name=f"{'enclosing' if enc else 'primitive'}{j}:{type(prim).__name__}")
            self._kinds.append(("primitive", prim, enc))
        self.scene = scene
        self.wos = WalkOnSpheres(scene, backend=backend)
        self.enclosing = enclosing
        r = self.wos.radius if np.isfinite(self.wos.radius) else self._finite_scale()
        self.max_distance = 100.0 * r if max_distance is None else check_positive(max_distance, "max_distance")

    @staticmethod
    def _exact_mesh(field):
        """The field's Mesh when its points are the mesh's vertices (no piece dropped), else None."""
        g = field.geometry
        if not (hasattr(g, "faces") and callable(getattr(g, "closest_point", None))):
            return None
        V = np.asarray(g.vertices)
        if V.shape != field.cloud.points.shape or not np.array_equal(V, field.cloud.points):
            return None
        return g

    def _walk_samples(self, bi: int, m: np.ndarray, sidx: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Sample (vertex) index per walk ``(Q, W)`` for the walks ``m`` that ended on field
        boundary ``bi``: the walker's nearest sample for clouds; for an exact mesh, the vertex of
        the closest point's triangle with the largest barycentric weight."""
        b = self.scene.boundaries[bi]
        if b.kind == "cloud":
            return np.where(m, sidx, 0)
        from ..spatial import closest_points_on_triangles

        j = np.zeros(m.shape, dtype=np.int64)
        p = pos[m]
        _, _, face = b.shape.closest_point(p)
        tri = np.asarray(b.shape.faces)[face]
        V = np.asarray(b.shape.vertices)
        _, _, w = closest_points_on_triangles(p, V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
        j[m] = tri[np.arange(tri.shape[0]), np.argmax(w, axis=1)]
        return j

    def _finite_scale(self) -> float:
        pts = [f.cloud.points for f in self.fields]
        for prim, _, _ in self.primitives:
            if prim.bounded:
                c, r = prim.bounding_sphere()
                pts.append(np.vstack([c - r, c + r]))
        if not pts:
            return 1.0
        P = np.vstack(pts)
        return float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) / 2 or 1.0

    def __repr__(self) -> str:
        return f"FieldScene({len(self.fields)} field(s), {len(self.primitives)} primitive(s), {self.wos!r})"

    # ------------------------------------------------------------------ distances
    def signed_distance(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ``(Q,)`` [m] to the nearest object surface and the index of that
        boundary ``(Q,)`` (fields first, then primitives; enclosing primitives skipped).

        Primitives: their exact signed distance. Point clouds: the distance to the *surface*
        near the nearest sample ``p`` (normal ``n``), not to the sample itself (which is up to
        about ``h / 2`` off even for a point on the surface), measured from ``p``'s anchor on
        the quadric fitted to its neighbours (:func:`~heatfields.fields.openscan.surface_anchors`,
        which averages the noise of a scan): with ``s = (x - p) . n`` and the
        lateral offset ``l = |x - p - s n|``, ``d = sign(s) sqrt(s^2 + max(l - h, 0)^2)`` --
        the point-to-plane distance within one spacing ``h`` of the sample, the distance to
        the sample beyond. Past the open rim of a partial scan (nearest sample on the
        boundary, query beyond it along the outward rim direction) the distance is unsigned
        (> 0): there the normal's sign is meaningless (:mod:`heatfields.fields.openscan`)."""
        X = as_points(x, "query points")
        best = np.full(X.shape[0], np.inf)
        which = np.full(X.shape[0], -1, dtype=np.int64)
        for bi, kind in enumerate(self._kinds):
            if kind[0] == "field":
                cl = kind[1].cloud
                _, i = cl.tree.query(X, k=1)  # small batches go to scipy (spatial.SMALL_BATCH)
                i = np.atleast_1d(i)
                rim, _, anchor = self._open_data(bi)
                # from the local plane fit, unsigned past the open rim (heatfields.fields.openscan)
                sd, _ = open_signed_distance(X - anchor[i], cl.normals[i], rim[i], cl.h)
            else:
                if kind[2]:
                    continue
                sd = kind[1].signed_distance(X)
            closer = np.abs(sd) < np.abs(best)
            best = np.where(closer, sd, best)
            which = np.where(closer, bi, which)
        if np.all(which < 0):
            best = np.full(X.shape[0], np.nan)
        return best, which

    def open_data(self, bi: int):
        """(rim directions (N, 3), progress gradient (N, 3) or None, surface anchors (N, 3)) of
        field boundary ``bi`` (:mod:`heatfields.fields.openscan`), built once."""
        return self._open_data(bi)

    def compiled_query(self, n_walks: int = 256, **kwargs):
        """The :class:`~heatfields.fields.fastquery.CompiledQuery` of this scene for ``n_walks``
        walks (built on the first call with these arguments, then cached): one-point queries in
        one compiled call, for control loops. Scenes of point-cloud fields only."""
        from .fastquery import CompiledQuery

        key = (int(n_walks), tuple(sorted(kwargs.items())))
        cache = self.__dict__.setdefault("_compiled", {})
        if key not in cache:
            cache[key] = CompiledQuery(self, n_walks, **kwargs)
        return cache[key]

    def _open_data(self, bi: int):
        """(rim directions (N, 3), progress gradient (N, 3) or None, surface anchors (N, 3)) of
        field boundary ``bi``, built on first use (:mod:`heatfields.fields.openscan`)."""
        cache = self.__dict__.setdefault("_open_cache", {})
        if bi not in cache:
            f = self._kinds[bi][1]
            cache[bi] = (rim_directions(f.cloud), None if f.keypoints is None else progress_gradient(f),
                         surface_anchors(f.cloud))
        return cache[bi]

    # ------------------------------------------------------------------ queries
    def _check_queries(self, X: np.ndarray) -> None:
        c = self.wos.center
        rho = np.linalg.norm(X - c, axis=1)
        raise_first(rho > self.max_distance, lambda i, n: InputError(
            f"{n} query point(s) are far outside the scene (e.g. {X[i].tolist()} is {rho[i]:.4g} m from its "
            f"centre; max_distance = {self.max_distance:.4g} m, scene radius {self.wos.radius:.4g} m). Check units "
            "(metres) and frames, or pass a larger max_distance"
        ))
        if self.enclosing is not None:
            prim = self.enclosing if not isinstance(self.enclosing, tuple) else self.enclosing[0]
            raise_first(prim.signed_distance(X) > 0, lambda i, n: InputError(
                f"{n} query point(s) lie outside the enclosing {type(prim).__name__} (e.g. {X[i].tolist()}); "
                "the workspace ends there"
            ))

    def query(self, x, n_walks: int = 256, rng=None, *, inside: str = "allow", min_terminated: int = 8,
              max_walks: int | None = None) -> FieldQuery:
        """Frames, distances and progress at query points ``x`` ``(Q, 3)`` [m].

        Args:
            n_walks: walks per query (256 as in Table B.3).
            rng: seed or Generator (each call draws one seed from it).
            inside: "allow" (answer and flag queries inside an object) or "raise"
                (:class:`GeometryError`).
            min_terminated: queries with fewer terminated walks (most walks escaped to
                infinity: far queries) get more walks, ``n_walks`` at a time, up to
                ``max_walks`` (default ``64 n_walks``).
        """
        X = as_points(x, "query points")
        W = check_int(n_walks, "n_walks", minimum=1)
        if inside not in ("allow", "raise"):
            raise InputError(f"inside must be 'allow' or 'raise', got {inside!r}")
        min_term = check_int(min_terminated, "min_terminated", minimum=1)
        max_w = 64 * W if max_walks is None else check_int(max_walks, "max_walks", minimum=W)
        self._check_queries(X)
        sd, which = self.signed_distance(X)
        eps = self.wos.epsilon
        is_inside = np.zeros(X.shape[0], dtype=bool)
        ok = which >= 0
        is_inside[ok] = sd[ok] < -eps[which[ok]]
        if inside == "raise":
            raise_first(is_inside, lambda i, n: GeometryError(
                f"{n} query point(s) lie inside an object (e.g. {X[i].tolist()}, signed distance "
                f"{sd[i]:.4g} m); pass inside='allow' to evaluate the interior Laplace problem there"
            ))
        gen = as_rng(rng)
        walks = self._walk(X, W, gen)
        n_term = (walks["status"] == TERMINATED).sum(axis=1)
        total = W
        while np.any(n_term < min_term) and total < max_w:
            need = np.flatnonzero(n_term < min_term)
            extra = self._walk(X[need], W, gen)
            for key in walks:
                pad = np.zeros((X.shape[0], W) + walks[key].shape[2:], dtype=walks[key].dtype)
                if key == "status":
                    pad[:] = _FILLER  # rows that needed no more walks: filler, counted nowhere
                    pad[need] = extra[key]
                else:
                    pad[need] = extra[key]
                walks[key] = np.concatenate([walks[key], pad], axis=1)
            total += W
            n_term = (walks["status"] == TERMINATED).sum(axis=1)
        if np.any(n_term == 0):
            i = int(np.flatnonzero(n_term == 0)[0])
            raise GeometryError(
                f"no walk from {X[i].tolist()} reached a surface in {total} walks; the point is too far from the scene"
            )
        out = self._aggregate(X, walks, sd, is_inside)
        out.surface_progress = self._surface_progress(X, which)
        out.rim_direction, out.past_rim = self._rim_info(X, which)
        return out

    def _rim_info(self, X, which) -> tuple[np.ndarray, np.ndarray]:
        """Outward rim direction ``(Q, 3)`` of each query's nearest sample (zero off the rim)
        and whether the query lies past it ``(Q,)``."""
        rim = np.zeros_like(X)
        past = np.zeros(X.shape[0], dtype=bool)
        for bi, kind in enumerate(self._kinds):
            m = which == bi
            if kind[0] != "field" or not np.any(m):
                continue
            cl = kind[1].cloud
            tree = cl.tree  # one small-batch policy: spatial.KDTree sends small batches to scipy
            _, i = tree.query(X[m], k=1)
            i = np.atleast_1d(i)
            b = self._open_data(bi)[0][i]
            rim[m] = b
            _, past[m] = open_signed_distance(X[m] - self._open_data(bi)[2][i], cl.normals[i], b, cl.h)
        return rim, past

    def _surface_progress(self, X, which) -> np.ndarray:
        out = np.full(X.shape[0], np.nan)
        for bi, kind in enumerate(self._kinds):
            m = which == bi
            if kind[0] != "field" or not np.any(m) or kind[1].keypoints is None:
                continue
            cl = kind[1].cloud
            _, i = cl.tree.query(X[m], k=1)
            i = np.atleast_1d(i)
            # extrapolated along the surface gradient: smooth, and moving on past an open rim
            out[m] = extrapolated_progress(kind[1].progress[i], self._open_data(bi)[1][i], X[m] - cl.points[i],
                                           cl.normals[i])
        return out

    def _walk(self, X, W, gen) -> dict:
        """Per-walk arrays ``(Q, W)`` (status, boundary, sample, position) for queries ``X``.

        Uses the solver's raw walker when it exposes one (so the rotation mean is computed
        once, here, together with the distance and progress), else
        ``estimate(..., return_walks=True)``. Batches of at most ``_SERIAL_WALKERS`` walkers
        run on one numba thread (see :class:`numba_threads`)."""
        with numba_threads(1 if X.shape[0] * W <= _SERIAL_WALKERS else None):
            return self._walk_raw(X, W, gen)

    def _walk_raw(self, X, W, gen) -> dict:
        raw = self.wos.walk
        if X.shape[0] * W <= (1 << 20):
            seed = int(gen.integers(0, 2**63 - 1))
            st, steps, tb, ti, tp = raw(X, W, seed, 0)
            Q = X.shape[0]
            return {"status": st.reshape(Q, W), "steps": steps.reshape(Q, W), "boundary": tb.reshape(Q, W),
                    "sample": ti.reshape(Q, W), "position": tp.reshape(Q, W, 3)}
        res = self.wos.estimate(X, n_walks=W, rng=gen, return_walks=True)
        walks: Any = res.walks  # set when return_walks=True
        return dict(walks)

    def _aggregate(self, X, walks, sd, is_inside) -> FieldQuery:
        from scipy.spatial.transform import Rotation

        from ..lie.quaternion import markley_mean

        status, tb, sidx, pos = walks["status"], walks["boundary"], walks["sample"], walks["position"]
        Q, W = status.shape
        term = status == TERMINATED
        quats = np.zeros((Q, W, 4))
        quats[..., 3] = 1.0
        foot = np.zeros((Q, W, 3))
        nrm = np.zeros((Q, W, 3))
        prog = np.zeros((Q, W))
        has_prog = np.zeros((Q, W), dtype=bool)
        B = len(self._kinds)
        frac = np.zeros((Q, B))
        for bi, kind in enumerate(self._kinds):
            m = term & (tb == bi)
            if not np.any(m):
                continue
            frac[:, bi] = m.sum(axis=1)
            b = self.scene.boundaries[bi]
            if kind[0] == "field":
                f = kind[1]
                # gather over all walks, then keep this boundary's (faster than boolean writes)
                j = self._walk_samples(bi, m, sidx, pos)
                m3 = m[..., None]
                quats = np.where(m3, b.data[j], quats)
                foot = np.where(m3, f.cloud.points[j] if b.kind == "cloud" else pos, foot)
                nrm = np.where(m3, f.cloud.normals[j], nrm)
                if f.keypoints is not None:
                    prog = np.where(m, f.progress[j], prog)
                    has_prog |= m
            else:
                prim = kind[1]
                p = pos[m]
                quats[m] = self._primitive_quats(bi, p)
                cp, _ = prim.closest_point(p)
                foot[m] = cp
                nrm[m] = prim.normal(p)
        n_term = term.sum(axis=1)
        frac /= np.maximum(n_term, 1)[:, None]
        # boundary data are unit quaternions and the weights 0/1 with >= 1 terminated walk per
        # query (topped up above), so the validated path's checks cannot fail here
        mm = markley_mean(quats, term.astype(np.float64), check=False)
        frames = Rotation.from_quat(mm.quaternion).as_matrix()
        n_cap = int((status == CAPPED).sum())
        if n_cap:
            import warnings

            from ..errors import HeatfieldsWarning

            warnings.warn(f"{n_cap} walks hit the solver's max_steps cap and were left out of the averages",
                          HeatfieldsWarning, stacklevel=3)
        # smoothed distance: signed distance to the exit points' tangent planes, measured along
        # the mean of their normal and the local z-axis (exact for a plane)
        zx = frames[:, :, 2]
        sdist = np.einsum("qwj,qwj->qw", X[:, None, :] - foot, 0.5 * (nrm + zx[:, None, :]))
        smoothed = np.where(term, sdist, 0.0).sum(axis=1) / n_term
        npg = (term & has_prog).sum(axis=1)
        progress = np.where(npg > 0, np.where(term & has_prog, prog, 0.0).sum(axis=1) / np.maximum(npg, 1), np.nan)
        if np.any(npg == 0) and self.fields:
            miss = np.flatnonzero(npg == 0)
            f0 = next((f for f in self.fields if f.keypoints is not None), None)
            if f0 is not None:
                _, i = f0.cloud.nearest(X[miss])
                progress[miss] = f0.progress[i]
        se = 2.0 * np.sqrt(np.maximum(1.0 - mm.concentration, 0.0) / n_term)
        return FieldQuery(
            frames=frames,
            distance=sd,
            smoothed_distance=smoothed,
            progress=progress,
            surface_progress=np.full(X.shape[0], np.nan),
            inside=is_inside,
            angular_stderr=se,
            n_terminated=n_term,
            n_escaped=(status == ESCAPED).sum(axis=1),
            concentration=mm.concentration,
            boundary_fraction=frac,
        )

    def _primitive_quats(self, bi: int, pos: np.ndarray) -> np.ndarray:
        """Unit quaternions ``(M, 4)`` of the frames of primitive boundary ``bi`` for walks
        that ended at ``pos`` ``(M, 3)``."""
        from ..lie.quaternion import quat_from_matrix

        b = self.scene.boundaries[bi]
        prim = b.shape
        if b.data_mode == "frames":
            R = prim.frame_at(pos)
        elif b.data_mode == "constant":
            return np.broadcast_to(b.data, (pos.shape[0], 4))
        else:
            R = np.asarray(b.data(prim.closest_point(pos)[0]), dtype=np.float64)
        return quat_from_matrix(R)

    def frames(self, x, n_walks: int = 256, rng=None, **kwargs) -> np.ndarray:
        """``(Q, 3, 3)`` workspace frames at ``x`` ``(Q, 3)`` [m] (see :meth:`query`)."""
        return self.query(x, n_walks=n_walks, rng=rng, **kwargs).frames

    def column_means(self, x, n_walks: int = 256, rng=None) -> np.ndarray:
        """``(Q, 3, 3)`` WoS averages of the boundary frames' *columns*, each column diffused
        independently as a vector field (Eq. B.10; no normalisation), from the same kind of
        walks as :meth:`query`. Feed them to :func:`~heatfields.fields.vector_diffusion_frames`
        for the orthonormalised vector-diffusion alternative of Table B.1."""
        X = as_points(x, "query points")
        walks = self._walk(X, check_int(n_walks, "n_walks", minimum=1), as_rng(rng))
        from ..lie.quaternion import quat_to_matrix

        status, tb, sidx, pos = walks["status"], walks["boundary"], walks["sample"], walks["position"]
        term = status == TERMINATED
        Q, W = status.shape
        mats = np.zeros((Q, W, 3, 3))
        for bi, kind in enumerate(self._kinds):
            m = term & (tb == bi)
            if not np.any(m):
                continue
            if kind[0] == "field":
                mats[m] = kind[1].surface_frames[self._walk_samples(bi, m, sidx, pos)[m]]
            else:
                mats[m] = quat_to_matrix(self._primitive_quats(bi, pos[m]))
        n = np.maximum(term.sum(axis=1), 1)
        return mats.sum(axis=1) / n[:, None, None]
