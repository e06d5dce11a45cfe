"""SO(3): hat/vee, exponential and logarithm, left/right Jacobians, projection.

Conventions: rotation vectors ``omega`` have shape ``(*, 3)`` [rad] (axis times angle);
rotation matrices have shape ``(*, 3, 3)`` with columns = local axes in world coordinates
(``world = R @ local``). Every function is batched over arbitrary leading axes.

The exponential is Rodrigues' formula ``Exp(w) = I + A K + B K^2`` with ``K = w^``,
``theta = |w|``, ``A = sin(theta)/theta`` and ``B = (1 - cos(theta))/theta^2``. All the
coefficient functions that divide by powers of ``theta`` switch to their Taylor series for
``theta < 1`` (twelve terms, exact to round-off), so tiny angles (1e-7 and below, zero
included) are as accurate as large ones. The logarithm is accurate across ``[0, pi]``,
including rotations within round-off of ``pi`` where ``R - R^T`` vanishes.

Jacobians follow the usual perturbation definitions::

    Exp(w + d) ~= Exp(J_l(w) d) Exp(w)       (left Jacobian)
    Exp(w + d) ~= Exp(w) Exp(J_r(w) d)       (right Jacobian),  J_r(w) = J_l(-w) = J_l(w)^T
"""

from __future__ import annotations

from math import factorial
from typing import Any

import numpy as np

from .._numba import njit
from ..errors import InputError
from .validation import as_rotations, as_vectors

__all__ = [
    "so3_hat",
    "so3_vee",
    "so3_exp",
    "so3_log",
    "so3_left_jacobian",
    "so3_right_jacobian",
    "so3_left_jacobian_inv",
    "so3_right_jacobian_inv",
    "project_to_so3",
    "rotation_angle",
    "so3_exp_unchecked",
    "so3_series_coefficients",
    "SERIES_BELOW",
    "SERIES_A",
    "SERIES_B",
    "SERIES_C",
    "SERIES_C2",
    "SERIES_C3",
]

# Below this angle [rad] the coefficient functions use their Taylor series.
_SERIES_BELOW = 1.0
_NTERMS = 12


def _coeffs(gen) -> np.ndarray:
    return np.array([gen(n) for n in range(_NTERMS)], dtype=np.float64)


# Series in theta^2 (coefficient of theta^(2n)):
_A = _coeffs(lambda n: (-1) ** n / factorial(2 * n + 1))  # sin t / t
_B = _coeffs(lambda n: (-1) ** n / factorial(2 * n + 2))  # (1 - cos t) / t^2
_C = _coeffs(lambda n: (-1) ** n / factorial(2 * n + 3))  # (t - sin t) / t^3
_C2 = _coeffs(lambda n: (-1) ** n / factorial(2 * n + 4))  # (t^2 + 2 cos t - 2) / (2 t^4)
_C3 = _coeffs(lambda n: (-1) ** n * (n + 1) / factorial(2 * n + 5))  # (2t - 3 sin t + t cos t) / (2 t^5)
# 1/t^2 - (1 + cos t)/(2 t sin t) = sum_n (-1)^n B_(2n+2) t^(2n) / (2n+2)!  (Bernoulli numbers B_2, B_4, ...)
_BERNOULLI = [1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510, 43867 / 798,
              -174611 / 330, 854513 / 138, -236364091 / 2730]
_D = np.array([(-1) ** n * _BERNOULLI[n] / factorial(2 * n + 2) for n in range(_NTERMS)])

#: Public names of the series (read-only arrays, coefficient of ``theta^(2n)``) and of the angle
#: below which they are used; compiled code (numba) may read them as global constants.
SERIES_BELOW = _SERIES_BELOW
SERIES_A, SERIES_B, SERIES_C, SERIES_C2, SERIES_C3 = _A, _B, _C, _C2, _C3


@njit
def _horner_scalar(t2, c):  # pragma: no cover - compiled
    out = c[c.shape[0] - 1]
    for i in range(c.shape[0] - 2, -1, -1):
        out = out * t2 + c[i]
    return out


