"""Orientation fields at 3k-50k points: preprocessing (fast vs robust Laplacian), scene set-up, WoS queries, updates, geodesics."""

from __future__ import annotations

import time
import warnings

import numpy as np

from ..diffusion.factor import qdldl_available
from ..experiments.timing import banana_points, preprocessing_timings
from ..operators import laplacian
from . import BenchRecord, timeit

SUITE = "fields"

# Targets of the orientation-field issue at 12k points on the 2-core machine.
TARGET_PREPROCESSING_MS = 600.0
TARGET_QUERY_MS = 0.5
TARGET_PEEL_HZ = 200.0


def naive_two_stage_keypoints(L, tau: float, cloud) -> tuple[int, int]:
    """Two-stage end keypoints solving each diffusion from scratch (``spsolve``, no cached
    factorisation): the baseline of the ``keypoints`` record."""
    import scipy.sparse.linalg as spla

    A = (L.M + tau * L.C).tocsc()
    m = L.mass
    c = int(np.argmin(np.linalg.norm(cloud.points - cloud.points.mean(axis=0), axis=1)))
    ends = []
    src = c
    for _ in range(2):
        u0 = np.zeros(cloud.n_points)
        u0[src] = 1.0
        u = spla.spsolve(A, m * u0)
        src = int(np.argmin(u))
        ends.append(src)
    return ends[0], ends[1]


def _pca_ends(P: np.ndarray) -> tuple[int, int]:
    """Indices of the extreme points along the first principal axis (keypoints for clouds that
    are not elongated enough for the automatic ends)."""
    c = P - P.mean(axis=0)
    a = np.linalg.eigh(c.T @ c)[1][:, -1]
    s = c @ a
    return int(np.argmin(s)), int(np.argmax(s))


def _records(name: str, P: np.ndarray, quick: bool, keypoints="auto") -> list[BenchRecord]:
    from ..bench.core import naive_boundary_loop
    from ..fields import FieldScene
    from ..tasks import Peel, rollout, start_position
    from ..wos.solver import WalkOnSpheres

    n = P.shape[0]
    recs: list[BenchRecord] = []

    def add(*a, **k):
        recs.append(BenchRecord(SUITE, *a, **k))

    rep = 2 if quick else 5
    runs = [preprocessing_timings(P, keypoints) for _ in range(rep)]
    stages = list(runs[0][0])
    med = {k: float(np.median([r[0][k] for r in runs])) for k in stages}
    field = runs[-1][1]
    cloud = field.cloud
    # boundary: vectorised vs the per-point Python loop of the public reference
    idx = cloud.knn[1]
    t_naive = timeit(lambda: naive_boundary_loop(cloud.points, cloud.frames, idx), repeat=1, warmup=0) \
        if (not quick or n <= 3000) else None
    for k in stages:
        base = None
        if k == "boundary" and t_naive is not None:
            base = 1e3 * t_naive
        if k == "keypoints" and keypoints == "auto":
            base = 1e3 * timeit(lambda: naive_two_stage_keypoints(laplacian(cloud), field.tau, cloud),
                                repeat=1, warmup=0)
        add(f"preprocessing.{k}[{name}]", n, 1e3 * med[k], "ms", baseline=base)
    total = 1e3 * sum(med.values())
    add(f"preprocessing.total[{name}]", n, total, "ms")
    if n >= 12000:
        add(f"preprocessing.total_target_ratio[{name}]", n, total / TARGET_PREPROCESSING_MS, "x target (<= 1 meets it)")

    # workspace queries (256 walks), 1 and 100 points at 1-3 cm from the surface
    rng = np.random.default_rng(0)
    sel = rng.choice(n, 100, replace=False)
    X = cloud.points[sel] + rng.uniform(0.01, 0.03, (100, 1)) * cloud.normals[sel]
    t0 = time.perf_counter()
    scene = FieldScene([field])  # k-d trees, covering radius, enclosing ball
    add(f"workspace_setup[{name}]", n, 1e3 * (time.perf_counter() - t0), "ms")
    field.scene = scene
    scene.query(X[:2], n_walks=256, rng=0)  # JIT / caches
    t1 = timeit(lambda: scene.query(X[:1], n_walks=256, rng=1), repeat=20 if quick else 50)
    t100 = timeit(lambda: scene.query(X, n_walks=256, rng=2), repeat=3 if quick else 5)
    raw = scene.wos
    t100_raw = timeit(lambda: raw.estimate(X, n_walks=256, rng=2), repeat=3 if quick else 5)
    base1 = base100 = None
    if not quick or n <= 3000:
        np_solver = WalkOnSpheres(scene.scene, backend="numpy")
        base100 = 1e3 * timeit(lambda: np_solver.estimate(X[:20], n_walks=256, rng=2), repeat=1, warmup=0) / 20
        base1 = 1e3 * timeit(lambda: np_solver.estimate(X[:1], n_walks=256, rng=1), repeat=3, warmup=0)
    add(f"query_1pt_256walks[{name}]", n, 1e3 * t1, "ms per query", baseline=base1)
    add(f"query_100pt_256walks[{name}]", n, 1e3 * t100 / 100, "ms per query point", baseline=base100)
    add(f"wos_estimate_100pt_256walks[{name}]", n, 1e3 * t100_raw / 100, "ms per query point")
    st = raw.estimate(X, n_walks=256, rng=3).summary()
    add(f"wos_mean_steps[{name}]", n, st["mean_steps"], "moves per walk")
    add(f"wos_fraction_escaped[{name}]", n, st["fraction_escaped"], "fraction")

    # peeling control loop on one core (numba threads = 1), and with all threads for comparison
    pol = lambda: Peel(3, start=0.12, end=0.88, lift_height=0.008, side_step=0.008)  # noqa: E731
    x0 = start_position(field, 0.12, 0.015)
    rollout(field, pol(), x0, step=0.002, max_steps=50, rng=0)
    tr = rollout(field, pol(), x0, step=0.002, max_steps=3000, rng=0, threads=1)
    tr_all = rollout(field, pol(), x0, step=0.002, max_steps=3000, rng=0, threads=None)
    add(f"peel_loop_one_core[{name}]", n, tr.rate_hz, "Hz", baseline=tr_all.rate_hz, higher_is_better=True)
    add(f"peel_loop_steps[{name}]", n, tr.n_steps, "steps")
    return recs


