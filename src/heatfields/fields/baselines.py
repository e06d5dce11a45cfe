"""Baselines for local frames (App. B.2.3, Fig. B.5-B.7), each isolating one component of
the diffused orientation field.

* **Nearest frame** (Fig. B.5): keep the diffused surface field, replace workspace diffusion
  by the frame of the nearest surface point. Discontinuous wherever nearby workspace points
  project to distant surface points.
* **Vector projection** (Fig. B.6): replace surface diffusion by the weighted sum of unit
  vectors from the point to the keypoints, projected to the tangent plane. Has spurious
  sources and sinks where that sum is normal to the surface.
* **Euclidean diffusion** (Fig. B.7): diffuse the keypoints in free space (ignoring the
  surface), take the gradient, project it to the tangent plane. Smooth but cuts across
  concavities.

Every function returns right-handed orthonormal frames ``(Q, 3, 3)`` (columns x, y, z) and
a ``(Q,)`` bool mask of singular points (where the x-direction vanished and was filled from
the nearest regular point, see :func:`~heatfields.fields.frames_from_directions`).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_points, check_positive
from ..errors import InputError
from .surface import frames_from_directions

__all__ = [
    "nearest_frame_baseline",
    "vector_projection_directions",
    "vector_projection_frames",
    "euclidean_diffusion_directions",
    "euclidean_diffusion_frames",
]


def nearest_frame_baseline(field, x) -> np.ndarray:
    """``(Q, 3, 3)`` frames of the nearest surface points of ``x`` ``(Q, 3)`` [m] (Fig. B.5)."""
    return field.nearest_frames(x)



def _queries(field, x, normals, keypoint_positions, keypoint_values):
    """Query points ``X`` (default the cloud), their normals (default: of the nearest surface
    point) and the keypoint positions / values of the field (or the overrides)."""
    X = field.cloud.points if x is None else as_points(x, "x")
    if normals is None:
        _, i = field.cloud.nearest(X)
        normals = field.cloud.normals[i]
    n = as_finite_array(normals, "normals", shape=(X.shape[0], 3))
    P, v = _kp(field, keypoint_positions, keypoint_values)
    return X, n, P, v

def _kp(field, keypoint_positions, keypoint_values):
    if keypoint_positions is None:
        P = field.cloud.points[field.keypoints.indices]
        v = field.keypoints.values
    else:
        P = as_points(keypoint_positions, "keypoint_positions")
        v = as_finite_array(keypoint_values, "keypoint_values", shape=(P.shape[0],))
    return P, v


def vector_projection_directions(x, keypoint_positions, keypoint_values) -> np.ndarray:
    """Unprojected direction ``sum_k v_k (p_k - x) / |p_k - x|`` ``(Q, 3)``: towards goal
    keypoints (``v_k > 0``) and away from start keypoints (``v_k < 0``)."""
    X = as_points(x, "x")
    P = as_points(keypoint_positions, "keypoint_positions")
    v = as_finite_array(keypoint_values, "keypoint_values", shape=(P.shape[0],))
    d = P[None, :, :] - X[:, None, :]
    r = np.linalg.norm(d, axis=2, keepdims=True)
    unit = np.where(r > 0, d / np.where(r > 0, r, 1.0), 0.0)
    return np.einsum("qkj,k->qj", unit, v)


def vector_projection_frames(field, x=None, normals=None, *, keypoint_positions=None, keypoint_values=None):
    """Vector-projection baseline frames (Fig. B.6).

    Args:
        field: an :class:`~heatfields.fields.OrientationField` (for its keypoints and surface).
        x: ``(Q, 3)`` points [m]; default the surface points.
        normals: ``(Q, 3)`` tangent-plane normals (the gradient of the distance field); default
            the normal of the nearest surface point (exact on the surface).
        keypoint_positions, keypoint_values: override the field's keypoints.

    Returns:
        ``(frames (Q, 3, 3), singular (Q,))``.
    """
    X, n, P, v = _queries(field, x, normals, keypoint_positions, keypoint_values)
    D = vector_projection_directions(X, P, v)
    return frames_from_directions(D, n, X)


def euclidean_diffusion_directions(x, keypoint_positions, keypoint_values, tau: float) -> np.ndarray:
    """Gradient direction ``(Q, 3)`` of the free-space heat solution
    ``u(x) = sum_k v_k exp(-|x - p_k|^2 / (4 tau))`` (the R^3 heat kernel, Eq. 2.18, up to a
    constant) from point sources ``v_k`` at ``p_k``.

    The gradient is ``sum_k v_k (p_k - x) / (2 tau) exp(...)``; the exponents are shifted by
    their maximum per query so that distant points keep a direction instead of underflowing
    (only the direction is used).
    """
    X = as_points(x, "x")
    P = as_points(keypoint_positions, "keypoint_positions")
    v = as_finite_array(keypoint_values, "keypoint_values", shape=(P.shape[0],))
    tau = check_positive(tau, "tau")
    d = P[None, :, :] - X[:, None, :]
    a = -np.sum(d * d, axis=2) / (4.0 * tau)
    w = np.exp(a - a.max(axis=1, keepdims=True)) * v[None, :]
    return np.einsum("qkj,qk->qj", d, w)


def euclidean_diffusion_frames(field, x=None, normals=None, *, tau: float | None = None, keypoint_positions=None, keypoint_values=None):
    """Euclidean-diffusion baseline frames (Fig. B.7): free-space diffusion of the keypoints,
    gradient projected to the tangent plane given by ``normals`` (default: the nearest
    surface normal; the thesis uses the WoS-extended normal, i.e. the z-axis of
    :meth:`OrientationField.frames`, which you can pass here).

    ``tau`` defaults to the field's diffusion time ``beta * h**2``.

    Returns:
        ``(frames (Q, 3, 3), singular (Q,))``.
    """
    X, n, P, v = _queries(field, x, normals, keypoint_positions, keypoint_values)
    if P.shape[0] == 0:
        raise InputError("the Euclidean baseline needs at least one keypoint")
    D = euclidean_diffusion_directions(X, P, v, field.tau if tau is None else tau)
    return frames_from_directions(D, n, X)