@njit
def so3_series_coefficients(theta):  # pragma: no cover - compiled
    """The five SO(3)/SE(3) coefficient functions at one angle ``theta >= 0`` [rad] (a float;
    numba-callable from compiled code):

    ``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3``,
    ``C2 = (t^2 + 2 cos t - 2) / (2 t^4)``, ``C3 = (2 t - 3 sin t + t cos t) / (2 t^5)``,
    by their twelve-term Taylor series below :data:`SERIES_BELOW` (exact to round-off, zero
    included) and in closed form above. Returns the tuple ``(A, B, C, C2, C3)``.
    """
    if theta < SERIES_BELOW:
        t2 = theta * theta
        return (_horner_scalar(t2, SERIES_A), _horner_scalar(t2, SERIES_B), _horner_scalar(t2, SERIES_C),
                _horner_scalar(t2, SERIES_C2), _horner_scalar(t2, SERIES_C3))
    s, c = np.sin(theta), np.cos(theta)
    t2 = theta * theta
    return (s / theta, 2.0 * np.sin(0.5 * theta) ** 2 / t2, (theta - s) / (t2 * theta),
            (t2 + 2.0 * c - 2.0) / (2.0 * t2 * t2), (2.0 * theta - 3.0 * s + theta * c) / (2.0 * t2 * t2 * theta))


def _horner(t2: np.ndarray, c: np.ndarray) -> np.ndarray:
    out = np.full_like(t2, c[-1])
    for ck in c[-2::-1]:
        out = out * t2 + ck
    return out


def _coef(theta: np.ndarray, series: np.ndarray, exact) -> np.ndarray:
    """Evaluate a coefficient function: Taylor series below ``_SERIES_BELOW``, ``exact`` above."""
    theta = np.asarray(theta, dtype=np.float64)
    shape = theta.shape
    theta = theta.reshape(-1)
    small = theta < _SERIES_BELOW
    out = _horner(theta * theta, series)
    if not np.all(small):
        big = ~small
        out[big] = exact(theta[big])
    return out.reshape(shape)


def _coef_A(t):
    return _coef(t, _A, lambda x: np.sin(x) / x)


def _coef_B(t):
    return _coef(t, _B, lambda x: 2.0 * np.sin(0.5 * x) ** 2 / (x * x))


def _coef_C(t):
    return _coef(t, _C, lambda x: (x - np.sin(x)) / x**3)


def _coef_D(t):
    # 1/t^2 - cot(t/2) / (2 t): finite at t = pi (1/pi^2); singular only at 2 pi.
    return _coef(t, _D, lambda x: 1.0 / (x * x) - np.cos(0.5 * x) / (2.0 * x * np.sin(0.5 * x)))


def _hat(w: np.ndarray) -> np.ndarray:
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1] = -w[..., 2]
    K[..., 0, 2] = w[..., 1]
    K[..., 1, 0] = w[..., 2]
    K[..., 1, 2] = -w[..., 0]
    K[..., 2, 0] = -w[..., 1]
    K[..., 2, 1] = w[..., 0]
    return K


def _vee(K: np.ndarray) -> np.ndarray:
    return np.stack([K[..., 2, 1], K[..., 0, 2], K[..., 1, 0]], axis=-1)


def _exp(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w, axis=-1)
    K = _hat(w)
    K2 = K @ K
    return np.eye(3) + _coef_A(theta)[..., None, None] * K + _coef_B(theta)[..., None, None] * K2


def so3_exp_unchecked(w: np.ndarray) -> np.ndarray:
    """``Exp(w)`` for float arrays ``(*, 3)`` without validation (hot loops that already checked)."""
    return _exp(w)


def _log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of proper rotations (no checks)."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    c = np.clip(0.5 * (tr - 1.0), -1.0, 1.0)
    axis_s = 0.5 * _vee(R - np.swapaxes(R, -1, -2))  # sin(theta) * n
    s = np.linalg.norm(axis_s, axis=-1)
    theta = np.arctan2(s, c)
    # Generic branch: w = theta / sin(theta) * (sin(theta) n), with theta/sin(theta) = 1 / A(theta).
    w = axis_s / _coef_A(theta)[..., None]
    near_pi = c < -0.99
    if np.any(near_pi):
        Rp = R[near_pi]
        cp = c[near_pi]
        # (R + R^T)/2 = c I + (1 - c) n n^T  ->  n n^T = (sym - c I) / (1 - c)
        nn = (0.5 * (Rp + np.swapaxes(Rp, -1, -2)) - cp[:, None, None] * np.eye(3)) / (1.0 - cp)[:, None, None]
        diag = np.einsum("kii->ki", nn)
        j = np.argmax(diag, axis=-1)
        col = nn[np.arange(len(j)), :, j]
        n = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sgn = np.sign(np.einsum("ki,ki->k", n, axis_s[near_pi]))
        sgn[sgn == 0] = 1.0
        w[near_pi] = (sgn * theta[near_pi])[:, None] * n
    return w