class _pinned_blas:
    """BLAS / OpenMP pools pinned to one thread for the block (threadpoolctl, when installed);
    ``threads`` is the limit applied (None when it could not be pinned)."""

    def __enter__(self):
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:  # pragma: no cover - the test extra installs it
            self._ctx, self.threads = None, None
            return self
        self._ctx = threadpool_limits(limits=1, user_api="blas")
        self._ctx.__enter__()
        self.threads = 1
        return self

    def __exit__(self, *exc):
        if self._ctx is not None:
            self._ctx.__exit__(*exc)


def _env_records(tag: str) -> list[BenchRecord]:
    import os

    from .._numba import HAVE_NUMBA

    out = [BenchRecord(SUITE, f"env.load_1min[{tag}]", None, float(os.getloadavg()[0]), "load average (uptime)")]
    if HAVE_NUMBA:
        import numba

        out.append(BenchRecord(SUITE, f"env.numba_threads[{tag}]", None, float(numba.get_num_threads()),
                               "threads (parallel kernels: fast Laplacian, grid, fits; queries run on 1)"))
    return out


def run(quick: bool = False, data_dir=None) -> list[BenchRecord]:
    """Issue 16 first (online path, queries, cached mode, updates, geodesics at 3k/6k/12k/50k;
    ``quick``: 3k and 12k, fewer repeats), then the earlier orientation-field records at 12k.
    BLAS pinned to one thread (``env.blas_threads``), load averages recorded before and after."""
    recs: list[BenchRecord] = []
    with warnings.catch_warnings(), _pinned_blas() as pin:
        warnings.simplefilter("ignore")
        recs += _env_records("start")
        recs.append(BenchRecord(SUITE, "env.blas_threads", None, float(pin.threads or 0),
                                "threads (threadpoolctl; 0 = not pinned)"))
        for n in (3000, 12000) if quick else (3000, 6000, 12000, 50000):
            name = f"banana{n // 1000}k"
            P = banana_points(n)
            recs += _online_records(name, P, quick, updates=(n == 12000) or (quick and n == 3000))
            recs += _query_records(name, P, quick, cached=(n == 12000))
        recs += _geodesic_records(quick)
        recs += _records("banana12k" if not quick else "banana3k", banana_points(12000 if not quick else 3000), quick)
        if data_dir is not None and not quick:
            recs += _bottle_records(data_dir)
        if data_dir is not None and not quick:
            from pathlib import Path

            f = Path(data_dir) / "bun270_X.ply"
            if f.exists():
                from ..geometry.io import load
                from ..geometry.pointcloud import PointCloud

                P = np.asarray(load(f, as_cloud=True, on_duplicates="merge").points)
                P = P[np.random.default_rng(0).choice(P.shape[0], 13000, replace=False)]
                _, lab = PointCloud(P).components  # the scan has small islands: keep the main piece
                P = P[lab == np.bincount(lab).argmax()]
                recs += _records(f"bunny{P.shape[0] // 1000}k", P, quick, keypoints=_pca_ends(P))
        recs += _env_records("end")
    return recs


# ---------------------------------------------------------------------------------------------
# Online speed (issue 16): fast Laplacian, scene set-up, updates, geodesic accuracy

TARGET_ONLINE_PREPROCESSING_MS = 300.0  # points -> surface frames + ready WoS scene at 12k


# The online path factorises with QDLDL (LDL^T, AMD ordering) when installed: measured at 12k
# points (banana, M + tau C), it factorises in 18.7 ms and solves a column in 0.4 ms, against
# SuperLU-COLAMD 41.8 ms and 2.3 ms and cholespy 56 ms and 0.4 ms; preprocessing solves 3-4
# times. cholespy stays the library default (repeated solves: spectral bases, incremental
# updates, geodesics). Without qdldl, SuperLU (the previous online choice).
ONLINE_FACTOR_BACKEND = "qdldl" if qdldl_available() else "superlu"


