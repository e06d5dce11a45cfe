"""Streamlines of the local x-axis: "track the local x-direction of the local frames" (the
reference trajectories of Fig. 6.5 and the geodesic-shooting warm start of Fig. 6.4C)."""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, check_int, check_positive
from ..errors import InputError

__all__ = ["surface_streamline", "resample_by_arclength", "trajectory_rmse"]


def surface_streamline(field, x0, *, step: float | None = None, n_steps: int = 400, end: float = 0.95,
                       axis: int = 0) -> np.ndarray:
    """Follow a local axis (default x) of the surface frames on the surface itself.

    Each step moves ``step`` [m] (default ``h``) along the axis of the nearest surface point's
    frame and projects back onto that point's tangent plane (no Walk on Spheres: deterministic
    and cheap). Stops after ``n_steps`` or when the nearest point's progress reaches ``end``.

    Args:
        field: an :class:`~heatfields.fields.OrientationField`.
        x0: ``(3,)`` start position [m] (snapped onto the surface first).

    Returns:
        ``(T, 3)`` positions [m].
    """
    X = as_finite_array(x0, "x0", shape=(3,))
    h = field.cloud.h
    d = check_positive(step, "step") if step is not None else h
    n_steps = check_int(n_steps, "n_steps", minimum=1)
    if axis not in (0, 1, 2):
        raise InputError(f"axis must be 0, 1 or 2, got {axis!r}")
    P, N, F = field.cloud.points, field.cloud.normals, field.surface_frames
    tree = field.cloud.tree  # one-point queries go to scipy (spatial.SMALL_BATCH)
    track_progress = field.keypoints is not None
    prog = field.progress if track_progress else np.zeros(0)
    i = int(tree.query(X, k=1)[1])
    x = X - np.dot(X - P[i], N[i]) * N[i]
    out = [x.copy()]
    for _ in range(n_steps):
        x = x + d * F[i, :, axis]
        i = int(tree.query(x, k=1)[1])
        x = x - np.dot(x - P[i], N[i]) * N[i]
        out.append(x.copy())
        if track_progress and prog[i] >= end:
            break
    return np.asarray(out)


def resample_by_arclength(T, n: int = 100) -> np.ndarray:
    """``(n, 3)`` points evenly spaced along the polyline ``T`` ``(M, 3)`` by arc length."""
    T = as_finite_array(T, "T")
    if T.ndim != 2 or T.shape[1] != 3 or T.shape[0] < 2:
        raise InputError(f"T must be a polyline of shape (M >= 2, 3), got {T.shape}")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(T, axis=0), axis=1))])
    if s[-1] <= 0:
        return np.repeat(T[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], check_int(n, "n", minimum=2))
    return np.stack([np.interp(u, s, T[:, k]) for k in range(3)], axis=1)


def trajectory_rmse(T, reference, n: int = 100) -> float:
    """Root-mean-square distance [m] between two trajectories resampled to ``n`` points by
    arc length (the metric of Fig. 6.5 C-E)."""
    A = resample_by_arclength(T, n)
    B = resample_by_arclength(reference, n)
    return float(np.sqrt(np.mean(np.sum((A - B) ** 2, axis=1))))
