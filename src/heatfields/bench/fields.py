"""Orientation fields at 3k/6k/12k points: preprocessing breakdown, WoS query latency, peeling loop rate."""

from __future__ import annotations

import time
import warnings

import numpy as np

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


def run(quick: bool = False, data_dir=None) -> list[BenchRecord]:
    sizes = (3000, 12000) if quick else (3000, 6000, 12000)
    recs: list[BenchRecord] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for n in sizes:
            recs += _records(f"banana{n // 1000}k", banana_points(n), quick)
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
    return recs
