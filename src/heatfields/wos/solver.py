r"""Walk on Spheres for Laplace's equation with Dirichlet data on a :class:`~heatfields.wos.Scene`
(thesis Sec. 6.2.3, Eq. 6.4-6.6).

For ``Delta u = 0`` in the free space around the boundaries, ``u = g`` on them (and
``u -> u_inf`` at infinity when the free space is unbounded), the mean-value property gives
``u(x) = E[u(X)]`` for ``X`` uniform on any sphere about ``x`` inside the domain. A walk starts
at the query, jumps to a uniform point on the largest sphere that cannot cross a boundary, and
repeats until it is within ``epsilon`` of a boundary, where it takes the boundary value; the
average over walks estimates ``u(x)``.

What each step uses, per boundary:

* Point cloud: ``r = d_s - delta`` with ``d_s`` the distance to the nearest sample and
  ``delta`` the covering radius (:mod:`heatfields.wos.covering`): the underlying surface is at
  least that far. The walk terminates when ``d_s < epsilon`` (default ``2 h``, as in Table
  B.3) and takes the data of that nearest sample. ``delta`` must be below ``epsilon``; an
  estimate above ``0.75 epsilon`` is clipped to it with a warning.
* Primitive, mesh or any object with ``closest_point``: the exact distance; the default
  ``epsilon`` is ``1e-3`` times the scene radius; the walk takes the data at the closest point.

Unbiasedness (beyond the ``O(epsilon)`` shell): there is no small step cap and no running
minimum radius. Every walk either terminates in a shell or **escapes**: the scene is enclosed
in a ball ``B(c, a)``; a walker that leaves it at distance ``rho > a`` returns with
probability ``a / rho`` to a point drawn exactly from the exterior harmonic measure
(:mod:`heatfields.wos.exterior`), else it escapes to infinity. An escaped walk contributes
``value_at_infinity`` (0 by default) to scalar and vector estimates, and is excluded from the
rotation average (and counted). Scenes with an unbounded boundary (a :class:`Plane`) have no
ball: walks cannot escape, and a plane absorbs every walk eventually. A large safety cap
``max_steps`` (default 100000 moves) is counted in ``n_capped`` and warned about, never
silently dropped.

Rotation data are averaged with the weighted Markley mean (Eq. 6.4-6.6):
``S = sum_walks q q^T`` over terminated walks, ``q_bar`` = its leading eigenvector
(:func:`heatfields.lie.quaternion.markley_mean`).

Two backends trace the same walks (same random numbers, :mod:`heatfields.wos._rng`): a numba
kernel, parallel over walkers, with its own k-d trees for point clouds, and a vectorised numpy
path (one batched k-d tree query per step over all live walkers), which also serves meshes and
duck-typed boundaries.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._numba import HAVE_NUMBA
from .._validation import as_finite_array, as_points, as_rng, check_int, check_positive
from ..errors import HeatfieldsWarning, InputError
from ._kernels import CAPPED, ESCAPED, TERMINATED
from .covering import cloud_forest, estimate_covering_radius
from .scene import Scene, _to_quaternions

__all__ = ["WalkOnSpheres", "WoSResult"]

_CHUNK_WALKERS = 1 << 20
COVERING_CLIP = 0.75  # covering radius is clipped to this fraction of epsilon


@dataclass
class WoSResult:
    """Estimates at ``Q`` query points and the statistics of their walks.

    Attributes:
        value: ``(Q,)`` scalar, ``(Q, d)`` vector or ``(Q, 3, 3)`` rotation-matrix estimates
            (NaN where no walk could contribute).
        stderr: standard error of ``value``: ``(Q,)`` / ``(Q, d)`` (sample standard deviation
            of the walks' values over ``sqrt(n_used)``); for rotations ``(Q,)`` an angular
            standard error [rad], ``2 sqrt((1 - lambda) / n_terminated)`` with ``lambda`` the
            Markley concentration (``1 - lambda`` = mean ``sin^2`` of half the angle to the
            mean).
        kind: "scalar", "vector" or "rotation".
        n_walks: walks per query.
        n_terminated, n_escaped, n_capped: ``(Q,)`` counts; they add up to ``n_walks``.
        mean_steps: ``(Q,)`` mean moves per walk (sphere steps plus exterior jumps).
        steps_terminated, steps_escaped: mean moves of the terminated / escaped walks (all
            queries together; NaN if none).
        quaternion: ``(Q, 4)`` mean unit quaternions (x, y, z, w), rotations only.
        concentration: ``(Q,)`` Markley ``lambda_max / n_terminated``, rotations only.
        walks: per-walk arrays ``(Q, n_walks)`` (``status``, ``steps``, ``boundary``,
            ``sample``, ``position``) when ``estimate(..., return_walks=True)``.
    """

    value: np.ndarray
    stderr: np.ndarray
    kind: str
    n_walks: int
    n_terminated: np.ndarray
    n_escaped: np.ndarray
    n_capped: np.ndarray
    mean_steps: np.ndarray
    steps_terminated: float
    steps_escaped: float
    quaternion: np.ndarray | None = None
    concentration: np.ndarray | None = None
    walks: dict | None = field(default=None, repr=False)

    @property
    def n_used(self) -> np.ndarray:
        """Walks entering scalar/vector averages (terminated + escaped), ``(Q,)``."""
        return self.n_terminated + self.n_escaped

    @property
    def fraction_terminated(self) -> float:
        return float(self.n_terminated.sum() / (self.n_walks * self.n_terminated.size))

    @property
    def fraction_escaped(self) -> float:
        return float(self.n_escaped.sum() / (self.n_walks * self.n_escaped.size))

    @property
    def fraction_capped(self) -> float:
        return float(self.n_capped.sum() / (self.n_walks * self.n_capped.size))

    @property
    def direction(self) -> np.ndarray:
        """Unit vectors ``value / |value|`` (vector data only), ``(Q, d)``."""
        if self.kind != "vector":
            raise InputError(f"direction is defined for vector data, this result holds {self.kind} data")
        n = np.linalg.norm(self.value, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.value / n

    def summary(self) -> dict:
        """Walk statistics over all queries, as plain numbers."""
        return {
            "n_queries": int(self.n_terminated.size),
            "n_walks": int(self.n_walks),
            "fraction_terminated": self.fraction_terminated,
            "fraction_escaped": self.fraction_escaped,
            "fraction_capped": self.fraction_capped,
            "mean_steps": float(self.mean_steps.mean()),
            "steps_terminated": self.steps_terminated,
            "steps_escaped": self.steps_escaped,
        }


class WalkOnSpheres:
    """Walk-on-Spheres solver over a :class:`Scene` (module doc for the method).

    Args:
        scene: the boundaries and their Dirichlet data (at least one boundary).
        epsilon: shell width [m] for every boundary that was added without its own
            ``epsilon``; default 2 h for point clouds, 1e-3 x scene radius otherwise.
        max_steps: safety cap on moves per walk; capped walks are counted, excluded and
            warned about (raise it if that happens).
        backend: "auto" (numba when installed and every boundary is a point cloud, a
            primitive or a mesh), "numba" or "numpy".
        value_at_infinity: scalar or ``(d,)`` value of escaped walks (default 0).
        center, radius: enclosing ball [m] (default: the centre of the bounding box of the
            geometry and the smallest radius about it that contains every boundary and its
            epsilon-shell). A given ball must contain them.
        leafsize: leaf size of the compiled k-d trees.
        grid: far-field grid of lower bounds of the step radius (``"auto"``: on for bounded
            scenes with a point cloud, mesh or other non-analytic boundary; True / False).
            Nodes every ``max(min cloud epsilon, 2a / (grid_max - 1))`` over the ball's cube
            store the exact safe radius ``s(n) = min_b (d_b(n) - delta_b)``; since ``s`` is
            1-Lipschitz, ``s(x) >= max over the 8 cell corners of s(n_k) - |x - n_k|``. When
            that bound is at least ``t_far = far_factor x max_b(epsilon_b - delta_b)`` it is the
            step radius and no boundary is queried: then ``d_b >= s(x) + delta_b >= epsilon_b`` for
            every boundary, so no shell is within reach (the bound used to be ``max(epsilon)``,
            one covering radius more than needed: on a 12k banana it costs 1.9 more exact queries
            per walk for 1.4 fewer moves); otherwise the exact queries run. Steps stay exact WoS steps (a valid, slightly smaller sphere), so the
            estimator is unchanged.
        far_factor: see ``grid`` (>= 1; 1 skips the most queries, measured fastest).
        grid_max: nodes per axis at most (memory and setup time grow as its cube).
        surface_fit: point clouds: near the samples, measure the distance to local surface
            fits and end walks in a thin shell on them (:mod:`heatfields.wos.surface_fit`),
            which removes most of the ``O(epsilon)`` shell bias; False keeps the sample shell.
        fit_epsilon: shell width [m] on the fitted surfaces for clouds added without their own
            (default ``0.1 h`` per cloud).
        neighbours: compiled walker: near a cloud, the nearest sample is first sought in the
            ``neighbours`` nearest samples of the previous one (:func:`heatfields.spatial.knn_nearest`,
            exact when its certificate holds, else the k-d forest is searched as before), about
            3x cheaper than a k-d search for walkers in the epsilon-shell; 0 turns it off. Same
            nearest samples, so the same walks.

    Setup (k-d trees, covering radii, the ball, the grid) happens here; :meth:`estimate` is
    the cheap, batched query. Attributes: ``epsilon`` and ``covering_radius`` ``(B,)`` [m]
    per boundary (scene order), ``covering_estimate`` (the unclipped estimates or None),
    ``center``, ``radius`` (the ball; ``radius = inf`` and ``bounded = False`` for scenes
    with a Plane), ``backend``.
    """

    def __init__(self, scene: Scene, epsilon: float | None = None, *, max_steps: int = 100_000,
                 backend: str = "auto", value_at_infinity=None, center=None, radius: float | None = None,
                 leafsize: int = 32, grid="auto", far_factor: float = 1.0, grid_max: int = 48,
                 surface_fit: bool = True, fit_epsilon: float | None = None, neighbours: int = 31):
        if not isinstance(scene, Scene):
            raise InputError(f"scene must be a heatfields.wos.Scene, got {type(scene).__name__}")
        if len(scene) == 0:
            raise InputError("the scene is empty; add at least one boundary with scene.add(shape, data)")
        self.scene = scene
        self.boundaries = list(scene.boundaries)
        self.kind = scene.value_kind
        self.value_shape: Any = scene.value_shape  # set once the scene has data
        self.max_steps = check_int(max_steps, "max_steps", minimum=1)
        self.leafsize = check_int(leafsize, "leafsize", minimum=1)
        self.far_factor = check_positive(far_factor, "far_factor")
        if self.far_factor < 1.0:
            raise InputError(
                f"far_factor must be >= 1 (the grid may only skip queries outside every shell), got {far_factor}"
            )
        self.grid_max = check_int(grid_max, "grid_max", minimum=3, maximum=512)
        self.neighbours = check_int(neighbours, "neighbours", minimum=0)
        if grid not in ("auto", True, False):
            raise InputError(f"grid must be 'auto', True or False, got {grid!r}")
        if backend not in ("auto", "numba", "numpy"):
            raise InputError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        has_generic = any(b.kind == "generic" and not _is_mesh(b) for b in self.boundaries)
        if backend == "numba" and has_generic:
            names = [b.name for b in self.boundaries if b.kind == "generic" and not _is_mesh(b)]
            raise InputError(f"backend='numba' supports point clouds, primitives and meshes only; {names} need "
                             "backend='numpy'")
        if backend == "auto":
            backend = "numba" if (HAVE_NUMBA and not has_generic) else "numpy"
        self.backend = backend
        gen_eps = None if epsilon is None else check_positive(epsilon, "epsilon")

        # ------------------------------------------------------------ value at infinity
        if self.kind == "rotation":
            if value_at_infinity is not None:
                raise InputError("value_at_infinity does not apply to rotation data (escaped walks are excluded)")
            self.value_at_infinity = None
        else:
            v = as_finite_array(0.0 if value_at_infinity is None else value_at_infinity, "value_at_infinity")
            if v.ndim == 0:
                vshape: Any = self.value_shape  # scalar or vector data: a tuple
                v = np.full(vshape, float(v))
            if v.shape != self.value_shape:
                raise InputError(f"value_at_infinity must be a number or have shape {self.value_shape}, got {v.shape}")
            self.value_at_infinity = v

        # ------------------------------------------------------------ enclosing ball
        # "known" boundaries can be bounded from their geometry; a Plane makes the scene
        # unbounded (no ball); a duck-typed boundary without points needs a given ball.
        known = [b for b in self.boundaries if np.isfinite(b.bounding_radius_about(np.zeros(3)))]
        has_plane = any(b.kind == "primitive" and not b.shape.bounded for b in self.boundaries)
        unknown = [b for b in self.boundaries if b.kind == "generic" and "points" not in b.extra]
        if unknown and not has_plane and (center is None or radius is None):
            raise InputError(
                f"boundary {unknown[0].name} has no vertices/points to bound it; pass center= and radius= of a ball "
                "that contains every boundary"
            )
        self.bounded = not has_plane
        c: Any
        if center is not None:
            c = as_finite_array(center, "center", shape=(3,))
        elif known:
            pts = np.concatenate([b.bounding_points() for b in known])
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        else:
            c = None  # unbounded: no enclosing ball
        if c is not None and known:
            scale = max(b.bounding_radius_about(c) for b in known)
        elif radius is not None:
            scale = check_positive(radius, "radius")
        else:
            scale = None
        # ------------------------------------------------------------ epsilons and covering radii
        eps = []
        delta = []
        self.covering_estimate = []
        for b in self.boundaries:
            e = b.epsilon if b.epsilon is not None else gen_eps
            if e is None:
                if b.kind == "cloud":
                    e = 2.0 * b.shape.h
                elif scale is not None and scale > 0:
                    e = 1e-3 * scale
                else:
                    raise InputError(
                        f"cannot choose a default epsilon for boundary {b.name} (no bounded geometry gives a length "
                        "scale); pass epsilon="
                    )
            dl = 0.0
            est = None
            if b.kind == "cloud":
                if b.covering_radius == "auto":
                    est = estimate_covering_radius(b.shape)
                    dl = est
                else:
                    dl = float(b.covering_radius)
                if dl >= COVERING_CLIP * e:
                    if b.covering_radius != "auto" and dl >= e:
                        raise InputError(
                            f"boundary {b.name}: covering_radius {dl:.4g} m must be below epsilon {e:.4g} m (steps "
                            "would have zero radius); pass a larger epsilon or a smaller covering_radius"
                        )
                    if b.covering_radius == "auto":
                        warnings.warn(
                            f"boundary {b.name}: the sampling leaves gaps of radius ~{dl:.3g} m (estimated covering "
                            f"radius, {dl / b.shape.h:.2f} h) that reach epsilon = {e:.3g} m; the covering radius is "
                            f"clipped to {COVERING_CLIP} epsilon, so walkers may pass through the widest gaps. Pass "
                            "a larger epsilon (or covering_radius=) to avoid it",
                            HeatfieldsWarning,
                            stacklevel=2,
                        )
                        dl = COVERING_CLIP * e
            eps.append(float(e))
            delta.append(float(dl))
            self.covering_estimate.append(est)
        self.epsilon = np.asarray(eps)
        self.covering_radius = np.asarray(delta)
        self.surface_fits = self._surface_fits(bool(surface_fit), fit_epsilon)
        if self.bounded:
            known_ids = {id(b) for b in known}
            need = max((b.bounding_radius_about(c) + e for b, e in zip(self.boundaries, eps) if id(b) in known_ids),
                       default=0.0)
            if radius is not None:
                a = check_positive(radius, "radius")
                if a < need * (1 - 1e-12):
                    raise InputError(
                        f"radius {a:.6g} m does not contain the scene: it needs at least {need:.6g} m about centre "
                        f"{np.asarray(c).tolist()} (geometry plus epsilon-shells)"
                    )
            else:
                a = need * (1.0 + 1e-9)
            self.center = np.asarray(c, dtype=np.float64)
            self.radius = float(a)
        else:
            self.center = np.zeros(3) if c is None else np.asarray(c, dtype=np.float64)
            self.radius = np.inf

        # ------------------------------------------------------------ far-field grid
        self._kernel = None
        expensive = any(b.kind != "primitive" for b in self.boundaries)
        self.use_grid = bool(self.bounded and (grid is True or (grid == "auto" and expensive)))
        self.t_far = self.far_factor * float(np.max(self.epsilon - self.covering_radius))
        self._grid = None
        if self.backend == "numba":
            self._kernel_plan()  # the compiled path's k-d trees, built now rather than at the first query
        if self.use_grid:
            self._grid = self._build_grid()

    # ------------------------------------------------------------------ setup helpers
    def __repr__(self) -> str:
        ball = f"ball c={np.round(self.center, 6).tolist()} a={self.radius:.4g}" if self.bounded else "unbounded"
        return (f"WalkOnSpheres({len(self.boundaries)} boundaries, {self.kind}, backend={self.backend}, "
                f"epsilon={np.round(self.epsilon, 6).tolist()}, {ball})")

    def _surface_fits(self, on: bool, fit_epsilon):
        """Per boundary: a :class:`~heatfields.wos.surface_fit.SurfaceFit` (clouds with a
        covering radius > 0, when ``on``) or None."""
        from .surface_fit import fit_local_surfaces

        fe = None if fit_epsilon is None else check_positive(fit_epsilon, "fit_epsilon")
        out: list = []
        for b, dl in zip(self.boundaries, self.covering_radius):
            if not on or b.kind != "cloud" or dl <= 0:
                out.append(None)
                continue
            e = b.fit_epsilon if b.fit_epsilon is not None else (fe if fe is not None else 0.1 * b.shape.h)
            out.append(fit_local_surfaces(b.shape, patch=float(dl), epsilon_fit=e))
        return out

    def _fit_rows(self, i: int) -> np.ndarray:
        """``(N, 7)`` rows (normal, c0, c1, c2, reach) of boundary ``i``'s surface fit."""
        f = self.surface_fits[i]
        return np.ascontiguousarray(np.column_stack([f.normals, f.c0, f.c1, f.c2, f.reach]))

    def _kernel_plan(self):
        if self._kernel is None:
            from ..spatial import KDForest, neighbour_lists

            clouds = [i for i, b in enumerate(self.boundaries) if b.kind == "cloud"]
            prims = [i for i, b in enumerate(self.boundaries) if b.kind == "primitive"]
            meshes = [i for i, b in enumerate(self.boundaries) if _is_mesh(b)]
            if len(clouds) == 1 and hasattr(self.boundaries[clouds[0]].shape, "operator_cache"):
                forest = cloud_forest(self.boundaries[clouds[0]].shape, self.leafsize)  # shared with the covering probes
            else:
                forest = KDForest.build([self.boundaries[i].shape.points for i in clouds], leafsize=self.leafsize)
            p_code = np.array([self.boundaries[i].shape._code for i in prims], dtype=np.int64)
            p_params = np.zeros((len(prims), 16))
            for r, i in enumerate(prims):
                p_params[r] = self.boundaries[i].shape._numba_params()
            f_fit = np.zeros((forest.pts.shape[0], 7))
            c_patch = np.zeros(len(clouds))
            c_fine = np.zeros(len(clouds))
            off = 0
            for r, i in enumerate(clouds):
                n_i = self.boundaries[i].shape.n_points
                if self.surface_fits[i] is not None:
                    f_fit[off:off + n_i] = self._fit_rows(i)[forest.sample[off:off + n_i]]
                    c_patch[r] = self.surface_fits[i].patch
                    c_fine[r] = self.surface_fits[i].epsilon_fit
                off += n_i
            knn = neighbour_lists(forest, [self._neighbour_table(self.boundaries[i].shape) for i in clouds]) \
                if (clouds and self.neighbours > 1) else neighbour_lists(forest, [])
            self._kernel = {
                "knn": knn,
                "f_fit": np.ascontiguousarray(f_fit), "c_patch": c_patch, "c_fine": c_fine,
                "mesh": _mesh_arrays([self.boundaries[i].shape for i in meshes], self.epsilon[meshes]),
                "order": np.array(clouds + prims + meshes, dtype=np.int64),
                "forest": forest,
                "c_eps": self.epsilon[clouds].copy() if clouds else np.zeros(0),
                "c_delta": self.covering_radius[clouds].copy() if clouds else np.zeros(0),
                "p_code": p_code,
                "p_params": p_params,
                "p_eps": self.epsilon[prims].copy() if prims else np.zeros(0),
            }
        return self._kernel

    def _neighbour_table(self, cloud):
        """``(dist, idx)`` of the ``neighbours`` nearest samples of each sample of ``cloud`` (self
        first), from the cloud's shared neighbour table (:meth:`PointCloud.neighbours`)."""
        return cloud.neighbours(min(self.neighbours, cloud.n_points))

    def _build_grid(self):
        """Node grid of rigorous lower bounds of the safe step radius over the ball's cube."""
        a = self.radius
        cloud_eps = [e for b, e in zip(self.boundaries, self.epsilon) if b.kind != "primitive"]
        gs = max(min(cloud_eps) if cloud_eps else 0.0, 2.0 * a / (self.grid_max - 1))
        gn = int(np.ceil(2.0 * a / gs)) + 1
        go = self.center - a
        ax = np.arange(gn) * gs
        nodes = np.stack(np.meshgrid(go[0] + ax, go[1] + ax, go[2] + ax, indexing="ij"), axis=-1).reshape(-1, 3)
        rel = nodes - self.center
        inside = np.sqrt(np.einsum("ij,ij->i", rel, rel)) <= a + gs * np.sqrt(3.0)
        # node values: the safe radius min_b (d_b - delta_b) from exact distances (k-d tree for
        # clouds, analytic for primitives, closest_point otherwise). (An approximate search
        # would also give valid lower bounds and a faster setup, but its looser bounds cost
        # more steps than they save: measured.)
        G = np.full(nodes.shape[0], -np.inf)
        Ni = nodes[inside]
        r = np.full(Ni.shape[0], np.inf)
        forest = self._kernel_plan()["forest"] if self.backend == "numba" else None
        n_cloud = 0
        for f, dl, b in zip(self._dist_fns(), self.covering_radius, self.boundaries):
            if forest is not None and b.kind == "cloud":
                # the compiled forest, warm-started along grid rows (exact; 3-4x faster than batched
                # k-d tree queries of the nodes)
                np.minimum(r, forest.min_distance(Ni, [n_cloud]) - dl, out=r)
                n_cloud += 1
            else:
                n_cloud += b.kind == "cloud"
                np.minimum(r, f(Ni)[0] - dl, out=r)
        G[inside] = r
        G = np.ascontiguousarray(G, dtype=np.float64)
        G.setflags(write=False)
        return {"G": G, "go": np.ascontiguousarray(go, dtype=np.float64), "gs": float(gs), "gn": int(gn)}

    def _grid_args(self):
        if self._grid is None:  # a read-only dummy: the same argument types as a real grid (one compile)
            G = np.zeros(8)
            G.setflags(write=False)
            return False, G, np.zeros(3), 1.0, 2
        g = self._grid
        return True, g["G"], g["go"], g["gs"], g["gn"]

    def _dist_fns(self):
        fns = []
        for b in self.boundaries:
            if b.kind == "cloud":
                tree = b.shape.tree

                def f(X, tree=tree):
                    d, i = tree.query(X, k=1)
                    return np.asarray(d, dtype=np.float64), np.asarray(i, dtype=np.int64)
            elif b.kind == "primitive":
                shp = b.shape

                def f(X, shp=shp):
                    return np.abs(shp._closest_signed(X)[1]), None
            else:
                obj = b.shape

                def f(X, obj=obj):
                    out = obj.closest_point(X)
                    return np.asarray(out[1], dtype=np.float64).reshape(-1), None
            fns.append(f)
        return fns

    # ------------------------------------------------------------------ walking
    def walk(self, x, n_walks: int, seed: int, gid0: int = 0):
        """Raw walks, without the averaging of :meth:`estimate` (for callers that aggregate the
        walks themselves, e.g. together with other per-walk quantities).

        Args:
            x: ``(Q, 3)`` query points [m].
            n_walks: walks per query.
            seed: integer in ``[0, 2**63)``; walk ``w`` of query ``q`` uses the random stream of
                global id ``gid0 + q * n_walks + w`` (so results do not depend on batching).
            gid0: offset of the global walk ids.

        Returns:
            flat arrays over the ``Q * n_walks`` walks (query-major): ``status`` (int8:
            1 terminated, 2 escaped, 3 capped), ``steps`` (moves), ``boundary`` (scene index of
            the terminating boundary or -1), ``sample`` (nearest sample of a point cloud or -1),
            ``position`` ``(Q * n_walks, 3)`` where each walk ended.
        """
        X = as_points(x, "query points")
        W = check_int(n_walks, "n_walks", minimum=1)
        seed = check_int(seed, "seed", minimum=0, maximum=2**63 - 1)
        gid0 = check_int(gid0, "gid0", minimum=0)
        if any(b.solid for b in self.boundaries):
            self.scene.check_queries(X)
        return self._walk(X, W, seed, gid0)

    def kernel_args(self) -> tuple:
        """The compiled walker's scene arrays, in the order :func:`heatfields.wos.walk_range`
        takes them after ``nc1`` (``f_box ... max_steps``: k-d forest, shells and covering
        radii, primitives, surface fits, meshes, far-field grid, enclosing ball, step cap), for
        compiled callers that run walks themselves (the single-query path of
        :mod:`heatfields.fields.fastquery`). Boundary indices of the walks are in the kernel's
        order (:attr:`kernel_order`: clouds, then primitives, then meshes). numba backend only."""
        if self.backend != "numba":
            raise InputError(f"kernel_args needs the numba backend, this solver runs on {self.backend!r}")
        plan = self._kernel_plan()
        fo = plan["forest"]
        ug, G, go, gs, gn = self._grid_args()
        return (fo.box, fo.right, fo.start, fo.end, fo.roots, fo.pts, fo.sample,
                plan["c_eps"], plan["c_delta"], plan["p_code"], plan["p_params"], plan["p_eps"],
                plan["f_fit"], plan["c_patch"], plan["c_fine"], plan["mesh"], plan["knn"], ug, G, go, float(gs),
                np.int64(gn),
                float(self.t_far), bool(self.bounded), self.center, float(self.radius), np.int64(self.max_steps))

    @property
    def kernel_order(self) -> np.ndarray:
        """Scene index of each boundary in the compiled kernel's order (clouds, primitives, meshes)."""
        return self._kernel_plan()["order"]

    def _walk(self, x0, n_walks, seed, gid0):
        if self.backend == "numba":
            from ._kernels import walk_kernel

            plan = self._kernel_plan()
            fo = plan["forest"]
            total = x0.shape[0] * n_walks
            status = np.zeros(total, dtype=np.int8)
            steps = np.zeros(total, dtype=np.int32)
            tb = np.zeros(total, dtype=np.int32)
            tidx = np.zeros(total, dtype=np.int64)
            tpos = np.zeros((total, 3))
            ug, G, go, gs, gn = self._grid_args()
            walk_kernel(np.ascontiguousarray(x0), n_walks, np.uint64(seed), np.int64(gid0),
                        fo.box, fo.right, fo.start, fo.end, fo.roots, fo.pts, fo.sample,
                        plan["c_eps"], plan["c_delta"], plan["p_code"], plan["p_params"], plan["p_eps"],
                        plan["f_fit"], plan["c_patch"], plan["c_fine"], plan["mesh"], plan["knn"], ug, G, go, gs, gn,
                        self.t_far,
                        bool(self.bounded), self.center, float(self.radius), self.max_steps,
                        status, steps, tb, tidx, tpos)
            order = plan["order"]
            tb_scene = np.where(tb >= 0, order[np.maximum(tb, 0)], -1).astype(np.int32)
            return status, steps, tb_scene, tidx, tpos
        from ._numpy_path import walk_numpy

        return walk_numpy(x0, n_walks, seed, gid0, self._dist_fns(), self.epsilon, self.covering_radius,
                          bool(self.bounded), self.center, float(self.radius), self.max_steps,
                          self._grid_args(), self.t_far, fits=self._numpy_fits())

    def _numpy_fits(self):
        return [None if f is None else (np.asarray(b.shape.points), self._fit_rows(i), f.patch, f.epsilon_fit)
                for i, (b, f) in enumerate(zip(self.boundaries, self.surface_fits))]

    # ------------------------------------------------------------------ boundary values
    def _eval_callable(self, b, f, pts):
        try:
            v = np.asarray(f(pts), dtype=np.float64)
        except Exception as exc:
            raise InputError(f"boundary {b.name}: the data callable failed on {pts.shape[0]} points: {exc}") from exc
        want = (pts.shape[0],) + ((3, 3) if self.kind == "rotation" and v.shape[1:] == (3, 3) else self.value_shape)
        if v.shape != want:
            raise InputError(f"boundary {b.name}: the data callable returned shape {v.shape}, expected {want}")
        if not np.all(np.isfinite(v)):
            raise InputError(f"boundary {b.name}: the data callable returned NaN or infinite values")
        if self.kind == "rotation":
            v = _to_quaternions(v, f"boundary {b.name}")
        return v

    def _values(self, b, pos, sidx):
        """Boundary values for the walks that terminated on boundary ``b``: ``(values (M, K,
        *vshape), weights (M, K))`` with ``K = 1``, or ``K = 3`` barycentric contributions for a
        mesh with per-vertex data."""
        m = pos.shape[0]
        mode = b.data_mode
        one = np.ones((m, 1))
        if b.kind == "cloud":
            if mode == "array":
                v = b.data[sidx]
            else:
                fit = self.surface_fits[self.boundaries.index(b)]
                at = b.shape.points[sidx] if fit is None else fit.project(np.asarray(b.shape.points), sidx, pos)
                v = self._eval_callable(b, b.data, at)
            return v[:, None], one
        if b.kind == "primitive":
            if mode == "constant":
                v = np.broadcast_to(b.data, (m,) + b.data.shape)
            elif mode == "callable":
                v = self._eval_callable(b, b.data, b.shape.closest_point(pos)[0])
            elif mode == "normals":
                v = b.shape.normal(pos)
            else:  # frames
                v = _to_quaternions(b.shape.frame_at(pos), f"boundary {b.name}")
            return v[:, None], one
        out = b.shape.closest_point(pos)
        cp = np.asarray(out[0], dtype=np.float64).reshape(m, 3)
        if mode == "callable":
            return self._eval_callable(b, b.data, cp)[:, None], one
        P = b.extra["points"]
        if "faces" in b.extra and len(out) >= 3:
            face = np.asarray(out[2], dtype=np.int64).reshape(m)
            tri = b.extra["faces"][face]  # (m, 3)
            bary = _barycentric(cp, P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]])
            return b.data[tri], bary
        if "tree" not in b.extra:
            from ..spatial import KDTree

            b.extra["tree"] = KDTree(P)
        _, i = b.extra["tree"].query(cp, k=1)
        return b.data[np.asarray(i).reshape(m)][:, None], one

    # ------------------------------------------------------------------ public query
    def estimate(self, x, n_walks: int = 256, rng=None, *, return_walks: bool = False) -> WoSResult:
        """Estimate the harmonic extension of the boundary data at query points.

        Args:
            x: ``(Q, 3)`` query points [m] (or one ``(3,)`` point).
            n_walks: walks per query point (>= 1).
            rng: ``numpy.random.Generator`` or int seed: one 63-bit seed is drawn from it and
                every walk's random numbers derive from (seed, query index, walk index).
            return_walks: also return the per-walk arrays (``WoSResult.walks``).

        Returns:
            :class:`WoSResult`.

        Raises:
            InputError: NaN / infinite queries, ``n_walks < 1``.
            GeometryError: a query strictly inside a boundary added with ``solid=True``.
        """
        X = as_points(x, "query points")
        W = check_int(n_walks, "n_walks", minimum=1)
        gen = as_rng(rng)
        if any(b.solid for b in self.boundaries):
            self.scene.check_queries(X)
        seed = int(gen.integers(0, 2**63 - 1))
        Q = X.shape[0]
        chunk_q = max(1, _CHUNK_WALKERS // W)
        status = np.empty((Q, W), dtype=np.int8)
        steps = np.empty((Q, W), dtype=np.int32)
        tb = np.empty((Q, W), dtype=np.int32)
        tidx = np.empty((Q, W), dtype=np.int64)
        tpos = np.empty((Q, W, 3))
        for q0 in range(0, Q, chunk_q):
            q1 = min(Q, q0 + chunk_q)
            st, sp, b_, i_, p_ = self._walk(X[q0:q1], W, seed, q0 * W)
            status[q0:q1] = st.reshape(-1, W)
            steps[q0:q1] = sp.reshape(-1, W)
            tb[q0:q1] = b_.reshape(-1, W)
            tidx[q0:q1] = i_.reshape(-1, W)
            tpos[q0:q1] = p_.reshape(-1, W, 3)
        return self._aggregate(X, W, status, steps, tb, tidx, tpos, return_walks)

    def _aggregate(self, X, W, status, steps, tb, tidx, tpos, return_walks):
        Q = X.shape[0]
        vs = self.value_shape
        term = status == TERMINATED
        esc = status == ESCAPED
        cap = status == CAPPED
        n_term = term.sum(axis=1)
        n_esc = esc.sum(axis=1)
        n_cap = cap.sum(axis=1)
        if n_cap.sum() > 0:
            warnings.warn(
                f"{int(n_cap.sum())} of {Q * W} walks reached max_steps={self.max_steps} without terminating or "
                "escaping; they are excluded from the estimates and counted in n_capped. Raise max_steps",
                HeatfieldsWarning,
                stacklevel=3,
            )
        # per-walk boundary values (K contributions each; K = 3 only for barycentric meshes)
        K = 3 if any(b.kind == "generic" and "faces" in b.extra and b.data_mode == "array"
                     for b in self.boundaries) else 1
        vw = vs if self.kind != "rotation" else (4,)
        vals = np.zeros((Q * W, K) + vw)
        wts = np.zeros((Q * W, K))
        t_idx = np.flatnonzero(term.ravel())
        t_b = tb.ravel()[t_idx]
        for bi, b in enumerate(self.boundaries):
            sel = t_idx[t_b == bi]
            if sel.size:
                v, w = self._values(b, tpos.reshape(-1, 3)[sel], tidx.ravel()[sel])
                vals[sel, : v.shape[1]] = v
                wts[sel, : w.shape[1]] = w
        vals = vals.reshape((Q, W, K) + vw)
        wts = wts.reshape(Q, W, K)
        steps_f = steps.astype(np.float64)
        st_term = float(steps_f[term].mean()) if np.any(term) else float("nan")
        st_esc = float(steps_f[esc].mean()) if np.any(esc) else float("nan")
        common = dict(kind=self.kind, n_walks=W, n_terminated=n_term, n_escaped=n_esc, n_capped=n_cap,
                      mean_steps=steps_f.mean(axis=1), steps_terminated=st_term, steps_escaped=st_esc)
        if self.kind == "rotation":
            value, se, quat, conc = self._rotation_mean(vals, wts, term, n_term)
            res = WoSResult(value=value, stderr=se, quaternion=quat, concentration=conc, **common)
        else:
            ex = (1,) * len(vs)
            walk_val = vals[:, :, 0] if K == 1 else np.einsum("qwk,qwk...->qw...", wts, vals)  # (Q, W, *vs)
            if np.any(esc) and np.any(self.value_at_infinity != 0):
                walk_val = np.where(esc.reshape(esc.shape + ex), self.value_at_infinity, walk_val)
            used = (term | esc).reshape((Q, W) + ex)
            n_used = (n_term + n_esc).reshape((Q,) + ex).astype(np.float64)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = walk_val.sum(axis=1) / n_used
                dev = (walk_val - mean[:, None]) * used
                var = np.einsum("qw...,qw...->q...", dev, dev) / (n_used - 1.0)
                se = np.sqrt(var / n_used)
            mean = np.where(n_used > 0, mean, np.nan)
            se = np.where(n_used > 1, se, np.nan)
            res = WoSResult(value=mean, stderr=se, **common)
        if return_walks:
            res.walks = {"status": status, "steps": steps, "boundary": tb, "sample": tidx, "position": tpos}
        return res

    def _rotation_mean(self, vals, wts, term, n_term):
        from scipy.spatial.transform import Rotation

        from ..lie.quaternion import markley_mean

        Q, W, K = wts.shape
        q = vals.reshape(Q, W * K, 4).copy()
        w = wts.reshape(Q, W * K) * np.repeat(term, K, axis=1)
        q[w == 0] = np.array([0.0, 0.0, 0.0, 1.0])
        quat = np.full((Q, 4), np.nan)
        conc = np.full(Q, np.nan)
        ok = n_term > 0
        if np.any(ok):
            mm = markley_mean(q[ok], w[ok])
            quat[ok] = mm.quaternion
            conc[ok] = mm.concentration
        value = np.full((Q, 3, 3), np.nan)
        if np.any(ok):
            value[ok] = Rotation.from_quat(quat[ok]).as_matrix()
        with np.errstate(invalid="ignore", divide="ignore"):
            se = 2.0 * np.sqrt(np.maximum(1.0 - conc, 0.0) / n_term)
        se = np.where(ok, se, np.nan)
        return value, se, quat, conc


def _is_mesh(b) -> bool:
    """A generic boundary the compiled kernel can walk: a Mesh with its triangle BVH."""
    return b.kind == "generic" and "faces" in b.extra and hasattr(type(b.shape), "bvh")


def _mesh_arrays(meshes, eps) -> tuple:
    """The meshes' BVHs concatenated (node and triangle indices offset) for the kernel:
    ``(roots, T, degen, lo, hi, left, right, start, count, eps)``."""
    roots, Ts, dgs, los, his, lefts, rights, starts, counts = [], [], [], [], [], [], [], [], []
    n_off = t_off = 0
    for m in meshes:
        T, degen, _, lo, hi, left, right, start, count = m.bvh.compiled_arrays()
        roots.append(n_off)
        Ts.append(T)
        dgs.append(degen)
        los.append(lo)
        his.append(hi)
        lefts.append(np.where(left >= 0, left + n_off, -1))
        rights.append(np.where(right >= 0, right + n_off, -1))
        starts.append(start + t_off)
        counts.append(count)
        n_off += lo.shape[0]
        t_off += T.shape[0]
    if not meshes:
        zi = np.zeros(0, dtype=np.int64)
        return (zi, np.zeros((0, 9)), np.zeros(0, dtype=np.bool_), np.zeros((0, 3)), np.zeros((0, 3)), zi.copy(),
                zi.copy(), zi.copy(), zi.copy(), np.zeros(0))
    cat = np.concatenate
    return (np.asarray(roots, dtype=np.int64), np.ascontiguousarray(cat(Ts)), cat(dgs).astype(np.bool_),
            np.ascontiguousarray(cat(los)), np.ascontiguousarray(cat(his)), cat(lefts).astype(np.int64),
            cat(rights).astype(np.int64), cat(starts).astype(np.int64), cat(counts).astype(np.int64),
            np.asarray(eps, dtype=np.float64).copy())


def _barycentric(p, a, b, c):
    """Barycentric weights ``(M, 3)`` of points ``p`` in triangles (a, b, c), clipped to the
    triangle (the closest point lies in it up to rounding)."""
    v0 = b - a
    v1 = c - a
    v2 = p - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    with np.errstate(invalid="ignore", divide="ignore"):
        v = (d11 * d20 - d01 * d21) / den
        w = (d00 * d21 - d01 * d20) / den
    bad = ~np.isfinite(v) | ~np.isfinite(w)
    v = np.where(bad, 0.0, v)
    w = np.where(bad, 0.0, w)
    out = np.stack([1.0 - v - w, v, w], axis=1)
    out = np.clip(out, 0.0, None)
    s = out.sum(axis=1, keepdims=True)
    out = np.where(s > 0, out / np.where(s > 0, s, 1.0), np.array([1.0, 0.0, 0.0]))
    return out

