"""Deterministic, differentiable surface distance and geodesic progress near a point cloud:
Gaussian kernel regression over the ``k`` nearest surface samples (used by teleoperation to
hold the progress and by iLQR for smooth costs and exact gradients).

With the nearest samples ``q_i`` (normals ``n_i``, progress ``s_i``) of a query ``x`` and the
normalised weights ``w_i = exp(-|x - q_i|^2 / 2 sigma^2) / sum_j exp(-|x - q_j|^2 / 2 sigma^2)``::

    d(x) = sum_i w_i n_i . (x - q_i)          (point-to-tangent-plane distance, smoothed)
    s(x) = sum_i w_i s_i
    grad w_i = w_i (q_i - q_bar) / sigma^2,   q_bar = sum_j w_j q_j
    grad d = sum_i w_i n_i + sum_i grad w_i  n_i . (x - q_i)
    grad s = sum_i w_i (q_i - q_bar)(s_i - s) / sigma^2

Near a smooth surface ``grad d`` is the normal (the local z-axis of the orientation field)
and ``grad s`` points along local x with magnitude ``1 / L`` (L the geodesic length between
the keypoints), which is what the thesis uses as cost gradients (Sec. 6.3.3, Fig. 6.4C).
The weights depend only on the lateral spread of the neighbours, so the regression stays
smooth at any height above the surface.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_points, check_int, check_positive
from ..errors import InputError

__all__ = ["SmoothedSurface"]


class SmoothedSurface:
    """Kernel-smoothed signed distance and progress of an orientation field's surface.

    Args:
        field: an :class:`~heatfields.fields.OrientationField` (its cloud, normals and
            :attr:`~heatfields.fields.OrientationField.progress`).
        k: neighbours per query.
        sigma: kernel width [m] (default the cloud spacing ``h``).
    """

    def __init__(self, field, *, k: int = 12, sigma: float | None = None):
        if not hasattr(field, "cloud") or not hasattr(field, "progress"):
            raise InputError(f"SmoothedSurface takes an OrientationField, got {type(field).__name__}")
        self.field = field
        self.cloud = field.cloud
        self.k = check_int(k, "k", minimum=1)
        self.sigma = check_positive(self.cloud.h if sigma is None else sigma, "sigma")
        self.points = self.cloud.points
        self.normals = self.cloud.normals
        self.s = np.asarray(field.progress, dtype=np.float64)

    def __call__(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(d (Q,), grad_d (Q, 3), s (Q,), grad_s (Q, 3))`` at queries ``x`` ``(Q, 3)`` [m]."""
        X = as_points(x, "query points")
        k = min(self.k, self.cloud.n_points)
        _, idx = self.cloud.tree.query(X, k=k)
        idx = np.asarray(idx).reshape(X.shape[0], k)
        q = self.points[idx]  # (Q, k, 3)
        n = self.normals[idx]
        s = self.s[idx]
        r = X[:, None, :] - q
        r2 = np.einsum("qkj,qkj->qk", r, r)
        e = np.exp(-(r2 - r2.min(axis=1, keepdims=True)) / (2.0 * self.sigma**2))
        w = e / e.sum(axis=1, keepdims=True)
        qbar = np.einsum("qk,qkj->qj", w, q)
        dw = w[..., None] * (q - qbar[:, None, :]) / self.sigma**2  # (Q, k, 3)
        off = np.einsum("qkj,qkj->qk", n, r)
        d = np.einsum("qk,qk->q", w, off)
        gd = np.einsum("qk,qkj->qj", w, n) + np.einsum("qkj,qk->qj", dw, off)
        sv = np.einsum("qk,qk->q", w, s)
        gs = np.einsum("qkj,qk->qj", dw, s)
        return d, gd, sv, gs
