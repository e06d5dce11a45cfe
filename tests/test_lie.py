"""Tests of heatfields.lie: group axioms, exp/log round trips (tiny angles, near pi),
Jacobians by finite differences, quaternion helpers against scipy, the Markley mean,
spin(3) maps, and heat-kernel identities with finite-difference gradient checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from heatfields.errors import InputError
from heatfields.lie import (
    SE3HeatKernel,
    SO3HeatKernel,
    euclidean_heat_kernel,
    euclidean_heat_kernel_grad,
    make_pose,
    markley_mean,
    project_to_so3,
    quat_align,
    quat_angle,
    quat_conjugate,
    quat_exp,
    quat_from_matrix,
    quat_log,
    quat_multiply,
    quat_to_matrix,
    rotation_angle,
    se3_adjoint,
    se3_exp,
    se3_hat,
    se3_inverse,
    se3_left_jacobian,
    se3_log,
    se3_right_jacobian,
    se3_vee,
    so3_character,
    so3_exp,
    so3_hat,
    so3_left_jacobian,
    so3_left_jacobian_inv,
    so3_log,
    so3_right_jacobian,
    so3_right_jacobian_inv,
    so3_vee,
)

BATCH_SHAPES = [(), (1,), (5,), (2, 3)]
# Angles [rad] that exercise the Taylor branches (<1), the switch point, generic and near-pi cases.
ANGLES = [0.0, 1e-12, 1e-7, 1e-4, 0.3, 0.999, 1.0, 1.001, 2.0, 3.0, np.pi - 1e-5, np.pi - 1e-9]


def random_rotvec(rng, shape, angle=None):
    n = rng.normal(size=shape + (3,))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    a = rng.uniform(0, np.pi, size=shape) if angle is None else np.full(shape, angle)
    return n * a[..., None]


def random_twist(rng, shape, angle=None):
    return np.concatenate([rng.normal(size=shape + (3,)), random_rotvec(rng, shape, angle)], axis=-1)


# ---------------------------------------------------------------- SO(3)
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_so3_group_axioms(shape):
    """Exp gives orthonormal det-1 matrices; closure, inverse = transpose, associativity."""
    rng = np.random.default_rng(1)
    A, B, C = (so3_exp(random_rotvec(rng, shape)) for _ in range(3))
    for R in (A, A @ B):
        np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    np.testing.assert_allclose((A @ B) @ C, A @ (B @ C), atol=1e-14)
    np.testing.assert_allclose(so3_exp(-so3_log(A)), np.swapaxes(A, -1, -2), atol=1e-13)


@pytest.mark.parametrize("angle", ANGLES)
def test_so3_exp_log_roundtrip_and_scipy(angle):
    """Exp matches scipy's rotvec conversion; Log(Exp(w)) = w for angles in [0, pi)."""
    rng = np.random.default_rng(2)
    w = random_rotvec(rng, (7,), angle)
    R = so3_exp(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-15, rtol=0)
    w2 = so3_log(R)
    # absolute error of the log near pi is limited by the conditioning of the axis (~1e-8 at pi - 1e-9)
    atol = 1e-15 if angle < 3.0 else 1e-7
    np.testing.assert_allclose(w2, w, atol=atol, rtol=1e-13)
    np.testing.assert_allclose(so3_exp(w2), R, atol=1e-14)


def test_so3_log_exactly_pi_and_identity():
    """At exactly pi the log is +-pi n; at the identity it is zero."""
    for axis in np.eye(3):
        R = so3_exp(np.pi * axis)
        w = so3_log(R)
        assert np.isclose(np.linalg.norm(w), np.pi, atol=1e-12)
        np.testing.assert_allclose(np.abs(w), np.pi * axis, atol=1e-7)
        np.testing.assert_allclose(so3_exp(w), R, atol=1e-12)
    np.testing.assert_array_equal(so3_log(np.eye(3)), np.zeros(3))


