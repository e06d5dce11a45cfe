"""Coverage targets on shapes: the X band and Gaussian blobs."""

from __future__ import annotations

import numpy as np

from ..._validation import as_finite_array, as_points, as_rng, check_positive
from ...errors import InputError
from .sampling import farthest_point_sampling

__all__ = ["x_target", "blob_target"]


def x_target(points, *, view=(0.0, 0.0, 1.0), center=None, half_size=None, width=None, front_only: bool = False) -> np.ndarray:
    """Binary "X" target ``(N,)`` (1 on two diagonal bands, 0 elsewhere) as seen along ``view``.

    Points are projected on the plane orthogonal to ``view`` (unit vector), with in-plane axes
    ``(e1, e2)``; a point is in the X when ``|a| <= half_size``, ``|b| <= half_size`` and
    ``min(|a - b|, |a + b|) / sqrt(2) <= width / 2`` with ``(a, b)`` its in-plane coordinates
    relative to ``center``.

    Args:
        points: ``(N, 3)`` [m].
        view: viewing direction ``(3,)`` (from the surface toward the viewer).
        center: ``(3,)`` [m]; default the centroid.
        half_size: half the side of the X [m]; default 0.6 x the half extent of the projection.
        width: band width [m]; default ``0.25 * half_size``.
        front_only: keep only points on the viewer's side, ``(p - center) . view >= 0`` (for
            closed shapes, so the X is drawn on one side only).
    """
    P = as_points(points, "points")
    z = as_finite_array(view, "view", shape=(3,))
    z = z / np.linalg.norm(z)
    e1 = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(z, e1)
    c = P.mean(axis=0) if center is None else as_finite_array(center, "center", shape=(3,))
    d = P - c
    a, b = d @ e1, d @ e2
    if half_size is None:
        half_size = 0.6 * 0.5 * min(np.ptp(a), np.ptp(b))
    half_size = check_positive(half_size, "half_size")
    width = 0.25 * half_size if width is None else check_positive(width, "width")
    inside = (np.abs(a) <= half_size) & (np.abs(b) <= half_size)
    band = np.minimum(np.abs(a - b), np.abs(a + b)) / np.sqrt(2.0) <= width / 2
    m = inside & band
    if front_only:
        m &= d @ z >= 0
    return m.astype(np.float64)


def blob_target(points, centers, sigma: float) -> np.ndarray:
    """Smooth multimodal target ``(N,)``: ``max_k exp(-|p - c_k|^2 / (2 sigma^2))`` in [0, 1].

    Args:
        points: ``(N, 3)`` [m]; centers: ``(K, 3)`` blob centres [m]; sigma: blob width [m].
    """
    P = as_points(points, "points")
    C = as_points(centers, "centers")
    sigma = check_positive(sigma, "sigma")
    d2 = np.sum((P[:, None, :] - C[None, :, :]) ** 2, axis=2)
    return np.exp(-d2.min(axis=1) / (2.0 * sigma * sigma))


def _make_target(spec, P, N, rng, *, closed, view):
    if spec is None:
        return None
    if isinstance(spec, str):
        if spec == "x":
            return x_target(P, view=view, center=None, front_only=closed)
        if spec == "blobs":
            g = as_rng(0 if rng is None else rng)
            idx = farthest_point_sampling(P, 3, start=int(g.integers(P.shape[0])))
            diag = float(np.linalg.norm(np.ptp(P, axis=0)))
            return blob_target(P, P[idx], 0.08 * diag)
        raise InputError(f"target must be None, 'x', 'blobs', a callable or an (N,) array, got {spec!r}")
    if callable(spec):
        w = np.asarray(spec(P, N), dtype=np.float64)
    else:
        w = np.asarray(spec, dtype=np.float64)
    if w.shape != (P.shape[0],):
        raise InputError(f"target weights must have shape ({P.shape[0]},), got {w.shape}")
    return np.clip(w, 0.0, 1.0)
