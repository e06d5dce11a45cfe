"""Unit quaternions in scipy's (x, y, z, w) order: conversions, products, hemisphere
alignment, geodesic angles, the weighted Markley mean (Eq. 6.4-6.6) and the spin(3)
logarithm / exponential (Eq. B.5-B.6).

Conversions go through :class:`scipy.spatial.transform.Rotation`. Every function is batched
over leading axes. Quaternions given as input are normalised; the zero quaternion (and NaN)
raises :class:`heatfields.errors.InputError`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from .._validation import as_finite_array
from ..errors import InputError
from .so3 import _coef_A
from .validation import as_quaternions, as_rotations, as_vectors

__all__ = [
    "quat_from_matrix",
    "quat_to_matrix",
    "quat_multiply",
    "quat_conjugate",
    "quat_align",
    "quat_angle",
    "quat_log",
    "quat_exp",
    "QuaternionMean",
    "markley_mean",
]


def quat_from_matrix(R: Any) -> np.ndarray:
    """Unit quaternions ``(*, 4)`` (x, y, z, w) with ``w >= 0`` of rotation matrices ``(*, 3, 3)``."""
    A = as_rotations(R, "R")
    q = Rotation.from_matrix(A.reshape(-1, 3, 3)).as_quat().reshape(A.shape[:-2] + (4,))
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_to_matrix(q: Any) -> np.ndarray:
    """Rotation matrices ``(*, 3, 3)`` of quaternions ``(*, 4)`` (x, y, z, w; normalised first)."""
    Q = as_quaternions(q, "q")
    return Rotation.from_quat(Q.reshape(-1, 4)).as_matrix().reshape(Q.shape[:-1] + (3, 3))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quat_multiply(a: Any, b: Any) -> np.ndarray:
    """Hamilton product ``a * b`` (rotation ``a`` after ``b``: ``R(a b) = R(a) R(b)``); shapes broadcast."""
    return _qmul(as_quaternions(a, "a"), as_quaternions(b, "b"))


def quat_conjugate(q: Any) -> np.ndarray:
    """Conjugate (= inverse of a unit quaternion) ``(-x, -y, -z, w)``."""
    Q = as_quaternions(q, "q")
    return Q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_align(q: Any, reference: Any | None = None) -> np.ndarray:
    """Flip signs so each quaternion lies in the hemisphere of ``reference`` (``q . ref >= 0``).

    ``q`` has shape ``(*, 4)``; ``reference`` broadcasts against it (e.g. ``(4,)``). When
    ``reference`` is None each quaternion is put in the ``w >= 0`` hemisphere. ``q`` and ``-q``
    are the same rotation, so this never changes the rotation, only the representative.
    """
    Q = as_quaternions(q, "q")
    if reference is None:
        d = Q[..., 3]
    else:
        ref = as_quaternions(reference, "reference")
        d = np.sum(Q * ref, axis=-1)
    return np.where((d < 0)[..., None], -Q, Q)


def quat_angle(a: Any, b: Any | None = None) -> np.ndarray:
    """Geodesic rotation angle [rad] in ``[0, pi]`` between ``a`` and ``b`` (of ``a`` if ``b`` is None).

    Sign-invariant (``q`` and ``-q`` give the same angle); computed as
    ``2 atan2(|vec(r)|, |w(r)|)`` with ``r = conj(a) b``, accurate near 0 and pi.
    """
    A = as_quaternions(a, "a")
    r = A if b is None else _qmul(A * np.array([-1.0, -1.0, -1.0, 1.0]), as_quaternions(b, "b"))
    return 2.0 * np.arctan2(np.linalg.norm(r[..., :3], axis=-1), np.abs(r[..., 3]))


def quat_log(q: Any) -> np.ndarray:
    """spin(3) logarithm (Eq. B.6): the pure quaternion ``u phi`` ``(*, 3)``, ``phi = arccos(w)``.

    ``phi`` is **half** the rotation angle, in ``[0, pi]``; ``q`` and ``-q`` have different
    logarithms, so align hemispheres first (:func:`quat_align`) when that matters. Computed as
    ``atan2(|v|, w) v / |v|`` with the Taylor branch of ``phi / sin(phi)`` at small ``|v|``.
    For ``q = (0, 0, 0, -1)`` (``phi = pi``, axis undefined) ``(pi, 0, 0)`` is returned.
    """
    Q = as_quaternions(q, "q")
    v, w = Q[..., :3], Q[..., 3]
    s = np.linalg.norm(v, axis=-1)
    phi = np.arctan2(s, w)
    out = v / _coef_A(phi)[..., None]  # phi / sin(phi) * v, since |v| = sin(phi)
    degenerate = (s < 1e-300) & (w < 0)
    if np.any(degenerate):
        out[degenerate] = np.array([np.pi, 0.0, 0.0])
    return out


def quat_exp(u: Any) -> np.ndarray:
    """spin(3) exponential (Eq. B.5): ``exp(u phi) = cos(phi) + sin(phi) u`` -> ``(*, 4)`` (x, y, z, w).

    ``u`` ``(*, 3)`` is the pure quaternion ``u_hat phi`` (half-angle times axis).
    """
    U = as_vectors(u, 3, "u")
    phi = np.linalg.norm(U, axis=-1)
    return np.concatenate([U * _coef_A(phi)[..., None], np.cos(phi)[..., None]], axis=-1)


class QuaternionMean(NamedTuple):
    """Result of :func:`markley_mean`.

    Attributes:
        quaternion: ``(*, 4)`` mean unit quaternion (x, y, z, w), sign chosen so ``w >= 0``.
        concentration: ``(*,)`` ``lambda_max / sum(w)`` in ``[1/4, 1]``: 1 when all
            rotations agree, 1/4 for rotations spread uniformly (a dispersion measure).
    """

    quaternion: np.ndarray
    concentration: np.ndarray


def markley_mean(q: Any, weights: Any | None = None, *, check: bool = True) -> QuaternionMean:
    """Weighted quaternion average of Markley et al. (Eq. 6.4-6.6), batched over sets.

    Solves ``q_bar = argmax_{|q| = 1} q^T S q`` with ``S = sum_i w_i q_i q_i^T``: ``q_bar`` is the
    eigenvector of ``S`` with the largest eigenvalue (Eq. 6.6). The result is invariant to the
    sign of each input quaternion. Many independent sets are averaged at once.

    Args:
        q: ``(*, W, 4)`` quaternions (x, y, z, w); ``*`` indexes independent sets (e.g.
            ``(Q, W, 4)`` for Q query points with W samples each). Normalised first.
        weights: ``(*, W)`` non-negative weights (default uniform); each set needs a
            positive total weight.
        check: validate and normalise the inputs (default). ``False`` is for hot loops that
            pass float64 unit quaternions and valid weights (e.g. Walk-on-Spheres averaging).

    Returns:
        :class:`QuaternionMean` with ``quaternion`` ``(*, 4)`` and ``concentration`` ``(*,)``.
    """
    if not check:
        return _markley(np.asarray(q), np.asarray(weights) if weights is not None else np.ones(np.shape(q)[:-1]))
    Q = as_quaternions(q, "q")
    if Q.ndim < 2 or Q.shape[-2] == 0:
        raise InputError(f"q must have shape (*, W, 4) with W >= 1 quaternions per set, got {Q.shape}")
    if weights is None:
        w = np.ones(Q.shape[:-1])
    else:
        w = as_finite_array(weights, "weights")
        try:
            w = np.broadcast_to(w, Q.shape[:-1])
        except ValueError:
            raise InputError(f"weights must have shape {Q.shape[:-1]} to match q {Q.shape}, got {w.shape}") from None
        if np.any(w < 0):
            raise InputError("weights must be non-negative, got a negative weight")
    total = w.sum(axis=-1)
    if np.any(total <= 0):
        raise InputError(
            f"{int(np.count_nonzero(total <= 0))} set(s) have zero total weight; each set needs a positive weight"
        )
    return _markley(Q, w, total)


def _markley(Q: np.ndarray, w: np.ndarray, total: np.ndarray | None = None) -> QuaternionMean:
    if total is None:
        total = w.sum(axis=-1)
    # S = sum_i w_i q_i q_i^T as one batched matmul (4x faster than a three-operand einsum)
    S = np.matmul(np.swapaxes(Q * w[..., None], -1, -2), Q)
    evals, evecs = np.linalg.eigh(S)
    qbar = evecs[..., :, -1]
    qbar = np.where(qbar[..., 3:4] < 0, -qbar, qbar)
    return QuaternionMean(qbar, evals[..., -1] / total)