def test_hat_vee():
    rng = np.random.default_rng(3)
    w, x = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", so3_hat(w), x), np.cross(w, x), atol=1e-15)
    np.testing.assert_allclose(so3_vee(so3_hat(w)), w)
    xi = rng.normal(size=(4, 6))
    np.testing.assert_allclose(se3_vee(se3_hat(xi)), xi)


@pytest.mark.parametrize("angle", [1e-9, 1e-3, 0.5, 0.999, 1.001, 2.5, 3.1])
def test_so3_jacobians_finite_differences(angle):
    """J_l, J_r match central differences of Log(Exp(w+d) Exp(w)^T), and the inverses invert."""
    rng = np.random.default_rng(4)
    w = random_rotvec(rng, (), angle)
    eps = 1e-6
    Jl_fd, Jr_fd = np.zeros((3, 3)), np.zeros((3, 3))
    R0 = so3_exp(w)
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        Jl_fd[:, k] = (so3_log(so3_exp(w + d) @ R0.T) - so3_log(so3_exp(w - d) @ R0.T)) / (2 * eps)
        Jr_fd[:, k] = (so3_log(R0.T @ so3_exp(w + d)) - so3_log(R0.T @ so3_exp(w - d))) / (2 * eps)
    np.testing.assert_allclose(so3_left_jacobian(w), Jl_fd, atol=1e-8)
    np.testing.assert_allclose(so3_right_jacobian(w), Jr_fd, atol=1e-8)
    np.testing.assert_allclose(so3_left_jacobian_inv(w) @ so3_left_jacobian(w), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(so3_right_jacobian_inv(w) @ so3_right_jacobian(w), np.eye(3), atol=1e-12)


def test_rotation_angle_and_projection():
    rng = np.random.default_rng(5)
    w = random_rotvec(rng, (6,))
    R1, R2 = so3_exp(w), so3_exp(random_rotvec(rng, (6,)))
    np.testing.assert_allclose(rotation_angle(R1), np.linalg.norm(w, axis=-1), atol=1e-13)
    ref = (Rotation.from_matrix(R1).inv() * Rotation.from_matrix(R2)).magnitude()
    np.testing.assert_allclose(rotation_angle(R1, R2), ref, atol=1e-12)
    noisy = R1 + 1e-3 * rng.normal(size=R1.shape)
    P = project_to_so3(noisy)
    np.testing.assert_allclose(np.swapaxes(P, -1, -2) @ P, np.broadcast_to(np.eye(3), P.shape), atol=1e-13)
    assert np.all(rotation_angle(P, R1) < 5e-3)
    # a reflection is mapped to a proper rotation
    assert np.linalg.det(project_to_so3(np.diag([1.0, 1.0, -1.0]))) > 0


# ---------------------------------------------------------------- SE(3)
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_se3_group_axioms_and_roundtrip(shape):
    rng = np.random.default_rng(6)
    xi = random_twist(rng, shape)
    T, U = se3_exp(xi), se3_exp(random_twist(rng, shape))
    eye = np.broadcast_to(np.eye(4), T.shape)
    np.testing.assert_allclose(T @ se3_inverse(T), eye, atol=1e-13)
    np.testing.assert_allclose(se3_inverse(T @ U), se3_inverse(U) @ se3_inverse(T), atol=1e-12)
    np.testing.assert_allclose(se3_log(T), xi, atol=1e-10)
    np.testing.assert_allclose(T[..., 3, :], np.broadcast_to([0, 0, 0, 1.0], T.shape[:-1]), atol=0)
    # the exponential equals the matrix exponential of the wedge
    from scipy.linalg import expm

    flat_xi = xi.reshape(-1, 6)
    flat_T = T.reshape(-1, 4, 4)
    for a, b in zip(flat_xi, flat_T):
        np.testing.assert_allclose(expm(se3_hat(a)), b, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.5, 3.0, np.pi - 1e-6])
