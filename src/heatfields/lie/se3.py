"""SE(3): twists, exponential and logarithm, adjoint, left/right Jacobians.

Conventions (used everywhere in heatfields, Eq. 5.8-5.9 of the thesis):

* a **twist** ``xi = (v, omega)`` has shape ``(*, 6)``: linear part ``v`` [m] first, angular
  part ``omega`` [rad] second;
* its wedge is ``xi^ = [[omega^, v], [0, 0]]`` (``(*, 4, 4)``);
* a **pose** ``T = [[R, p], [0, 1]]`` has shape ``(*, 4, 4)``, ``p`` [m] in the parent frame;
* ``Exp(xi) = [[Exp_SO3(omega), J_l(omega) v], [0, 1]]`` (closed form, Taylor branches at
  small angles, see :mod:`heatfields.lie.so3`).

Jacobians use the same perturbation definitions as SO(3), in the (v, omega) ordering::

    Exp(xi + d) ~= Exp(J_l(xi) d) Exp(xi),     Exp(xi + d) ~= Exp(xi) Exp(J_r(xi) d)

with ``J_l = [[J_l(w), Q(v, w)], [0, J_l(w)]]`` (Barfoot's Q matrix) and ``J_r(xi) = J_l(-xi)``.
The adjoint ``Ad_T = [[R, p^ R], [0, R]]`` satisfies ``T Exp(xi) T^-1 = Exp(Ad_T xi)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from .so3 import _C2, _C3, _coef, _coef_C, _exp, _hat, _jac, _jac_inv, _log, _vee
from .validation import as_poses, as_rotations, as_vectors

__all__ = [
    "se3_hat",
    "se3_vee",
    "se3_exp",
    "se3_log",
    "se3_inverse",
    "se3_adjoint",
    "se3_left_jacobian",
    "se3_right_jacobian",
    "make_pose",
]


def _se3_hat(xi: np.ndarray) -> np.ndarray:
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = _hat(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def _se3_exp(xi: np.ndarray) -> np.ndarray:
    v, w = xi[..., :3], xi[..., 3:]
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = _exp(w)
    out[..., :3, 3] = np.einsum("...ij,...j->...i", _jac(w, 1.0), v)
    out[..., 3, 3] = 1.0
    return out


def _se3_log(T: np.ndarray) -> np.ndarray:
    w = _log(T[..., :3, :3])
    v = np.einsum("...ij,...j->...i", _jac_inv(w, 1.0), T[..., :3, 3])
    return np.concatenate([v, w], axis=-1)


def _se3_inverse(T: np.ndarray) -> np.ndarray:
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros(T.shape)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _se3_adjoint(T: np.ndarray) -> np.ndarray:
    R, p = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros(T.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., :3, 3:] = _hat(p) @ R
    return out


def _q_matrix(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Barfoot's Q(rho, phi), the upper-right block of the SE(3) left Jacobian."""
    theta = np.linalg.norm(w, axis=-1)
    c1 = _coef_C(theta)[..., None, None]
    c2 = _coef(theta, _C2, lambda x: (x * x + 2.0 * np.cos(x) - 2.0) / (2.0 * x**4))[..., None, None]
    c3 = _coef(theta, _C3, lambda x: (2.0 * x - 3.0 * np.sin(x) + x * np.cos(x)) / (2.0 * x**5))[..., None, None]
    V, W = _hat(v), _hat(w)
    WV, VW = W @ V, V @ W
    WVW = WV @ W
    return 0.5 * V + c1 * (WV + VW + WVW) + c2 * (W @ WV + VW @ W - 3.0 * WVW) + c3 * (WVW @ W + W @ WVW)


def _se3_jac(xi: np.ndarray, sign: float) -> np.ndarray:
    v, w = sign * xi[..., :3], sign * xi[..., 3:]
    J = np.zeros(xi.shape[:-1] + (6, 6))
    Jw = _jac(w, 1.0)
    J[..., :3, :3] = Jw
    J[..., 3:, 3:] = Jw
    J[..., :3, 3:] = _q_matrix(v, w)
    return J


def se3_hat(xi: Any) -> np.ndarray:
    """Wedge ``xi^ = [[omega^, v], [0, 0]]`` of twists ``(v, omega)``. ``(*, 6) -> (*, 4, 4)`` (Eq. 5.9)."""
    return _se3_hat(as_vectors(xi, 6, "xi"))


def se3_vee(X: Any) -> np.ndarray:
    """Inverse of :func:`se3_hat`: ``(*, 4, 4) -> (*, 6)`` twists ``(v, omega)``."""
    arr = np.asarray(X, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-2:] != (4, 4):
        raise InputError(f"X must have shape (*, 4, 4), got {arr.shape}")
    W = arr[..., :3, :3]
    return np.concatenate([arr[..., :3, 3], _vee(0.5 * (W - np.swapaxes(W, -1, -2)))], axis=-1)


def se3_exp(xi: Any) -> np.ndarray:
    """Pose ``Exp(xi)`` of twists ``xi = (v [m], omega [rad])`` ``(*, 6)`` -> ``(*, 4, 4)``."""
    return _se3_exp(as_vectors(xi, 6, "xi"))


def se3_log(T: Any) -> np.ndarray:
    """Twist ``Log(T) = (v, omega)`` ``(*, 6)`` of poses ``(*, 4, 4)`` (rotation angle in [0, pi]).

    Raises :class:`InputError` for NaN, wrong shapes, a bad last row or a non-rotation block.
    """
    return _se3_log(as_poses(T, "T"))


def se3_inverse(T: Any) -> np.ndarray:
    """Inverse pose ``[[R^T, -R^T p], [0, 1]]`` of ``(*, 4, 4)`` poses."""
    return _se3_inverse(as_poses(T, "T"))


def se3_adjoint(T: Any) -> np.ndarray:
    """Adjoint ``Ad_T = [[R, p^ R], [0, R]]`` ``(*, 6, 6)`` acting on (v, omega) twists."""
    return _se3_adjoint(as_poses(T, "T"))


def se3_left_jacobian(xi: Any) -> np.ndarray:
    """Left Jacobian of SE(3) ``(*, 6) -> (*, 6, 6)``: ``Exp(xi + d) ~= Exp(J_l d) Exp(xi)``."""
    return _se3_jac(as_vectors(xi, 6, "xi"), 1.0)


def se3_right_jacobian(xi: Any) -> np.ndarray:
    """Right Jacobian of SE(3) ``(*, 6) -> (*, 6, 6)``: ``Exp(xi + d) ~= Exp(xi) Exp(J_r d)``."""
    return _se3_jac(as_vectors(xi, 6, "xi"), -1.0)


def make_pose(R: Any | None = None, p: Any | None = None) -> np.ndarray:
    """Homogeneous pose(s) ``[[R, p], [0, 1]]`` from rotations ``(*, 3, 3)`` and/or positions ``(*, 3)`` [m].

    A missing part defaults to the identity rotation / zero translation; batch shapes broadcast.
    """
    Rm = np.eye(3) if R is None else as_rotations(R, "R")
    pv = np.zeros(3) if p is None else as_vectors(p, 3, "p")
    batch = np.broadcast_shapes(Rm.shape[:-2], pv.shape[:-1])
    out = np.zeros(batch + (4, 4))
    out[..., :3, :3] = Rm
    out[..., :3, 3] = pv
    out[..., 3, 3] = 1.0
    return out
