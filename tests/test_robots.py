"""Serial chains (DH standard / modified), Jacobians, manipulability, link shapes, agents."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from heatfields.errors import GeometryError, InputError
from heatfields.robots.chain import SerialChain, damped_pinv, manipulability
from heatfields.robots.robot import FRANKA_LOWER, FRANKA_UPPER, franka_panda, planar_arm
from heatfields.robots.shapes import Capsule, LinkGeometry, poisson_disk_sample

# Franka Panda joints as in its URDF (franka_description): origin xyz, roll about x, then Rz(q).
_URDF = [
    ((0, 0, 0.333), 0.0),
    ((0, 0, 0), -np.pi / 2),
    ((0, -0.316, 0), np.pi / 2),
    ((0.0825, 0, 0), np.pi / 2),
    ((-0.0825, 0.384, 0), -np.pi / 2),
    ((0, 0, 0), np.pi / 2),
    ((0.088, 0, 0), np.pi / 2),
]


def _urdf_fk(q):
    """Independent Franka FK from the URDF joint origins (not from DH)."""
    T = np.eye(4)
    out = [T.copy()]
    for (xyz, roll), qi in zip(_URDF, q):
        A = np.eye(4)
        A[:3, :3] = Rotation.from_euler("x", roll).as_matrix()
        A[:3, 3] = xyz
        Rz = np.eye(4)
        Rz[:3, :3] = Rotation.from_euler("z", qi).as_matrix()
        T = T @ A @ Rz
        out.append(T.copy())
    return np.array(out)


def _random_standard_chain(rng, n=5):
    return SerialChain(rng.uniform(-0.5, 0.5, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-np.pi, np.pi, n),
                       convention="standard", offset=rng.uniform(-1, 1, n))


# ----------------------------------------------------------------------------- forward kinematics
def test_franka_fk_known_pose_and_urdf():
    robot = franka_panda()
    F = robot.chain.fk(np.zeros(7))
    flange = F[7] @ np.array([0, 0, 0.107, 1.0])
    np.testing.assert_allclose(flange[:3], [0.088, 0.0, 0.926], atol=1e-12)  # documented home flange
    np.testing.assert_allclose(F[7][:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    rng = np.random.default_rng(0)
    qs = robot.chain.random_configurations(20, rng)
    Fb = robot.chain.fk(qs)  # batched
    assert Fb.shape == (20, 8, 4, 4)
    for q, Fq in zip(qs, Fb):
        np.testing.assert_allclose(Fq, _urdf_fk(q), atol=1e-12)


def test_standard_dh_matches_product_of_exponentials():
    rng = np.random.default_rng(1)
    ch = _random_standard_chain(rng)
    F0 = ch.fk(np.zeros(ch.n_joints))
    screws = []
    for i in range(ch.n_joints):  # joint i about z_{i-1} through o_{i-1} at home
        w, p = F0[i][:3, 2], F0[i][:3, 3]
        S = np.zeros((4, 4))
        S[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
        S[:3, 3] = -np.cross(w, p)
        screws.append(S)
    for q in rng.uniform(-np.pi, np.pi, (10, ch.n_joints)):
        T = np.eye(4)
        for i in range(ch.n_joints):
            T = T @ expm(screws[i] * q[i])
            np.testing.assert_allclose(ch.fk(q)[i + 1], T @ F0[i + 1], atol=1e-10)


def test_planar_arm_fk_closed_form():
    arm = planar_arm([0.3, 0.2, 0.1], base=(0.5, 0.4))
    q = np.array([0.3, -1.1, 0.7])
    F = arm.chain.fk(q)
    c = np.cumsum(q)
    tip = np.array([0.5, 0.4]) + [np.sum([0.3, 0.2, 0.1] * np.cos(c)), np.sum([0.3, 0.2, 0.1] * np.sin(c))]
    np.testing.assert_allclose(F[3][:2, 3], tip, atol=1e-14)
    assert F[3][2, 3] == 0.0
    assert arm.reach() == pytest.approx(0.6)
    assert arm.task_rows == (0, 1, 5)


# ----------------------------------------------------------------------------- Jacobians
def _fd_jacobian(chain, q, link, pts, h=1e-6):
    n = chain.n_joints
    J = np.zeros((len(pts), 6, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        pp = chain.points_world(q + e, link, pts)
        pm = chain.points_world(q - e, link, pts)
        J[:, :3, k] = (pp - pm) / (2 * h)
        Rp = chain.link_transform(q + e, link)[:3, :3]
        Rm = chain.link_transform(q - e, link)[:3, :3]
        J[:, 3:, k] = Rotation.from_matrix(Rp @ Rm.T).as_rotvec() / (2 * h)
    return J


@pytest.mark.parametrize("which", ["franka", "standard"])
def test_jacobian_matches_finite_differences_at_link_points(which):
    rng = np.random.default_rng(2)
    if which == "franka":
        robot = franka_panda()
        ch = robot.chain
        links = ["link5", "link6", "link7"]
        pts = {l: robot.geometry(l).sample_agents(0.03, rng)[:6] for l in links}
    else:
        ch = _random_standard_chain(rng)
        links = [2, 4, 5]
        pts = {l: rng.uniform(-0.3, 0.3, (4, 3)) for l in links}
    for q in ch.random_configurations(3, rng):
        for l in links:
            J = ch.jacobian(q, l, pts[l])
            np.testing.assert_allclose(J, _fd_jacobian(ch, q, l, pts[l]), atol=1e-8)
            i = ch.link_index(l)
            assert np.all(J[..., i:] == 0.0)  # joints beyond the link do not move it


def test_jacobian_batches():
    robot = franka_panda()
    qs = robot.chain.random_configurations(4, 3)
    pts = np.array([[0.0, 0.0, 0.05], [0.01, 0.02, 0.0]])
    Jb = robot.chain.jacobian(qs, "link7", pts)
    assert Jb.shape == (4, 2, 6, 7)
    for b in range(4):
        np.testing.assert_allclose(Jb[b], robot.chain.jacobian(qs[b], "link7", pts), atol=1e-14)
    assert robot.chain.jacobian(qs[0], "link7").shape == (6, 7)


def test_manipulability_is_sqrt_det_jjt():
    robot = franka_panda()
    rng = np.random.default_rng(4)
    q = robot.chain.random_configurations(1, rng)[0]
    J7 = robot.chain.jacobian(q, "link7", robot.geometry("link7").com[None])[0]
    mu = manipulability(J7)
    assert mu == pytest.approx(np.sqrt(np.linalg.det(J7 @ J7.T)), rel=1e-12)
    assert mu == pytest.approx(np.prod(np.linalg.svd(J7, compute_uv=False)), rel=1e-9)
    # link 5 moves with 5 joints: its 6-row Jacobian is rank 5, so mu = 0 (thesis: negligible weight)
    J5 = robot.chain.jacobian(q, "link5", robot.geometry("link5").com[None])[0]
    assert manipulability(J5) < 1e-8 * mu
    assert manipulability(J5, rows=(0, 1, 2)) > 1e-3
    # planar arm: |det| of the (vx, vy, wz) rows; zero when stretched
    arm = planar_arm([0.3, 0.2, 0.1])
    Jp = arm.chain.jacobian(np.array([0.4, 0.0, 0.0]), 3)
    assert manipulability(Jp, rows=(0, 1)) == pytest.approx(0.0, abs=1e-12)
    Jb = arm.chain.jacobian(np.array([0.4, 0.5, -0.3]), 3)
    assert manipulability(Jb, rows=(0, 1, 5)) == pytest.approx(abs(np.linalg.det(Jb[[0, 1, 5]])), rel=1e-12)


def test_damped_pinv_equals_weighted_pseudoinverse_when_well_conditioned():
    """Eq. 3.13: (J^T W J)^-1 J^T W v for a full-column-rank stacked task."""
    rng = np.random.default_rng(5)
    J = rng.standard_normal((9, 4))
    w = np.repeat([1.0, 0.3, 0.05], 3)
    v = rng.standard_normal(9)
    sw = np.sqrt(w)
    x, lam = damped_pinv(sw[:, None] * J, sw * v)
    W = np.diag(w)
    np.testing.assert_allclose(x, np.linalg.solve(J.T @ W @ J, J.T @ W @ v), atol=1e-12)
    assert lam == 0.0
    # singular task: bounded, damped
    Js = np.array([[1.0, 0.0], [1.0, 0.0]])
    x, lam = damped_pinv(Js, np.array([1.0, -1.0]))
    assert np.all(np.isfinite(x)) and lam > 0


# ----------------------------------------------------------------------------- limits and names
def test_joint_limits_and_link_names():
    robot = franka_panda()
    ch = robot.chain
    np.testing.assert_array_equal(ch.lower, FRANKA_LOWER)
    np.testing.assert_array_equal(ch.upper, FRANKA_UPPER)
    q = np.zeros(7)
    assert not ch.within_limits(q)  # joint 4 must be negative on the Panda
    qc = ch.clamp(q)
    assert ch.within_limits(qc) and qc[3] == FRANKA_UPPER[3]
    qs = ch.random_configurations(50, 0, margin=0.1)
    assert ch.within_limits(qs).all()
    with pytest.raises(InputError, match="valid links are"):
        ch.link_index("link9")
    with pytest.raises(InputError, match="links with a shape"):
        planar_arm([1.0]).geometry("link0")
    with pytest.raises(InputError, match=r"\(\.\.\., 7\)"):
        ch.fk(np.zeros(6))
    with pytest.raises(InputError, match="NaN"):
        ch.fk(np.full(7, np.nan))


# ----------------------------------------------------------------------------- shapes and agents
def test_capsule_geometry_and_surface_samples():
    c = Capsule([0, 0, 0], [0, 0, 0.2], 0.05)
    assert c.volume == pytest.approx(np.pi * 0.05**2 * 0.2 + 4 / 3 * np.pi * 0.05**3)
    assert c.area == pytest.approx(2 * np.pi * 0.05 * 0.2 + 4 * np.pi * 0.05**2)
    pts = c.sample_surface(4000, 0)
    np.testing.assert_allclose(c.distance(pts), 0.0, atol=1e-12)
    # uniform by area: fraction on the cylinder part
    frac_cyl = np.mean((pts[:, 2] > 0) & (pts[:, 2] < 0.2) & (np.abs(np.hypot(pts[:, 0], pts[:, 1]) - 0.05) < 1e-12))
    assert frac_cyl == pytest.approx(0.2 / (0.2 + 2 * 0.05), abs=0.03)
    with pytest.raises(GeometryError):
        Capsule([0, 0, 0], [0, 0, 0], 0.0)


def test_poisson_disk_agents_on_link_union():
    geom = franka_panda().geometry("link6")
    spacing = 0.02
    pts = geom.sample_agents(spacing, rng=7)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts))
    assert d.min() >= spacing * (1 - 1e-9)
    np.testing.assert_allclose(geom.distance(pts), 0.0, atol=1e-9)  # on the union surface
    # reasonable density: maximal Poisson-disk sets have ~0.6-0.9 points per spacing^2 of area
    assert 0.4 < len(pts) * spacing**2 / geom.area < 1.2
    np.testing.assert_array_equal(pts, geom.sample_agents(spacing, rng=7))  # deterministic
    seg = LinkGeometry([Capsule([-0.1, 0, 0], [0, 0, 0], 0.0)]).sample_agents(0.01)
    assert len(seg) == 11
    np.testing.assert_allclose(np.diff(seg[:, 0]), 0.01)
    with pytest.raises(InputError):
        poisson_disk_sample([], 0.1)
