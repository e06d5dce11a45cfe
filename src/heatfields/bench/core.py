"""Core building blocks at 3k/6k/12k points: Laplacian, normals, boundary, factorisation, solve, eigenpairs, WoS."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..operators import laplacian
from . import BenchRecord, timeit

SUITE = "core"


def bench_cloud_points(n: int, seed: int = 0) -> np.ndarray:
    """A smooth, non-symmetric closed test surface (a bumpy ellipsoid, ~15 cm long) with ``n``
    near-uniform points: Fibonacci directions with jitter, radially displaced."""
    rng = np.random.default_rng(seed)
    i = np.arange(n) + rng.uniform(0.1, 0.9, n)
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * np.arange(n)
    d = np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]
    r = 1.0 + 0.15 * np.sin(3 * th) * np.sin(phi) ** 2 + 0.1 * np.cos(2 * phi)
    return d * r[:, None] * np.array([0.075, 0.05, 0.045])


def naive_boundary_loop(points: np.ndarray, frames: np.ndarray, nbr_idx: np.ndarray) -> np.ndarray:
    """Per-point Python loop with the same rule (the public reference's structure), the baseline."""
    out = np.zeros(points.shape[0], dtype=bool)
    for i in range(points.shape[0]):
        d = points[nbr_idx[i, 1:]] - points[i]
        ang = np.sort(np.arctan2(d @ frames[i, :, 1], d @ frames[i, :, 0]))
        gaps = np.append(np.diff(ang), ang[0] + 2 * np.pi - ang[-1])
        out[i] = gaps.max() > np.pi / 2
    return out


def _cloud_records(name: str, P: np.ndarray, quick: bool) -> list[BenchRecord]:
    import scipy.sparse.linalg as spla

    from ..diffusion.factor import SPDFactor
    from ..diffusion.spectral import SpectralBasis
    from ..geometry.pointcloud import PointCloud, boundary_mask, orient_normals, pca_normals

    n = P.shape[0]
    rep = 2 if quick else 5
    recs: list[BenchRecord] = []
    add = lambda *a, **k: recs.append(BenchRecord(SUITE, *a, **k))  # noqa: E731

    cloud = PointCloud(P)
    t_lap = timeit(lambda: laplacian(PointCloud(P)), repeat=rep, warmup=0)
    add(f"laplacian[{name}]", n, 1e3 * t_lap, "ms")
    idx = cloud.knn[1]

    def normals():
        orient_normals(P, pca_normals(P, idx), idx)

    add(f"normals[{name}]", n, 1e3 * timeit(normals, repeat=rep), "ms")
    F = cloud.frames
    t_b = timeit(lambda: boundary_mask(P, F, idx), repeat=rep)
    t_naive = timeit(lambda: naive_boundary_loop(P, F, idx), repeat=1, warmup=0) if (n <= 6000 or not quick) else None
    add(f"boundary[{name}]", n, 1e3 * t_b, "ms", baseline=None if t_naive is None else 1e3 * t_naive)

    L = laplacian(cloud)
    tau = 10.0 * cloud.h**2
    A = (L.M + tau * L.C).tocsr()
    t_f = timeit(lambda: SPDFactor(A), repeat=rep)
    t_f_lu = timeit(lambda: SPDFactor(A, backend="superlu"), repeat=rep)
    add(f"factorisation[{name}]", n, 1e3 * t_f, "ms", baseline=1e3 * t_f_lu)
    f = SPDFactor(A)
    flu = SPDFactor(A, backend="superlu")
    b = L.mass * np.random.default_rng(0).standard_normal(n)
    t_s = timeit(lambda: f.solve(b), repeat=50 if quick else 300)  # sub-ms: many repeats for a stable median
    t_s_lu = timeit(lambda: flu.solve(b), repeat=50 if quick else 300)
    add(f"diffusion_solve[{name}]", n, 1e3 * t_s, "ms", baseline=1e3 * t_s_lu)

    for k in (100,) if quick else (100, 300):
        t_e = timeit(lambda: SpectralBasis(L, k), repeat=1, warmup=0)
        v0 = np.random.default_rng(0).standard_normal(n)
        t_e_ref = timeit(
            lambda: spla.eigsh(L.C, k=k, M=L.M, sigma=-1e-6 * float(np.mean(L.C.diagonal() / L.mass)), v0=v0),
            repeat=1,
            warmup=0,
        )
        add(f"eigenpairs_{k}[{name}]", n, 1e3 * t_e, "ms", baseline=1e3 * t_e_ref)

    try:
        from ..wos.bench import benchmark_wos
    except ImportError:
        return recs
    rng = np.random.default_rng(1)
    res = benchmark_wos(cloud, n_queries=32 if quick else 200, n_walks=256, rng=rng)
    add(f"wos_ms_per_query_256walks[{name}]", n, float(res["ms_per_query"]), "ms",
        baseline=res.get("baseline_ms_per_query"))
    # every walk must finish: in the epsilon-shell or by an exact escape to infinity (must be 1.0)
    add(f"wos_fraction_finished[{name}]", n, float(res["fraction_finished"]), "fraction", higher_is_better=True)
    add(f"wos_fraction_terminated_on_surface[{name}]", n, float(res["fraction_terminated"]), "fraction",
        higher_is_better=True)
    add(f"wos_mean_steps_per_walk[{name}]", n, float(res["mean_steps"]), "steps")
    return recs


def geodesic_accuracy(n: int = 10000, sources=(0, 500, 7777), seed: int = 1) -> list[BenchRecord]:
    """Mean relative error of heat-method geodesics against great circles on unit spheres
    (Fibonacci and uniformly random sampling), and the same for potpourri3d as a reference."""
    import potpourri3d as pp3d

    from ..diffusion.geodesic import GeodesicSolver
    from ..geometry.pointcloud import PointCloud

    i = np.arange(n) + 0.5
    phi, th = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    fib = np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]
    rnd = np.random.default_rng(seed).standard_normal((n, 3))
    rnd /= np.linalg.norm(rnd, axis=1, keepdims=True)
    out = []
    for name, P in (("fibonacci", fib), ("uniform_random", rnd)):
        solver = GeodesicSolver(PointCloud(P))
        ref = pp3d.PointCloudHeatSolver(P)
        errs, errs_ref = [], []
        for s in sources:
            true = np.arccos(np.clip(P @ P[s], -1, 1))
            m = true > 0.05
            errs.append(np.mean(np.abs(solver.distance([s])[m] - true[m]) / true[m]))
            errs_ref.append(np.mean(np.abs(ref.compute_distance(s)[m] - true[m]) / true[m]))
        out.append(BenchRecord(SUITE, f"geodesic_mean_rel_error[sphere_{name}_{n // 1000}k]", n, float(np.mean(errs)),
                               "fraction", baseline=float(np.mean(errs_ref))))
    return out


def run(quick: bool = False, data_dir: Path | None = None) -> list[BenchRecord]:
    sizes = (3000, 12000) if quick else (3000, 6000, 12000)
    records: list[BenchRecord] = [] if quick else geodesic_accuracy()
    for n in sizes:
        records += _cloud_records(f"bumpy_ellipsoid_{n // 1000}k", bench_cloud_points(n), quick)
    if data_dir is not None and (Path(data_dir) / "bun270_X.ply").exists() and not quick:
        from ..geometry.io import load
        from ..geometry.shapes import farthest_point_sampling

        bunny = load(Path(data_dir) / "bun270_X.ply")
        # farthest-point sub-sampling keeps the sampling even (random choice leaves gaps that
        # inflate the WoS covering radius)
        sel = farthest_point_sampling(bunny.points, min(12000, bunny.n_points))
        records += _cloud_records("bun270_X_12k", bunny.points[np.sort(sel)], quick)
    return records