def test_se3_roundtrip_small_and_large_angles(angle):
    rng = np.random.default_rng(7)
    xi = random_twist(rng, (5,), angle)
    np.testing.assert_allclose(se3_log(se3_exp(xi)), xi, atol=1e-8 if angle > 3 else 1e-12)


def test_se3_adjoint():
    rng = np.random.default_rng(8)
    T = se3_exp(random_twist(rng, (4,)))
    xi = rng.normal(size=(4, 6))
    lhs = T @ se3_exp(xi) @ se3_inverse(T)
    rhs = se3_exp(np.einsum("nij,nj->ni", se3_adjoint(T), xi))
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


@pytest.mark.parametrize("angle", [1e-9, 1e-3, 0.7, 1.0, 2.9])
def test_se3_jacobians_finite_differences(angle):
    rng = np.random.default_rng(9)
    xi = random_twist(rng, (), angle)
    eps = 1e-6
    T0inv = se3_inverse(se3_exp(xi))
    Jl_fd, Jr_fd = np.zeros((6, 6)), np.zeros((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        Jl_fd[:, k] = (se3_log(se3_exp(xi + d) @ T0inv) - se3_log(se3_exp(xi - d) @ T0inv)) / (2 * eps)
        Jr_fd[:, k] = (se3_log(T0inv @ se3_exp(xi + d)) - se3_log(T0inv @ se3_exp(xi - d))) / (2 * eps)
    np.testing.assert_allclose(se3_left_jacobian(xi), Jl_fd, atol=1e-8)
    np.testing.assert_allclose(se3_right_jacobian(xi), Jr_fd, atol=1e-8)


def test_make_pose():
    rng = np.random.default_rng(10)
    R = so3_exp(random_rotvec(rng, (3,)))
    p = rng.normal(size=(3, 3))
    T = make_pose(R, p)
    np.testing.assert_array_equal(T[:, :3, :3], R)
    np.testing.assert_array_equal(T[:, :3, 3], p)
    np.testing.assert_array_equal(make_pose(p=p[0])[:3, :3], np.eye(3))


# ---------------------------------------------------------------- quaternions
def test_quaternion_conversions_match_scipy():
    rng = np.random.default_rng(11)
    R = so3_exp(random_rotvec(rng, (2, 4)))
    q = quat_from_matrix(R)
    assert q.shape == (2, 4, 4) and np.all(q[..., 3] >= 0)
    np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-14)
    ref = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(2, 4, 4)
    np.testing.assert_allclose(np.abs(np.sum(q * ref, axis=-1)), 1.0, atol=1e-14)
    a, b = q[0], q[1]
    np.testing.assert_allclose(quat_to_matrix(quat_multiply(a, b)), R[0] @ R[1], atol=1e-13)
    np.testing.assert_allclose(quat_to_matrix(quat_conjugate(a)), np.swapaxes(R[0], -1, -2), atol=1e-13)
    # non-unit input is normalised
    np.testing.assert_allclose(quat_to_matrix(3.0 * a), R[0], atol=1e-13)


def test_quaternion_align_and_angle():
    rng = np.random.default_rng(12)
    q = quat_from_matrix(so3_exp(random_rotvec(rng, (20,))))
    signs = rng.choice([-1.0, 1.0], size=(20, 1))
    ref = q[0]
    aligned = quat_align(signs * q, ref)
    assert np.all(aligned @ ref >= 0)
    np.testing.assert_allclose(np.abs(aligned), np.abs(q))
    # the angle is sign-invariant and equals the matrix geodesic angle, also near 0 and pi
    R = quat_to_matrix(q)
    np.testing.assert_allclose(quat_angle(q[:1], signs * q), rotation_angle(R[:1], R), atol=1e-12)
    for ang in (1e-9, 1e-5, np.pi - 1e-7):
        w = random_rotvec(rng, (), ang)
        qa = quat_from_matrix(so3_exp(w))
        np.testing.assert_allclose(quat_angle(np.array([0, 0, 0, 1.0]), -qa), ang, rtol=1e-6, atol=1e-15)


def test_markley_mean_recovers_noisy_mean():
    """The mean of rotations scattered around R0 recovers R0; sign flips change nothing."""
    rng = np.random.default_rng(13)
    R0 = so3_exp(np.array([0.4, -1.0, 2.0]))
    noise = so3_exp(random_rotvec(rng, (2000,)) * 0.05 / np.pi)  # angles up to 0.05 rad
    q = quat_from_matrix(R0 @ noise)
    flipped = q * rng.choice([-1.0, 1.0], size=(2000, 1))
    m = markley_mean(flipped)
    # angle std ~ 0.03 rad / sqrt(2000) per axis: the estimate is within a few mrad
    assert rotation_angle(quat_to_matrix(m.quaternion), R0) < 3e-3
    m2 = markley_mean(q)
    assert quat_angle(m.quaternion, m2.quaternion) < 1e-12
    assert 0.99 < m.concentration <= 1.0


def test_markley_mean_weights_and_batch():
    """Weighted mean of two rotations about one axis is the weighted geodesic interpolation
    (exact for a single axis); batched sets equal the per-set results; concentration bounds."""
    axis = np.array([0.0, 0.0, 1.0])
    qa = quat_from_matrix(so3_exp(0.0 * axis))
    qb = quat_from_matrix(so3_exp(1.0 * axis))
    for wa, wb in ((1.0, 1.0), (3.0, 1.0), (0.0, 1.0)):
        m = markley_mean(np.stack([qa, qb]), np.array([wa, wb]))
        # for two quaternions at half-angle separation a, the maximiser has half-angle
        # atan2(wb sin(2a), wa + wb cos(2a)) / 2 from qa (closed form of the 2x2 eigenproblem)
        a = 0.5
        expected = 0.5 * np.arctan2(wb * np.sin(2 * a), wa + wb * np.cos(2 * a))
        np.testing.assert_allclose(quat_angle(qa, m.quaternion), 2 * expected, atol=1e-12)
    rng = np.random.default_rng(14)
    Q = quat_from_matrix(so3_exp(random_rotvec(rng, (6, 9))))
    W = rng.uniform(0.1, 1.0, size=(6, 9))
    batch = markley_mean(Q, W)
    assert batch.quaternion.shape == (6, 4) and batch.concentration.shape == (6,)
    for i in range(6):
        single = markley_mean(Q[i], W[i])
        assert quat_angle(single.quaternion, batch.quaternion[i]) < 1e-10
    assert np.all((batch.concentration >= 0.25 - 1e-12) & (batch.concentration <= 1 + 1e-12))
    # uniformly random rotations: concentration close to its floor 1/4
    U = Rotation.random(20000, random_state=1).as_quat()
    assert markley_mean(U).concentration < 0.27


@pytest.mark.parametrize("angle", [0.0, 1e-8, 1e-3, 1.0, 3.0])
def test_spin3_log_exp(angle):
    """quat_log is the half-angle rotation vector (Eq. B.6); quat_exp inverts it (Eq. B.5)."""
    rng = np.random.default_rng(15)
    w = random_rotvec(rng, (4,), angle)
    q = quat_from_matrix(so3_exp(w))
    u = quat_log(q)
    np.testing.assert_allclose(u, 0.5 * w, atol=1e-15, rtol=1e-12)
    np.testing.assert_allclose(quat_exp(u), q, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(quat_exp(rng.normal(size=(5, 3))), axis=-1), 1.0)


def test_lie_bad_input():
    with pytest.raises(InputError):
        so3_log(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="not rotations"):
        so3_log(np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(InputError, match="not rotations"):
        so3_log(np.diag([1.0, 1.0, -1.0]))  # reflection
    with pytest.raises(InputError, match="shape"):
        so3_exp(np.zeros(4))
    with pytest.raises(InputError, match="shape"):
        se3_log(np.eye(3))
    with pytest.raises(InputError, match="last row"):
        se3_log(np.ones((4, 4)))
    with pytest.raises(InputError, match="zero"):
        quat_to_matrix(np.zeros(4))
    with pytest.raises(InputError):
        markley_mean(np.array([[0, 0, 0, 1.0]]), np.array([-1.0]))
    with pytest.raises(InputError, match="zero total weight"):
        markley_mean(np.array([[0, 0, 0, 1.0]]), np.array([0.0]))
    with pytest.raises(InputError):
        SO3HeatKernel(tau=0.0)
    with pytest.raises(InputError):
        SO3HeatKernel(tau=1e-12)  # would need too many terms
    with pytest.raises(InputError, match="not rotations"):
        SO3HeatKernel(0.1)(np.eye(3), 2 * np.eye(3))


# ---------------------------------------------------------------- heat kernels
def test_euclidean_heat_kernel_closed_form_and_gradient():
    rng = np.random.default_rng(16)
    x, y = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    tau = 0.3
    k = euclidean_heat_kernel(x, y, tau)
    np.testing.assert_allclose(k, (4 * np.pi * tau) ** -1.5 * np.exp(-np.sum((x - y) ** 2, 1) / (4 * tau)))
    # integrates to one (1-D check of the normalisation with d = 1)
    s = np.linspace(-10, 10, 20001)[:, None]
    np.testing.assert_allclose(np.trapezoid(euclidean_heat_kernel(s, np.zeros(1), tau), s[:, 0]), 1.0, rtol=1e-10)
    g = euclidean_heat_kernel_grad(x, y, tau, normalized=True)
    eps = 1e-6
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        fd = (euclidean_heat_kernel(x + d, y, tau, normalized=True) - euclidean_heat_kernel(x - d, y, tau, normalized=True)) / (2 * eps)
        np.testing.assert_allclose(g[:, j], fd, atol=1e-9)


def test_so3_character_identities():
    """chi_l(0) = 2l + 1, chi_l(pi) = (-1)^l and the closed form elsewhere."""
    th = np.array([0.3, 1.0, 2.0, 3.0])
    for l in range(8):
        assert so3_character(l, 0.0) == 2 * l + 1
        assert np.isclose(so3_character(l, 1e-9), 2 * l + 1, rtol=1e-12)
        assert np.isclose(so3_character(l, np.pi), (-1) ** l, atol=1e-12)
        np.testing.assert_allclose(so3_character(l, th), np.sin((2 * l + 1) * th / 2) / np.sin(th / 2), atol=1e-12)


def test_so3_kernel_series_definition_and_normalisation():
    """The Chebyshev evaluation equals the character series written out, and k(I) = 1."""
    k = SO3HeatKernel(0.05, l_max=25)
    th = np.linspace(1e-3, np.pi - 1e-3, 50)
    direct = sum((2 * l + 1) * np.exp(-l * (l + 1) * 0.05) * np.sin((2 * l + 1) * th / 2) / np.sin(th / 2) for l in range(26))
    k0 = sum((2 * l + 1) ** 2 * np.exp(-l * (l + 1) * 0.05) for l in range(26))
    np.testing.assert_allclose(k.from_angle(th), direct / k0, rtol=1e-11, atol=1e-14)
    assert k.from_angle(0.0) == pytest.approx(1.0, abs=1e-14)
    raw = SO3HeatKernel(0.05, l_max=25, normalized=False)
    assert raw.from_angle(0.0) == pytest.approx(k0, rel=1e-13)
    assert np.isfinite(k.from_angle(np.pi)) and np.isfinite(k.angle_derivative([0.0, np.pi])).all()
    np.testing.assert_allclose(k.angle_derivative([0.0, np.pi]), 0.0, atol=1e-12)  # even, smooth at 0 and pi
    # d_rot scales the diffusion time
    np.testing.assert_allclose(SO3HeatKernel(0.02, d_rot=2.5).from_angle(th), SO3HeatKernel(0.05).from_angle(th), rtol=1e-12)


def test_so3_kernel_positive_definite():
    """Gram matrices on random rotations have eigenvalues > -1e-10 (several tau, l_max)."""
    R = Rotation.random(150, random_state=3).as_matrix()
    for tau, lmax in ((0.01, None), (0.1, None), (0.5, 3), (0.05, 5)):
        G = SO3HeatKernel(tau, lmax).gram(R)
        np.testing.assert_allclose(G, G.T, atol=1e-14)
        assert np.linalg.eigvalsh(G).min() > -1e-10


def test_se3_kernel_positive_definite():
    rng = np.random.default_rng(17)
    T = make_pose(Rotation.random(120, random_state=4).as_matrix(), rng.normal(scale=0.3, size=(120, 3)))
    G = SE3HeatKernel(0.05).gram(T)
    assert np.linalg.eigvalsh(G).min() > -1e-10
    np.testing.assert_allclose(np.diag(G), 1.0, atol=1e-13)


def test_so3_kernel_close_to_gaussian_for_small_tau():
    """For small tau the normalised kernel is exp(-theta^2/(4 tau)) (theta/2)/sin(theta/2) (the
    short-time heat kernel on SO(3)) to 1e-3 relative, and the plain Gaussian in angle to 2%
    within 3 kernel widths (the (theta/2)/sin(theta/2) volume factor is 1 + theta^2/24)."""
    for tau in (0.005, 0.01):
        k = SO3HeatKernel(tau)
        th = np.linspace(1e-4, 3 * np.sqrt(2 * tau), 40)
        val = k.from_angle(th)
        gauss = np.exp(-th**2 / (4 * tau))
        np.testing.assert_allclose(val, gauss * (th / 2) / np.sin(th / 2), rtol=1e-3)
        np.testing.assert_allclose(val, gauss, rtol=2e-2)


def test_so3_kernel_gradient_finite_differences():
    """grad(R1, R2) = d k(R1 Exp(d), R2)/d d, incl. angles near 0 and pi."""
    rng = np.random.default_rng(18)
    k = SO3HeatKernel(0.1)
    R1 = so3_exp(random_rotvec(rng, (6,)))
    rel = np.concatenate([random_rotvec(rng, (2,)), random_rotvec(rng, (2,), 1e-4), random_rotvec(rng, (2,), np.pi - 1e-3)])
    R2 = R1 @ so3_exp(rel)
    g = k.grad(R1, R2)
    eps = 1e-6
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        fd = (k(R1 @ so3_exp(d), R2) - k(R1 @ so3_exp(-d), R2)) / (2 * eps)
        np.testing.assert_allclose(g[:, j], fd, atol=1e-8)


def test_se3_kernel_value_and_gradients_finite_differences():
    rng = np.random.default_rng(19)
    kern = SE3HeatKernel(0.05, d_rot=2.0)
    T1 = se3_exp(random_twist(rng, (5,)) * 0.3)
    T2 = T1 @ se3_exp(random_twist(rng, (5,)) * 0.2)
    # value is the product of the two factors
    ang = rotation_angle(T1[:, :3, :3], T2[:, :3, :3])
    d2 = np.sum((T1[:, :3, 3] - T2[:, :3, 3]) ** 2, 1)
    np.testing.assert_allclose(kern(T1, T2), np.exp(-d2 / 0.2) * SO3HeatKernel(0.1).from_angle(ang), rtol=1e-12)
    np.testing.assert_allclose(kern(T1, T1), 1.0, atol=1e-13)
    gp, gr = kern.grad(T1, T2)
    gt = kern.grad_twist(T1, T2)
    eps = 1e-6
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        Tp, Tm = T1.copy(), T1.copy()
        Tp[:, :3, 3] += d
        Tm[:, :3, 3] -= d
        np.testing.assert_allclose(gp[:, j], (kern(Tp, T2) - kern(Tm, T2)) / (2 * eps), atol=1e-8)
        Tp, Tm = T1.copy(), T1.copy()
        Tp[:, :3, :3] = T1[:, :3, :3] @ so3_exp(d)
        Tm[:, :3, :3] = T1[:, :3, :3] @ so3_exp(-d)
        np.testing.assert_allclose(gr[:, j], (kern(Tp, T2) - kern(Tm, T2)) / (2 * eps), atol=1e-8)
    for j in range(6):
        d = np.zeros(6)
        d[j] = eps
        fd = (kern(T1 @ se3_exp(d), T2) - kern(T1 @ se3_exp(-d), T2)) / (2 * eps)
        np.testing.assert_allclose(gt[:, j], fd, atol=1e-8)
    # unnormalised kernel carries the Eq. 2.18 prefactor
    raw = SE3HeatKernel(0.05, normalized=False)
    assert raw(T1[0], T1[0]) == pytest.approx((4 * np.pi * 0.05) ** -1.5 * raw.so3.k0_raw, rel=1e-12)


def test_markley_mean_unchecked_path_matches_validated():
    """The hot-loop path (check=False) gives the same mean and concentration on valid input."""
    from scipy.spatial.transform import Rotation

    from heatfields.lie.quaternion import markley_mean

    rng = np.random.default_rng(3)
    q = Rotation.random(5 * 40, random_state=4).as_quat().reshape(5, 40, 4)
    w = (rng.random((5, 40)) > 0.3).astype(float)
    w[:, 0] = 1.0
    a, b = markley_mean(q, w), markley_mean(q, w, check=False)
    np.testing.assert_allclose(a.quaternion, b.quaternion, atol=1e-12)
    np.testing.assert_allclose(a.concentration, b.concentration, atol=1e-12)


def test_numba_so3_series_coefficients_match_closed_forms():
    """lie.so3_series_coefficients (numba-callable; used by the imitation kernels) against the
    closed forms above the series threshold and their limits / Taylor terms below it."""
    import math

    from heatfields.lie import so3_series_coefficients

    for t in (0.3, 0.999, 1.0, 1.7, 3.0):
        s, c = math.sin(t), math.cos(t)
        want = (s / t, (1 - c) / t**2, (t - s) / t**3, (t * t + 2 * c - 2) / (2 * t**4), (2 * t - 3 * s + t * c) / (2 * t**5))
        np.testing.assert_allclose(so3_series_coefficients(t), want, rtol=1e-9 if t < 1 else 1e-14)
    # limits at 0: 1, 1/2, 1/6, 1/24, 1/120 (c3 = sum (-1)^n (n+1) t^2n / (2n+5)!)
    np.testing.assert_allclose(so3_series_coefficients(0.0), (1.0, 0.5, 1 / 6, 1 / 24, 1 / 120), rtol=1e-15)


def test_so3_exp_unchecked_is_so3_exp():
    from heatfields.lie import so3_exp, so3_exp_unchecked

    w = np.random.default_rng(3).normal(size=(5, 3))
    np.testing.assert_array_equal(so3_exp_unchecked(w), so3_exp(w))


def test_rotation_check_determinant_equals_lapack_and_rejects_reflections():
    """as_rotations' closed-form 3 x 3 determinant (Sarrus) against LAPACK's, and a reflection
    (orthonormal, det = -1) still rejected."""
    from heatfields.errors import InputError
    from heatfields.lie.validation import _det3, as_rotations

    A = np.random.default_rng(7).normal(size=(200, 3, 3))
    np.testing.assert_allclose(_det3(A), np.linalg.det(A), rtol=1e-12, atol=1e-12)
    with pytest.raises(InputError, match="not rotations"):
        as_rotations(np.diag([1.0, 1.0, -1.0])[None])