def so3_hat(omega: Any) -> np.ndarray:
    """Skew matrix ``omega^`` with ``omega^ @ x = omega x x``. ``(*, 3) -> (*, 3, 3)``."""
    return _hat(as_vectors(omega, 3, "omega"))


def so3_vee(K: Any) -> np.ndarray:
    """Inverse of :func:`so3_hat` (reads the skew part; no symmetry check). ``(*, 3, 3) -> (*, 3)``."""
    arr = np.asarray(K, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise InputError(f"K must have shape (*, 3, 3), got {arr.shape}")
    return _vee(0.5 * (arr - np.swapaxes(arr, -1, -2)))


def so3_exp(omega: Any) -> np.ndarray:
    """Rotation matrix ``Exp(omega)`` of rotation vectors ``omega`` ``(*, 3)`` [rad] -> ``(*, 3, 3)``."""
    return _exp(as_vectors(omega, 3, "omega"))


def so3_log(R: Any) -> np.ndarray:
    """Rotation vector ``Log(R)`` ``(*, 3)`` [rad], angle in ``[0, pi]``, of rotations ``(*, 3, 3)``.

    At an angle of exactly ``pi`` both ``+pi n`` and ``-pi n`` are valid; one is returned.
    Raises :class:`InputError` for NaN, wrong shapes or non-orthonormal matrices.
    """
    return _log(as_rotations(R, "R"))


def _jac(w: np.ndarray, sign: float) -> np.ndarray:
    theta = np.linalg.norm(w, axis=-1)
    K = _hat(w)
    return np.eye(3) + sign * _coef_B(theta)[..., None, None] * K + _coef_C(theta)[..., None, None] * (K @ K)


def _jac_inv(w: np.ndarray, sign: float) -> np.ndarray:
    theta = np.linalg.norm(w, axis=-1)
    K = _hat(w)
    return np.eye(3) - sign * 0.5 * K + _coef_D(theta)[..., None, None] * (K @ K)


def so3_left_jacobian(omega: Any) -> np.ndarray:
    """Left Jacobian ``J_l(w) = I + B K + C K^2`` (``C = (t - sin t)/t^3``). ``(*, 3) -> (*, 3, 3)``.

    Defined by ``Exp(w + d) ~= Exp(J_l(w) d) Exp(w)`` for small ``d``.
    """
    return _jac(as_vectors(omega, 3, "omega"), 1.0)


def so3_right_jacobian(omega: Any) -> np.ndarray:
    """Right Jacobian ``J_r(w) = J_l(-w)``: ``Exp(w + d) ~= Exp(w) Exp(J_r(w) d)``. ``(*, 3) -> (*, 3, 3)``."""
    return _jac(as_vectors(omega, 3, "omega"), -1.0)


def so3_left_jacobian_inv(omega: Any) -> np.ndarray:
    """Inverse of :func:`so3_left_jacobian` in closed form (valid for ``|w| < 2 pi``)."""
    return _jac_inv(as_vectors(omega, 3, "omega"), 1.0)


def so3_right_jacobian_inv(omega: Any) -> np.ndarray:
    """Inverse of :func:`so3_right_jacobian` in closed form (valid for ``|w| < 2 pi``)."""
    return _jac_inv(as_vectors(omega, 3, "omega"), -1.0)


def project_to_so3(M: Any) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to each ``(*, 3, 3)`` matrix, via SVD with det fix."""
    from .._validation import as_finite_array

    A = as_finite_array(M, "M")
    if A.ndim < 2 or A.shape[-2:] != (3, 3):
        raise InputError(f"M must have shape (*, 3, 3), got {A.shape}")
    U, _, Vt = np.linalg.svd(A)
    d = np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def rotation_angle(R1: Any, R2: Any | None = None) -> np.ndarray:
    """Geodesic angle [rad] in ``[0, pi]`` between rotations (of ``R1`` alone when ``R2`` is None).

    Shapes ``(*, 3, 3)`` broadcast against each other. Computed as
    ``atan2(|vee(R - R^T)|/2, (tr R - 1)/2)`` with ``R = R1^T R2``, accurate near 0 and pi.
    """
    A = as_rotations(R1, "R1")
    R = A if R2 is None else np.swapaxes(A, -1, -2) @ as_rotations(R2, "R2")
    tr = np.trace(R, axis1=-2, axis2=-1)
    s = 0.5 * np.linalg.norm(_vee(R - np.swapaxes(R, -1, -2)), axis=-1)
    return np.arctan2(s, np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
