"""Squared maximum mean discrepancy between pose sets with the SE(3) heat kernel (Eq. 5.1).

``MMD^2(X, Y) = 1/n^2 sum k(x_i, x_j) - 2/(n m) sum k(x_i, y_j) + 1/m^2 sum k(y_i, y_j)``,
with optional non-negative weights (normalised to sum 1) on either set. Zero when the two
weighted sets are equal, non-negative because the kernel is positive definite.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError
from ..lie import SE3HeatKernel, as_poses

__all__ = ["mmd2", "mmd2_grad"]


def _set(X: Any, name: str) -> np.ndarray:
    A = as_poses(X, name)
    if A.ndim != 3 or A.shape[0] == 0:
        raise InputError(f"{name} must be a non-empty (n, 4, 4) array of poses, got shape {A.shape}")
    return A


def _weights(w: Any | None, n: int, name: str) -> np.ndarray:
    if w is None:
        return np.full(n, 1.0 / n)
    a = as_finite_array(w, name, shape=(n,))
    if np.any(a < 0) or a.sum() <= 0:
        raise InputError(f"{name} must be non-negative with a positive sum")
    return a / a.sum()


def mmd2(X: Any, Y: Any, kernel: SE3HeatKernel, *, x_weights: Any | None = None, y_weights: Any | None = None) -> float:
    """Squared MMD (Eq. 5.1, with the constant ``z(q)`` included) between pose sets ``(n, 4, 4)``, ``(m, 4, 4)``."""
    A, B = _set(X, "X"), _set(Y, "Y")
    a, b = _weights(x_weights, len(A), "x_weights"), _weights(y_weights, len(B), "y_weights")
    return float(a @ kernel.gram(A) @ a - 2.0 * a @ kernel.gram(A, B) @ b + b @ kernel.gram(B) @ b)


def mmd2_grad(X: Any, Y: Any, kernel: SE3HeatKernel, *, x_weights: Any | None = None,
              y_weights: Any | None = None) -> np.ndarray:
    """Gradient of :func:`mmd2` w.r.t. body twists of each pose of ``X``: ``(n, 6)`` ordered (v, omega).

    Row ``i`` is ``d MMD^2(X with X_i -> X_i Exp(xi^), Y) / d xi`` at ``xi = 0``.
    """
    A, B = _set(X, "X"), _set(Y, "Y")
    a, b = _weights(x_weights, len(A), "x_weights"), _weights(y_weights, len(B), "y_weights")
    gxx = kernel.grad_twist(A[:, None], A[None, :])  # (n, n, 6); zero on the diagonal
    gxy = kernel.grad_twist(A[:, None], B[None, :])  # (n, m, 6)
    # d/dx_i of sum_jk a_j a_k k(x_j, x_k) = 2 a_i sum_k a_k grad_1 k(x_i, x_k) (symmetric kernel)
    return 2.0 * a[:, None] * (np.einsum("k,ikd->id", a, gxx) - np.einsum("k,ikd->id", b, gxy))
