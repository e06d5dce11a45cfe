"""Walk-on-Spheres benchmark on a point cloud, for ``heatfields bench core`` (Table B.3).

:func:`benchmark_wos` times :meth:`WalkOnSpheres.estimate` at query points placed off the
surface along the outward normals and returns plain numbers. Timings are medians over
``repeat`` runs after a warm-up call (numba compilation excluded); the caller decides what
to compare them with.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from .._numba import HAVE_NUMBA
from .._validation import as_rng, check_int
from ..errors import InputError
from .scene import Scene
from .solver import WalkOnSpheres

__all__ = ["benchmark_wos", "benchmark_queries"]


def benchmark_queries(cloud, n_queries: int, rng=None, distances=None) -> np.ndarray:
    """``(n_queries, 3)`` query points [m]: random samples of ``cloud`` moved along their
    (outward) normals by a distance uniform in ``distances = (lo, hi)`` [m]; default
    ``(rho / 8, rho / 2)`` with ``rho`` the cloud's bounding radius (about 1-4 cm for a
    15 cm object, the setting of the thesis' Table B.3 and of the issue's target)."""
    gen = as_rng(rng)
    n_queries = check_int(n_queries, "n_queries", minimum=1)
    P = cloud.points
    c = 0.5 * (P.min(axis=0) + P.max(axis=0))
    rho = float(np.sqrt(np.max(np.sum((P - c) ** 2, axis=1))))
    lo, hi = (rho / 8.0, rho / 2.0) if distances is None else (float(distances[0]), float(distances[1]))
    if not (0 <= lo <= hi):
        raise InputError(f"distances must be (lo, hi) with 0 <= lo <= hi [m], got {distances}")
    idx = gen.integers(0, P.shape[0], n_queries)
    return P[idx] + cloud.normals[idx] * gen.uniform(lo, hi, n_queries)[:, None]


def benchmark_wos(cloud, n_queries: int = 200, n_walks: int = 256, rng=0, *, distances=None, epsilon=None,
                  repeat: int = 3, backend: str = "auto", compare_numpy: bool = True) -> dict:
    """Time Walk on Spheres against a point cloud (exterior problem, scalar data).

    Args:
        cloud: a :class:`~heatfields.geometry.pointcloud.PointCloud`.
        n_queries: query points (placed by :func:`benchmark_queries`).
        n_walks: walks per query (Table B.3 uses 256).
        rng: seed or Generator for the query points and the walks.
        distances: ``(lo, hi)`` query distance range [m] (default from the cloud's size).
        epsilon: shell width [m] (default 2 h, as in Table B.3).
        repeat: timed runs (the median is reported).
        backend: solver backend ("auto", "numba", "numpy").
        compare_numpy: also time the vectorised numpy path on the same queries and walks (one
            batched k-d tree query per step over all live walkers), reported as
            ``baseline_ms_per_query`` (it traces the same walks, so it is the like-for-like
            baseline of the compiled kernel).

    Returns:
        dict with ``ms_per_query`` (median) and ``ms_per_query_min``, ``setup_ms`` (solver
        construction: covering radius, k-d trees, far-field grid), ``warmup_s`` (first call,
        including any compilation), ``fraction_terminated`` (walks that reached the surface),
        ``fraction_escaped`` (walks that left to infinity, exact exterior treatment),
        ``fraction_capped`` (safety cap; 0 when all is well), ``fraction_finished``
        (terminated + escaped; must be 1.0), ``mean_steps`` (moves per walk),
        ``steps_terminated``, ``steps_escaped``, ``baseline_ms_per_query`` (numpy path, or
        None), ``warnings`` (messages raised while setting up, e.g. a clipped covering radius
        for a cloud with holes wider than epsilon; they are re-emitted), and the setting
        (``n_points``, ``h``, ``epsilon``, ``covering_radius``, ``ball_radius``, ``backend``,
        ``threads``).
    """
    gen = as_rng(rng)
    n_walks = check_int(n_walks, "n_walks", minimum=1)
    repeat = check_int(repeat, "repeat", minimum=1)
    X = benchmark_queries(cloud, n_queries, gen, distances)
    data = np.ascontiguousarray(cloud.points[:, 2])
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solver = WalkOnSpheres(Scene().add(cloud, data), epsilon=epsilon, backend=backend)
    setup = time.perf_counter() - t0
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=2)
    t0 = time.perf_counter()
    solver.estimate(X[: min(4, X.shape[0])], min(n_walks, 8), rng=0)
    warm = time.perf_counter() - t0
    seed = int(gen.integers(0, 2**31))
    times = []
    res: Any = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = solver.estimate(X, n_walks, rng=seed)
        times.append(time.perf_counter() - t0)
    out = {
        "n_points": int(cloud.n_points),
        "h": float(cloud.h),
        "epsilon": float(solver.epsilon[0]),
        "covering_radius": float(solver.covering_radius[0]),
        "ball_radius": float(solver.radius),
        "n_queries": int(X.shape[0]),
        "n_walks": n_walks,
        "backend": solver.backend,
        "threads": _threads() if solver.backend == "numba" else 1,
        "ms_per_query": 1e3 * float(np.median(times)) / X.shape[0],
        "ms_per_query_min": 1e3 * float(np.min(times)) / X.shape[0],
        "setup_ms": 1e3 * setup,
        "warmup_s": warm,
        "baseline_ms_per_query": None,
        "warnings": [str(w.message) for w in caught],
    }
    out.update(res.summary())
    out["fraction_finished"] = out["fraction_terminated"] + out["fraction_escaped"]
    if compare_numpy and solver.backend != "numpy":
        solver.backend = "numpy"
        t0 = time.perf_counter()
        solver.estimate(X, n_walks, rng=seed)
        out["baseline_ms_per_query"] = 1e3 * (time.perf_counter() - t0) / X.shape[0]
        solver.backend = out["backend"]
    return out


def _threads() -> int:
    if not HAVE_NUMBA:
        return 1
    import numba

    return int(numba.get_num_threads())
