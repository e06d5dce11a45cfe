"""Shape and validity checks for Lie-group arrays (shared by :mod:`heatfields.lie`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError

__all__ = ["as_vectors", "as_rotations", "as_poses", "as_quaternions", "ORTHO_ATOL"]

#: Default tolerance on ``max |R^T R - I|`` and ``|det R - 1|`` for a matrix to count as a rotation.
ORTHO_ATOL = 1e-6


def as_vectors(x: Any, dim: int, name: str) -> np.ndarray:
    """Finite float array of shape ``(*, dim)``."""
    arr = as_finite_array(x, name)
    if arr.ndim < 1 or arr.shape[-1] != dim:
        raise InputError(f"{name} must have shape (*, {dim}), got {arr.shape}")
    return arr


def _det3(A: np.ndarray) -> np.ndarray:
    """Determinants ``(*)`` of ``(*, 3, 3)`` matrices by the rule of Sarrus (cofactors of the
    first row): vectorised, ~20x faster than a batched LU for many small matrices."""
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def as_rotations(R: Any, name: str = "R", *, atol: float = ORTHO_ATOL) -> np.ndarray:
    """Finite ``(*, 3, 3)`` array of proper rotation matrices (orthonormal, det = +1).

    Raises :class:`InputError` naming the worst violation when a matrix is not a rotation
    (within ``atol`` on ``max |R^T R - I|`` and on ``|det R - 1|``).
    """
    arr = as_finite_array(R, name)
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise InputError(f"{name} must have shape (*, 3, 3), got {arr.shape}")
    if arr.size:
        gram = np.einsum("...ji,...jk->...ik", arr, arr)
        err = np.abs(gram - np.eye(3)).max(axis=(-2, -1))
        det = _det3(arr)
        bad = (err > atol) | (np.abs(det - 1.0) > atol)
        if np.any(bad):
            k = int(np.flatnonzero(bad.ravel())[0])
            raise InputError(
                f"{name} contains {int(np.count_nonzero(bad))} matrix(es) that are not rotations "
                f"(first at flat index {k}: max|R^T R - I| = {err.ravel()[k]:.3g}, det = {det.ravel()[k]:.6g}; "
                f"tolerance {atol:g}); re-orthonormalise them first, e.g. with heatfields.lie.project_to_so3"
            )
    return arr


def as_poses(T: Any, name: str = "T", *, atol: float = ORTHO_ATOL) -> np.ndarray:
    """Finite ``(*, 4, 4)`` array of homogeneous rigid transforms (rotation block, last row 0 0 0 1)."""
    arr = as_finite_array(T, name)
    if arr.ndim < 2 or arr.shape[-2:] != (4, 4):
        raise InputError(f"{name} must have shape (*, 4, 4), got {arr.shape}")
    if arr.size:
        last = arr[..., 3, :]
        bad = np.abs(last - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1) > atol
        if np.any(bad):
            raise InputError(
                f"{name} contains {int(np.count_nonzero(bad))} matrix(es) whose last row is not [0, 0, 0, 1]; "
                "give homogeneous transforms [[R, p], [0, 1]]"
            )
        as_rotations(arr[..., :3, :3], f"{name}[..., :3, :3]", atol=atol)
    return arr


def as_quaternions(q: Any, name: str = "q", *, min_norm: float = 1e-12) -> np.ndarray:
    """Finite ``(*, 4)`` quaternions (x, y, z, w), returned normalised to unit length.

    A quaternion with norm below ``min_norm`` (the zero quaternion) is refused.
    """
    arr = as_vectors(q, 4, name)
    n = np.linalg.norm(arr, axis=-1)
    if np.any(n < min_norm):
        raise InputError(
            f"{name} contains {int(np.count_nonzero(n < min_norm))} zero (or near-zero, norm < {min_norm:g}) "
            "quaternion(s); a rotation needs a non-zero quaternion (x, y, z, w)"
        )
    return arr / n[..., None]
