"""Timing helpers shared by the experiments (Table B.3) and the benchmark suites.

``timeit`` is the one wall-clock helper (median of repeats after a warm-up),
``banana_points`` the procedural cloud of the size sweeps, and ``preprocessing_timings`` one
full orientation-field preprocessing pass from raw points, stage by stage.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..fields import OrientationField

__all__ = ["timeit", "banana_points", "preprocessing_timings"]


def timeit(fn: Callable[[], object], repeat: int = 5, number: int = 1, warmup: int = 1) -> float:
    """Median wall time of ``fn`` in seconds over ``repeat`` runs of ``number`` calls, after
    ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return float(np.median(times))


def banana_points(n: int, seed: int = 0) -> np.ndarray:
    """A banana-like cloud of ``n`` points ``(n, 3)`` [m] (the procedural shape, jittered samples)."""
    from ..geometry import shapes

    return np.asarray(shapes.banana(n, rng=seed).points)


def preprocessing_timings(P: np.ndarray, keypoints="auto") -> tuple[dict[str, float], OrientationField]:
    """One full preprocessing pass from raw points ``P`` ``(N, 3)``: returns the wall time of
    each stage [s] (``cloud`` (k-d tree + kNN), ``normals``, ``boundary``, then the
    orientation field's ``laplacian``, ``factorisation``, ``keypoints``, ``diffusion``,
    ``surface_frames`` and the geodesic ``progress``) and the built
    :class:`heatfields.fields.OrientationField`."""
    from ..fields import OrientationField
    from ..geometry.pointcloud import PointCloud

    t: dict[str, float] = {}
    t0 = time.perf_counter()
    cloud = PointCloud(P)
    cloud.knn  # noqa: B018 (lazy property: builds the k-d tree and the neighbour lists)
    t["cloud"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cloud.normals  # noqa: B018
    t["normals"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cloud.boundary  # noqa: B018
    t["boundary"] = time.perf_counter() - t0
    field = OrientationField(cloud, keypoints=keypoints, beta=1000.0, disconnected="keypoint_piece")
    field.progress  # noqa: B018 (geodesic progress, the primitives' phase signal, computed lazily)
    for k in ("laplacian", "factorisation", "keypoints", "diffusion", "surface_frames", "progress"):
        t[k] = field.timings.get(k, 0.0)
    return t, field
