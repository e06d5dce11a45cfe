"""URDF kinematics against an independent implementation: pinocchio's URDF parser and algorithms.

Every link frame (movable-joint links and fixed links: flange, hand) and the geometric Jacobians of
link origins, of points on the links and of the fixed frames agree with pinocchio on 100 random
configurations to 1e-9, for the shipped capsule Panda and UR5 and for the franka_description Panda
with meshes (whose joint origins carry rpy rotations and which has fixed joints and finger branches).
Skipped without pinocchio (``pip install pin``, in the ``check`` extra).
"""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.robots import BUNDLED_URDFS, bundled_urdf, load_bundled

pin = pytest.importorskip("pinocchio")

ATOL = 1e-9


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


@pytest.mark.parametrize("name", sorted(BUNDLED_URDFS))
def test_frames_and_jacobians_match_pinocchio_on_100_configurations(name):
    robot = load_bundled(name)
    ch = robot.chain
    model = pin.buildModelFromUrdf(str(bundled_urdf(name)))
    data = model.createData()
    fid = {f.name: i for i, f in enumerate(model.frames)}
    # our joint k drives chain link k + 1: find pinocchio's q / v index of the joint whose child that link is
    iq, iv = [], []
    for lname in ch.link_names[1:]:
        j = model.frames[fid[lname]].parentJoint
        assert model.joints[j].nq == 1  # revolute / prismatic
        iq.append(model.joints[j].idx_q)
        iv.append(model.joints[j].idx_v)
    rng = np.random.default_rng(7)
    qs = ch.random_configurations(100, rng)
    pts = np.array([[0.03, -0.02, 0.05], [-0.1, 0.04, 0.0]])
    checked_fixed = 0
    for q in qs:
        qp = pin.neutral(model)
        qp[iq] = q
        # branches outside our chain (the Panda's fingers) get any value: they must not matter
        rest = np.setdiff1d(np.arange(model.nq), iq)
        qp[rest] = rng.uniform(0.0, 0.04, len(rest))
        pin.framesForwardKinematics(model, data, qp)
        pin.computeJointJacobians(model, data, qp)
        F = ch.fk(q)
        for k, lname in enumerate(ch.link_names):
            np.testing.assert_allclose(F[k], data.oMf[fid[lname]].homogeneous, atol=ATOL, rtol=0, err_msg=lname)
            if k == 0:
                continue
            Jp = pin.getFrameJacobian(model, data, fid[lname], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, iv]
            np.testing.assert_allclose(ch.jacobian(q, k), Jp, atol=ATOL, rtol=0, err_msg=lname)
            # a point p on the link: v_p = v_o + w x (R p), i.e. J_lin - [R p]x J_ang
            Jq = ch.jacobian(q, k, pts)
            for m, p in enumerate(pts):
                Rp = F[k, :3, :3] @ p
                np.testing.assert_allclose(Jq[m, :3], Jp[:3] - _skew(Rp) @ Jp[3:], atol=ATOL, rtol=0)
                np.testing.assert_allclose(Jq[m, 3:], Jp[3:], atol=ATOL, rtol=0)
        for fname, (k, T) in ch.fixed_frames.items():
            np.testing.assert_allclose(ch.fixed_frame(q, fname), data.oMf[fid[fname]].homogeneous, atol=ATOL, rtol=0,
                                       err_msg=fname)
            Jp = pin.getFrameJacobian(model, data, fid[fname], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, iv]
            np.testing.assert_allclose(ch.jacobian(q, k, T[None, :3, 3])[0], Jp, atol=ATOL, rtol=0, err_msg=fname)
            checked_fixed += 1
    assert checked_fixed >= 100  # every file has at least one fixed frame (flange / tool0 / hand)


def test_meshed_and_capsule_panda_share_their_kinematics_up_to_the_limits():
    """The franka_description file and the DH-written file give the same frames (both use the
    modified-DH link frames), although the first has rpy joint origins and the second does not."""
    a, b = load_bundled("panda_meshes"), load_bundled("panda")
    q = b.chain.random_configurations(100, np.random.default_rng(3))
    np.testing.assert_allclose(a.chain.fk(q), b.chain.fk(q), atol=1e-9, rtol=0)
    # pybullet's franka file keeps the hardware limits a little wider than Franka's documented ones
    assert np.all(a.chain.lower <= b.chain.lower) and np.all(a.chain.upper >= b.chain.upper)


def test_fixed_joints_mid_chain_rpy_origins_prismatic_and_continuous_joints_match_pinocchio(tmp_path):
    """A synthetic chain exercising every joint type and origin form the reader supports."""
    rng = np.random.default_rng(11)

    def origin():
        xyz = " ".join(f"{v:.17g}" for v in rng.uniform(-0.3, 0.3, 3))
        rpy = " ".join(f"{v:.17g}" for v in rng.uniform(-np.pi, np.pi, 3))
        return f'<origin xyz="{xyz}" rpy="{rpy}"/>'

    joints = [("revolute", "0 0 1"), ("fixed", None), ("prismatic", "0.6 0 0.8"), ("continuous", "0 1 0"),
              ("fixed", None), ("fixed", None), ("revolute", "1 0 0"), ("fixed", None)]
    links = "".join(f'<link name="l{i}"/>' for i in range(len(joints) + 1))
    js = []
    for i, (t, ax) in enumerate(joints):
        lim = '<limit lower="-0.4" upper="0.5" velocity="1" effort="1"/>' if t in ("revolute", "prismatic") else ""
        axis = f'<axis xyz="{ax}"/>' if ax else ""
        js.append(f'<joint name="j{i}" type="{t}"><parent link="l{i}"/><child link="l{i + 1}"/>{origin()}{axis}{lim}</joint>')
    f = tmp_path / "mixed.urdf"
    f.write_text(f'<robot name="mixed">{links}{"".join(js)}</robot>')
    from heatfields.robots import load_urdf

    ch = load_urdf(f).chain
    assert ch.joint_types == ("revolute", "prismatic", "revolute", "revolute")
    model = pin.buildModelFromUrdf(str(f))
    data = model.createData()
    fid = {fr.name: i for i, fr in enumerate(model.frames)}
    qs = rng.uniform(-0.4, 0.5, (100, 4))
    qs[:, 2] = rng.uniform(-np.pi, np.pi, 100)  # the continuous joint
    for q in qs:
        qp = np.array([q[0], q[1], np.cos(q[2]), np.sin(q[2]), q[3]])  # pinocchio: continuous = (cos, sin)
        pin.framesForwardKinematics(model, data, qp)
        pin.computeJointJacobians(model, data, qp)
        F = ch.fk(q)
        for k, lname in enumerate(ch.link_names):
            np.testing.assert_allclose(F[k], data.oMf[fid[lname]].homogeneous, atol=ATOL, rtol=0, err_msg=lname)
        for fname in ("l2", "l5", "l6", "l8"):  # fixed links, in the middle and at the end
            idx, T = ch.fixed_frames[fname]
            np.testing.assert_allclose(ch.fk(q)[idx] @ T, data.oMf[fid[fname]].homogeneous, atol=ATOL, rtol=0)
            Jp = pin.getFrameJacobian(model, data, fid[fname], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            # pinocchio's velocity order is the chain's (one column per joint, continuous included)
            np.testing.assert_allclose(ch.jacobian(q, idx, T[None, :3, 3])[0], Jp, atol=ATOL, rtol=0, err_msg=fname)
