"""Lie groups SO(3) / SE(3), unit quaternions and heat kernels on R^3, SO(3) and SE(3).

Conventions: twists ``(*, 6)`` are ordered ``(v, omega)`` (linear first, Eq. 5.8); poses are
``(*, 4, 4)`` homogeneous matrices; rotations ``(*, 3, 3)`` (``world = R @ local``);
quaternions ``(*, 4)`` in scipy's (x, y, z, w) order. Everything is batched over leading axes
and validated at the boundary (:class:`heatfields.errors.InputError`).
"""

from .kernels import SE3HeatKernel, SO3HeatKernel, euclidean_heat_kernel, euclidean_heat_kernel_grad, so3_character
from .quaternion import (
    QuaternionMean,
    markley_mean,
    quat_align,
    quat_angle,
    quat_conjugate,
    quat_exp,
    quat_from_matrix,
    quat_log,
    quat_multiply,
    quat_to_matrix,
)
from .se3 import (
    make_pose,
    se3_adjoint,
    se3_exp,
    se3_hat,
    se3_inverse,
    se3_left_jacobian,
    se3_log,
    se3_right_jacobian,
    se3_vee,
)
from .so3 import (
    project_to_so3,
    rotation_angle,
    so3_exp,
    so3_exp_unchecked,
    so3_hat,
    so3_left_jacobian,
    so3_left_jacobian_inv,
    so3_log,
    so3_right_jacobian,
    so3_right_jacobian_inv,
    so3_series_coefficients,
    so3_vee,
)
from .validation import as_poses, as_quaternions, as_rotations, as_vectors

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
    "se3_hat",
    "se3_vee",
    "se3_exp",
    "se3_log",
    "se3_inverse",
    "se3_adjoint",
    "se3_left_jacobian",
    "se3_right_jacobian",
    "make_pose",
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
    "euclidean_heat_kernel",
    "euclidean_heat_kernel_grad",
    "so3_character",
    "SO3HeatKernel",
    "SE3HeatKernel",
    "so3_exp_unchecked",
    "so3_series_coefficients",
    "as_vectors",
    "as_rotations",
    "as_poses",
    "as_quaternions",
]