def online_preprocessing_timings(P: np.ndarray, method: str = "fast", keypoints="auto", beta: float = 1000.0,
                                 factor_backend: str | None = ONLINE_FACTOR_BACKEND, n_walks: int = 256):
    """Points ``P`` to surface frames and a ready Walk-on-Spheres scene, stage by stage [s]
    (``cloud`` k-d tree + kNN, ``normals``, ``laplacian`` (its neighbour table, fans and
    assembly for ``method="fast"``), ``factorisation``, ``keypoints``, ``diffusion``,
    ``surface_frames``, ``scene_setup``: the FieldScene (covering radius, surface fits, k-d
    forest and neighbour lists, far-field grid) and its compiled one-point query (surface
    anchors, rim directions, progress gradient), so the first query does no set-up).
    ``method="robust"`` is the path of the reference operator (the baseline). Returns
    ``(timings, field, scene)``."""
    from ..diffusion.heat import HeatSolver
    from ..fields import FieldScene, OrientationField
    from ..geometry.pointcloud import PointCloud

    t: dict[str, float] = {}
    t0 = time.perf_counter()
    cloud = PointCloud(P)
    cloud.knn  # noqa: B018
    t["cloud"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cloud.normals  # noqa: B018
    t["normals"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    L = laplacian(cloud, method=method)
    t["laplacian"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    solver = HeatSolver(L, beta=beta, backend=factor_backend)
    t["factorisation"] = time.perf_counter() - t0
    field = OrientationField(cloud, keypoints=keypoints, beta=beta, solver=solver)
    for k in ("keypoints", "diffusion", "surface_frames"):
        t[k] = field.timings.get(k, 0.0)
    t0 = time.perf_counter()
    scene = FieldScene([field])
    scene.compiled_query(n_walks)
    t["scene_setup"] = time.perf_counter() - t0
    return t, field, scene


def _median_stages(fn, rep):
    runs = [fn()[0] for _ in range(rep)]
    return {k: float(np.median([r[k] for r in runs])) for k in runs[0]}


def _online_records(name: str, P: np.ndarray, quick: bool, updates: bool = True) -> list[BenchRecord]:
    from ..diffusion.factor import SPDFactor
    from ..errors import SolverError
    from ..geometry.pointcloud import PointCloud
    from ..operators.fastlaplacian import fan_triangles, triangle_soup_laplacian
    from ..wos.covering import estimate_covering_radius

    n = P.shape[0]
    recs: list[BenchRecord] = []

    def add(*a, **k):
        recs.append(BenchRecord(SUITE, *a, **k))

    rep = 1 if quick else 3
    online_preprocessing_timings(P[:: max(1, n // 3000)], "fast")  # JIT warm-up (a strided, same-shaped subset)
    fast = _median_stages(lambda: online_preprocessing_timings(P, "fast"), rep)
    robust = _median_stages(lambda: online_preprocessing_timings(P, "robust"), rep)
    for k in fast:
        add(f"online.{k}[{name}]", n, 1e3 * fast[k], "ms (fast Laplacian path)", baseline=1e3 * robust[k])
    tot_f, tot_r = 1e3 * sum(fast.values()), 1e3 * sum(robust.values())
    add(f"online.total_to_ready_scene[{name}]", n, tot_f, "ms (baseline: robust_laplacian path)", baseline=tot_r)
    if n >= 12000:
        add(f"online.total_target_ratio[{name}]", n, tot_f / TARGET_ONLINE_PREPROCESSING_MS,
            "x target 300 ms (<= 1 meets it)")

    # the fast Laplacian's own stages against robust_laplacian on the same normals
    cloud = PointCloud(P)
    cloud.normals  # noqa: B018
    t_knn = timeit(lambda: cloud.query(P, 31), repeat=rep + 2)
    idx = cloud.query(P, 31)[1]
    t_fan = timeit(lambda: fan_triangles(P, cloud.normals, idx), repeat=rep + 2)
    T = fan_triangles(P, cloud.normals, idx)
    t_asm = timeit(lambda: triangle_soup_laplacian(P, T), repeat=rep + 2)
    import robust_laplacian

    Pc = np.ascontiguousarray(P - P.mean(axis=0))
    t_rl = timeit(lambda: robust_laplacian.point_cloud_laplacian(Pc, mollify_factor=1e-5, n_neighbors=30), repeat=rep)
    add(f"laplacian.fast_knn31[{name}]", n, 1e3 * t_knn, "ms")
    add(f"laplacian.fast_fans[{name}]", n, 1e3 * t_fan, "ms")
    add(f"laplacian.fast_assembly[{name}]", n, 1e3 * t_asm, "ms")
    add(f"laplacian.fast_total[{name}]", n, 1e3 * (t_knn + t_fan + t_asm), "ms (baseline: robust_laplacian)",
        baseline=1e3 * t_rl)
    t_idt = timeit(lambda: triangle_soup_laplacian(P, T, flips=True), repeat=rep + 2)
    add(f"laplacian.fast_idt_assembly[{name}]", n, 1e3 * t_idt, "ms: tufted cover, intrinsic Delaunay flips and "
        "assembly (baseline: the fast assembly without flips)", baseline=1e3 * t_asm)
    add(f"laplacian.fast_idt_total[{name}]", n, 1e3 * (t_knn + t_fan + t_idt), "ms (baseline: robust_laplacian)",
        baseline=1e3 * t_rl)
    # factorisation backends of M + tau C
    L = laplacian(cloud, method="fast")
    A = (L.M + 1000.0 * L.h**2 * L.C).tocsr()
    t_chol = timeit(lambda: SPDFactor(A, backend="cholespy"), repeat=rep + 1)
    t_lu = timeit(lambda: SPDFactor(A, backend="superlu"), repeat=rep + 1)
    add(f"factorisation.superlu[{name}]", n, 1e3 * t_lu, "ms factorise, SuperLU COLAMD: the online path's without "
        "qdldl (baseline: cholespy, the library default)", baseline=1e3 * t_chol)
    if qdldl_available():
        add(f"factorisation.qdldl[{name}]", n, 1e3 * timeit(lambda: SPDFactor(A, backend="qdldl"), repeat=rep + 1),
            "ms factorise, QDLDL (AMD): the online path's (baseline: cholespy, the library default)",
            baseline=1e3 * t_chol)
    b3 = np.ones((A.shape[0], 3))
    Fc, Fl = SPDFactor(A, backend="cholespy"), SPDFactor(A, backend="superlu")
    add(f"factorisation.solve3_superlu[{name}]", n, 1e3 * timeit(lambda: Fl.solve(b3), repeat=rep + 2),
        "ms per 3-column solve (baseline: cholespy)", baseline=1e3 * timeit(lambda: Fc.solve(b3), repeat=rep + 2))
    try:  # CHOLMOD only when scikit-sparse is installed
        SPDFactor(A, backend="cholmod")
    except SolverError:
        pass
    else:
        add(f"factorisation.cholmod[{name}]", n, 1e3 * timeit(lambda: SPDFactor(A, backend="cholmod"), repeat=rep + 1),
            "ms (baseline: default backend)", baseline=1e3 * t_chol)
    t_cov = timeit(lambda: estimate_covering_radius(cloud), repeat=rep)
    add(f"scene_setup.covering_radius[{name}]", n, 1e3 * t_cov, "ms (part of scene_setup)")
    recs += _scene_setup_records(name, P, rep)

    if updates:
        recs += _update_records(name, P, quick)
    return recs


def _scene_setup_records(name: str, P: np.ndarray, rep: int) -> list[BenchRecord]:
    """The pieces of ``online.scene_setup`` (each timed alone on a built field)."""
    from ..fields import FieldScene
    from ..fields.fastquery import CompiledQuery
    from ..spatial import KDForest, neighbour_lists
    from ..wos import WalkOnSpheres
    from ..wos.surface_fit import fit_local_surfaces

    n = P.shape[0]
    _, field, scene = online_preprocessing_timings(P)
    cloud = field.cloud
    out = []

    def add(k, v, unit="ms (part of scene_setup)"):
        out.append(BenchRecord(SUITE, f"scene_setup.{k}[{name}]", n, 1e3 * v, unit))

    wos = scene.wos
    add("surface_fits", timeit(lambda: fit_local_surfaces(cloud, patch=float(wos.covering_radius[0]),
                                                          epsilon_fit=0.5 * cloud.h), repeat=rep))
    add("forest_and_lists", timeit(lambda: neighbour_lists(KDForest.build([cloud.points], leafsize=32),
                                                         [cloud.neighbours(31)]), repeat=rep))
    t_all = timeit(lambda: WalkOnSpheres(scene.scene), repeat=rep)
    t_nogrid = timeit(lambda: WalkOnSpheres(scene.scene, grid=False), repeat=rep)
    add("far_field_grid", max(t_all - t_nogrid, 0.0))
    add("walk_on_spheres_total", t_all)

    def open_data():
        sc = FieldScene([field])
        t0 = time.perf_counter()
        sc.open_data(0)
        return time.perf_counter() - t0

    add("anchors_rim_progress_gradient", float(np.median([open_data() for _ in range(rep)])))
    add("compiled_query_buffers", timeit(lambda: CompiledQuery(scene, 256), repeat=rep))
    return out


TARGET_SINGLE_QUERY_MS = 0.3  # one point, 256 walks, one core


def _main_like_scene(field):
    """A FieldScene with the walker settings of the main branch before issue 16's kernel work
    (no neighbour-list search, far-field grid from max(epsilon)): the per-call baseline."""
    from ..fields import FieldScene
    from ..wos import WalkOnSpheres

    sc = FieldScene([field])
    sc.wos = WalkOnSpheres(sc.scene, neighbours=0)
    sc.wos.t_far = float(sc.wos.epsilon.max())
    return sc


def _query_records(name: str, P: np.ndarray, quick: bool, cached: bool = False) -> list[BenchRecord]:
    """Workspace-frame queries at 1-3 cm from the surface, 256 walks: one point per call through
    the compiled path (baseline: the per-call ``FieldScene.query`` path of main, in process),
    the per-call path of this branch, a batch of 100 points, and (``cached``) the FrameGrid mode
    with its error against 4,096 walks."""
    from ..fields.fastquery import FrameGrid
    from ..fields.scene import numba_threads

    n = P.shape[0]
    recs: list[BenchRecord] = []

    def add(*a, **k):
        recs.append(BenchRecord(SUITE, *a, **k))

    _, field, scene = online_preprocessing_timings(P)
    cloud = field.cloud
    rng = np.random.default_rng(0)
    sel = rng.choice(n, 100, replace=False)
    X = np.ascontiguousarray(cloud.points[sel] + rng.uniform(0.01, 0.03, (100, 1)) * cloud.normals[sel])
    cq = scene.compiled_query(256)
    main = _main_like_scene(field)
    main.query(X[:2], n_walks=256, rng=0)
    scene.query(X[:2], n_walks=256, rng=0)
    reps = 3 if quick else 10

    def per_point(fn):
        # median over repeats of the mean time per point of one pass over the 100 points
        return timeit(lambda: [fn(i) for i in range(100)], repeat=reps) / 100

    t_c = per_point(lambda i: cq.query(X[i]))
    t_main = per_point(lambda i: main.query(X[i:i + 1], n_walks=256, rng=i))
    t_here = per_point(lambda i: scene.query(X[i:i + 1], n_walks=256, rng=i))
    add(f"query.compiled_1pt_256walks[{name}]", n, 1e3 * t_c, "ms per query, one core (baseline: per-call path of main)",
        baseline=1e3 * t_main)
    add(f"query.per_call_1pt_256walks[{name}]", n, 1e3 * t_here, "ms per query, FieldScene.query of this branch "
        "(baseline: main)", baseline=1e3 * t_main)
    if n == 12000:
        add(f"query.compiled_1pt_target_ratio[{name}]", n, 1e3 * t_c / TARGET_SINGLE_QUERY_MS,
            "x target 0.3 ms (<= 1 meets it)")
    if n == 12000:
        recs += _walk_count_records(name, scene, cq, X, quick, per_point, t_c)
    with numba_threads(1):
        t_walk = per_point(lambda i: scene.wos.walk(X[i:i + 1], 256, i))
    add(f"query.walks_only_1pt_256walks[{name}]", n, 1e3 * t_walk, "ms per query (the walks alone, one core)")
    tb = timeit(lambda: scene.query(X, n_walks=256, rng=2), repeat=reps) / 100
    tb_main = timeit(lambda: main.query(X, n_walks=256, rng=2), repeat=reps) / 100
    add(f"query.batch_100pt_256walks[{name}]", n, 1e3 * tb, "ms per point, all threads (baseline: main)",
        baseline=1e3 * tb_main)
    w = scene.wos.walk(X, 256, 3)
    add(f"query.moves_per_walk[{name}]", n, float(w[1].mean()), "moves (sphere steps + exterior jumps)")
    add(f"query.fraction_escaped[{name}]", n, float(np.mean(w[0] == 2)), "fraction of walks")
    if cached:
        t0 = time.perf_counter()
        gsp = 4.0 * cloud.h
        grid = FrameGrid(cq, spacing=gsp, band=(2 * gsp, 5 * gsp), n_walks=128 if not quick else 64)
        t_build = time.perf_counter() - t0
        # query points inside the band the grid answers (2-5 spacings from the surface)
        Xg = np.ascontiguousarray(cloud.points[sel] + rng.uniform(2.2 * gsp, 4.8 * gsp, (100, 1)) * cloud.normals[sel])
        t_g = per_point(lambda i: grid.query(Xg[i]))
        t_live = per_point(lambda i: cq.query(Xg[i]))
        rep = grid.error_against(Xg[: 40 if quick else 100], n_reference=1024 if quick else 4096)
        tag = f"{name},spacing={1e3 * gsp:.2g}mm"
        add(f"cached.query_1pt[{tag}]", n, 1e3 * t_g, "ms per query (baseline: compiled 256 walks)", baseline=1e3 * t_live)
        add(f"cached.build[{tag}]", n, t_build, f"s for {grid.n_nodes} nodes x {grid.n_walks} walks (all threads)")
        add(f"cached.answered_fraction[{tag}]", n, float(np.mean([grid.query(x).cached for x in Xg])), "fraction")
        ref_w = rep["n_reference_walks"]
        add(f"cached.angle_error_median[{tag}]", n, rep["angle_median_deg"],
            f"deg vs {ref_w} walks (baseline: live 256 walks)", baseline=rep["live_angle_median_deg"])
        add(f"cached.angle_error_p95[{tag}]", n, rep["angle_p95_deg"], f"deg vs {ref_w} walks (baseline: live 256 walks)",
            baseline=rep["live_angle_p95_deg"])
        add(f"cached.smoothed_distance_error_median[{tag}]", n, rep["smoothed_distance_median_mm"],
            f"mm vs {ref_w} walks (baseline: live 256 walks)", baseline=rep["live_smoothed_distance_median_mm"])
        add(f"cached.smoothed_distance_error_p95[{tag}]", n, rep["smoothed_distance_p95_mm"],
            f"mm vs {ref_w} walks (baseline: live 256 walks)", baseline=rep["live_smoothed_distance_p95_mm"])
        add(f"cached.progress_error_p95[{tag}]", n, rep["progress_p95"], f"vs {ref_w} walks (baseline: live 256 walks)",
            baseline=rep["live_progress_p95"])
        recs += _lazy_path_records(tag, cq, gsp, quick, t_live)
    return recs


def _walk_count_records(name: str, scene, cq, X: np.ndarray, quick: bool, per_point,
                        t_cq: float) -> list[BenchRecord]:
    """The fewer-walks trade-off of the live compiled query ``cq`` (256 walks, ``t_cq`` [s] per
    query as already timed on ``X``): latency at 32, 64 and 128 walks (baseline: ``cq``) and
    the angle error of each against a 4,096-walk query at the same points (median and 95th
    percentile, degrees)."""
    from ..fields.fastquery import CompiledQuery
    from ..lie import rotation_angle

    n = scene.fields[0].cloud.n_points
    m = 20 if quick else 60
    ref = CompiledQuery(scene, 1024 if quick else 4096, seed=11)
    R = [ref.query(X[i]).frame.copy() for i in range(m)]
    recs: list[BenchRecord] = []
    for w in (256, 128, 64, 32):
        q = cq if w == cq.n_walks else CompiledQuery(scene, w, seed=5)
        if q is not cq:
            recs.append(BenchRecord(SUITE, f"query.compiled_1pt_{w}walks[{name}]", n,
                                    1e3 * per_point(lambda i, q=q: q.query(X[i])),
                                    f"ms per query, one core (baseline: {cq.n_walks} walks)", baseline=1e3 * t_cq))
        ang = np.degrees([rotation_angle(q.query(X[i]).frame, R[i]) for i in range(m)])
        recs.append(BenchRecord(SUITE, f"query.angle_error_median_{w}walks[{name}]", n, float(np.median(ang)),
                                f"deg vs {ref.n_walks} walks, {m} points"))
        recs.append(BenchRecord(SUITE, f"query.angle_error_p95_{w}walks[{name}]", n, float(np.quantile(ang, 0.95)),
                                f"deg vs {ref.n_walks} walks, {m} points"))
    return recs


def surface_path(cloud, offset: float, step: float, n_steps: int, seed: int = 0) -> np.ndarray:
    """A control-loop trajectory ``(n_steps, 3)``: a point sliding at a constant ``offset`` [m]
    off the surface, ``step`` [m] per control tick, in a slowly turning tangent direction
    (each position projected on the tangent plane of its nearest sample, then offset along
    that sample's normal)."""
    rng = np.random.default_rng(seed)
    P, N = cloud.points, cloud.normals
    j = int(rng.integers(P.shape[0]))
    p = P[j].copy()
    u = np.cross(N[j], rng.normal(size=3))
    out = np.empty((n_steps, 3))
    for t in range(n_steps):
        j = int(cloud.tree.query(p)[1])
        nj = N[j]
        p = p - ((p - P[j]) @ nj) * nj
        u = u - (u @ nj) * nj + 0.02 * np.cross(nj, u)  # tangent, turning slowly
        u /= np.linalg.norm(u)
        out[t] = p + offset * nj
        p = p + step * u
    return out


def _lazy_path_records(tag: str, cq, spacing: float, quick: bool, t_live: float) -> list[BenchRecord]:
    """The lazy FrameGrid on a control-loop path 3.5 spacings off the surface, 0.2 mm per tick
    (0.2 m/s at 1 kHz), without and with prefetch (one node per tick) and with the path's cells
    filled before the loop (``fill(near=path)``): per-tick latency (mean,
    median, 99th percentile, the first tick, the worst later tick: those evaluate new nodes),
    the fraction of ticks over 1 ms, nodes evaluated, and its build (node classification)."""
    from ..fields.fastquery import FrameGrid

    cloud = cq.scene.fields[0].cloud
    n = cloud.n_points
    X = surface_path(cloud, 3.5 * spacing, 2e-4, 400 if quick else 3000)
    length = float(np.linalg.norm(np.diff(X, axis=0), axis=1).sum())
    recs = []
    for prefetch, prefill in ((0, False), (1, False), (0, True)):
        t0 = time.perf_counter()
        grid = FrameGrid(cq, spacing=spacing, band=(2 * spacing, 5 * spacing), n_walks=128 if not quick else 64,
                         lazy=True, prefetch=prefetch)
        t_build = time.perf_counter() - t0
        if prefill:  # the planned path known before the loop starts: its cells evaluated first
            t0 = time.perf_counter()
            grid.fill(near=X, radius=2 * spacing)
            recs.append(BenchRecord(SUITE, f"cached.lazy_prefill[{tag},path]", n, time.perf_counter() - t0,
                                    f"s to evaluate the {grid.n_evaluated} nodes within 2 spacings of the path "
                                    "(one core)"))
        lat = np.empty(X.shape[0])
        hits = 0
        for i, x in enumerate(X):
            t1 = time.perf_counter()
            r = grid.query(x)
            lat[i] = time.perf_counter() - t1
            hits += bool(r.cached)
        key = f"{tag},prefilled" if prefill else f"{tag},prefetch={prefetch}"
        recs += [
            BenchRecord(SUITE, f"cached.lazy_build[{key}]", n, 1e3 * t_build,
                        f"ms: node classification, {grid.n_nodes} band nodes, none evaluated"),
            BenchRecord(SUITE, f"cached.lazy_path_mean[{key}]", n, 1e3 * float(lat.mean()),
                        f"ms per tick over {X.shape[0]} ticks ({1e3 * length:.0f} mm path, 0.2 mm/tick, 3.5 spacings "
                        "off the surface; baseline: compiled 256 walks)", baseline=1e3 * t_live),
            BenchRecord(SUITE, f"cached.lazy_path_median[{key}]", n, 1e3 * float(np.median(lat)), "ms per tick"),
            BenchRecord(SUITE, f"cached.lazy_path_p99[{key}]", n, 1e3 * float(np.quantile(lat, 0.99)), "ms per tick"),
            BenchRecord(SUITE, f"cached.lazy_path_first[{key}]", n, 1e3 * float(lat[0]),
                        "ms, the first tick (evaluates its cell's 8 nodes)"),
            BenchRecord(SUITE, f"cached.lazy_path_max_after_first[{key}]", n, 1e3 * float(lat[1:].max()),
                        "ms per tick (the ticks that evaluate nodes)"),
            BenchRecord(SUITE, f"cached.lazy_path_over_1ms[{key}]", n, float(np.mean(lat > 1e-3)),
                        "fraction of ticks over 1 ms (a 1 kHz loop's budget)"),
            BenchRecord(SUITE, f"cached.lazy_path_nodes[{key}]", n, float(grid.n_evaluated),
                        f"nodes evaluated of {grid.n_nodes} ({grid.n_walks} walks each)"),
            BenchRecord(SUITE, f"cached.lazy_path_cached_fraction[{key}]", n, hits / X.shape[0],
                        "fraction of ticks answered from the grid"),
        ]
    return recs


def _update_records(name: str, P: np.ndarray, quick: bool) -> list[BenchRecord]:
    """Local update against a rebuild from points, per changed fraction (a patch around one
    point removed and half of it re-scanned with 1% jitter of the spacing)."""
    from ..diffusion.heat import HeatSolver
    from ..diffusion.incremental import IncrementalHeatSolver
    from ..geometry.pointcloud import PointCloud
    from ..operators.incremental import FastLaplacianUpdater

    n = P.shape[0]
    recs: list[BenchRecord] = []
    rng = np.random.default_rng(0)
    c = P[int(np.argmin(np.linalg.norm(P - P.mean(axis=0), axis=1)))]
    order = np.argsort(np.linalg.norm(P - c, axis=1))
    fractions = (0.002, 0.02, 0.1) if quick else (0.001, 0.005, 0.02, 0.05, 0.1, 0.2)
    h = PointCloud(P).h
    beta = 1000.0
    for f in fractions:
        rem = np.sort(order[: max(1, int(f * n))])
        new = P[rem[::2]] + rng.normal(0.0, 0.01 * h, (rem[::2].size, 3))
        Pn = np.vstack([np.delete(P, rem, axis=0), new])

        def rebuild_lap():
            cl = PointCloud(Pn)
            return laplacian(cl, method="fast")

        t_rebuild = timeit(rebuild_lap, repeat=1 if quick else 3)
        ts = []
        for _ in range(1 if quick else 3):
            up = FastLaplacianUpdater(P)
            t0 = time.perf_counter()
            up.update(remove=rem, add=new)
            ts.append(time.perf_counter() - t0)
        tag = f"{100 * f:g}%"
        recs.append(BenchRecord(SUITE, f"update.laplacian[{name},{tag}]", n, 1e3 * float(np.median(ts)),
                                "ms (baseline: rebuild from points)", baseline=1e3 * t_rebuild))
        u0 = np.zeros(Pn.shape[0])
        u0[:20] = 1.0
        tau = beta * h**2

        def rebuild_heat():
            return HeatSolver(rebuild_lap(), tau=tau).solve(u0)

        t_rh = timeit(rebuild_heat, repeat=1 if quick else 3)
        for label, mr in (("lowrank", 10**9), ("policy", None)):
            ts = []
            for _ in range(1 if quick else 3):
                S = IncrementalHeatSolver(P, tau=tau, max_rank=mr)
                t0 = time.perf_counter()
                S.update(remove=rem, add=new)
                S.solve(u0)
                ts.append(time.perf_counter() - t0)
            recs.append(BenchRecord(SUITE, f"update.heat_{label}[{name},{tag}]", n, 1e3 * float(np.median(ts)),
                                    f"ms update + 1 solve, rank {S.rank} (baseline: rebuild + factorise + solve)",
                                    baseline=1e3 * t_rh))
    return recs


def _geodesic_records(quick: bool) -> list[BenchRecord]:
    """Heat-method geodesic error on unit spheres against great circles (3 sources), ours
    (faces / points schemes) against potpourri3d's point-cloud heat method."""
    import potpourri3d as pp3d

    from ..diffusion.geodesic import GeodesicSolver
    from ..diffusion.spectral import SpectralBasis
    from ..geometry.pointcloud import PointCloud

    recs: list[BenchRecord] = []
    n = 4000 if quick else 10000
    i = np.arange(n) + 0.5
    phi, th = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    fib = np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]
    x = np.random.default_rng(0).standard_normal((n, 3))
    rnd = x / np.linalg.norm(x, axis=1, keepdims=True)
    srcs = (0, n // 3, (2 * n) // 3)
    exact = np.array([2.0] * 3 + [6.0] * 5 + [12.0] * 7 + [20.0])
    for label, P in (("fibonacci", fib), ("random", rnd)):
        cloud = PointCloud(P)

        def err(d, s):
            true = np.arccos(np.clip(P @ P[s], -1, 1))
            m = true > 0.05
            return float(np.mean(np.abs(d[m] - true[m]) / true[m]))

        ref = pp3d.PointCloudHeatSolver(P)
        e_ref = float(np.mean([err(np.asarray(ref.compute_distance(s)), s) for s in srcs]))
        for scheme in ("faces", "points"):
            g = GeodesicSolver(cloud, scheme=scheme)
            e = float(np.mean([err(g.distance([s]), s) for s in srcs]))
            recs.append(BenchRecord(SUITE, f"geodesic_error.{scheme}[sphere_{label}{n // 1000}k]", n, 100 * e,
                                    "% mean rel. error (baseline: potpourri3d)", baseline=100 * e_ref))
        g = GeodesicSolver(cloud)
        t_ours = timeit(lambda: g.distance([0]), repeat=3)
        t_pp = timeit(lambda: ref.compute_distance(0), repeat=3)
        recs.append(BenchRecord(SUITE, f"geodesic_query[sphere_{label}{n // 1000}k]", n, 1e3 * t_ours,
                                "ms per source set (baseline: potpourri3d)", baseline=1e3 * t_pp))
        # spectrum: fast Laplacian vs robust_laplacian, and each against l(l+1)
        ef = SpectralBasis(laplacian(cloud, method="fast"), 17).eigenvalues[1:]
        er = SpectralBasis(laplacian(cloud, method="robust"), 17).eigenvalues[1:]
        recs += _operator_difference_records(f"sphere_{label}{n // 1000}k", cloud)
        recs.append(BenchRecord(SUITE, f"laplacian.fast_vs_robust_eig16_max_rel_diff[sphere_{label}{n // 1000}k]", n,
                                float(np.max(np.abs(ef / er - 1))), "fraction"))
        recs.append(BenchRecord(SUITE, f"laplacian.eig16_mean_rel_error_vs_exact[sphere_{label}{n // 1000}k]", n,
                                float(np.mean(np.abs(ef / exact - 1))), "fraction, fast (baseline: robust_laplacian)",
                                baseline=float(np.mean(np.abs(er / exact - 1)))))
    return recs


def _operator_difference_records(tag: str, cloud) -> list[BenchRecord]:
    """The fast Laplacian, without and with the intrinsic Delaunay flips (``fast_idt``), against
    robust_laplacian on the same cloud, as operators: relative Frobenius difference of the
    stiffness matrices C and relative l2 difference of the masses."""
    Lr = laplacian(cloud, method="robust")
    n = cloud.n_points
    recs = []
    for method in ("fast", "fast_idt"):
        Lf = laplacian(cloud, method=method)
        dC = float(np.sqrt((Lf.C - Lr.C).power(2).sum() / Lr.C.power(2).sum()))
        dm = float(np.linalg.norm(Lf.mass - Lr.mass) / np.linalg.norm(Lr.mass))
        recs += [BenchRecord(SUITE, f"laplacian.{method}_vs_robust_stiffness_rel_diff[{tag}]", n, dC,
                             f"||C_{method} - C_robust||_F / ||C_robust||_F"),
                 BenchRecord(SUITE, f"laplacian.{method}_vs_robust_mass_rel_diff[{tag}]", n, dm,
                             f"||m_{method} - m_robust|| / ||m_robust||")]
    return recs


def _bottle_records(data_dir) -> list[BenchRecord]:
    """The issue's scene: a 12,000-point sub-sample of ``bottle.obj`` (skipped when absent):
    the online path, the one-point and batch queries, and the fast-vs-robust spectrum on a
    real, irregularly sampled scan."""
    from pathlib import Path

    from ..diffusion.spectral import SpectralBasis
    from ..geometry.io import load
    from ..geometry.pointcloud import PointCloud

    f = Path(data_dir) / "bottle.obj"
    if not f.exists():
        return []
    V = np.asarray(load(f, as_cloud=True, on_duplicates="merge").points)
    P = V[np.random.default_rng(0).choice(V.shape[0], min(12000, V.shape[0]), replace=False)]
    recs = _online_records("bottle12k", P, quick=False, updates=False)
    recs += _query_records("bottle12k", P, quick=False)
    cloud = PointCloud(P)
    ef = SpectralBasis(laplacian(cloud, method="fast"), 17).eigenvalues[1:]
    er = SpectralBasis(laplacian(cloud, method="robust"), 17).eigenvalues[1:]
    recs += _operator_difference_records("bottle12k", cloud)
    recs.append(BenchRecord(SUITE, "laplacian.fast_vs_robust_eig16_max_rel_diff[bottle12k]", P.shape[0],
                            float(np.max(np.abs(ef / er - 1))), "fraction"))
    return recs
