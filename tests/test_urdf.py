"""URDF robots: the reader against the independent DH implementation, shapes, limits and bad files."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import FileFormatError
from heatfields.robots import SerialChain, bundled_urdf, franka_panda, load_urdf
from heatfields.robots.collision import segment_closest_points


def test_panda_urdf_frames_match_the_dh_chain_on_100_configurations():
    u, d = load_urdf(bundled_urdf("panda")), franka_panda()
    q = d.chain.random_configurations(100, np.random.default_rng(0))
    np.testing.assert_allclose(u.chain.fk(q), d.chain.fk(q), atol=1e-9, rtol=0)
    Fd = d.chain.fk(q)
    flange = Fd[:, 7, :3, 3] + 0.107 * Fd[:, 7, :3, 2]
    np.testing.assert_allclose(u.chain.fixed_frame(q, "panda_link8")[:, :3, 3], flange, atol=1e-9, rtol=0)
    pts = np.array([[0.01, 0.02, 0.1], [0.0, -0.05, 0.0]])
    np.testing.assert_allclose(u.chain.jacobian(q, 7, pts), d.chain.jacobian(q, 7, pts), atol=1e-9, rtol=0)
    np.testing.assert_array_equal(u.chain.acceleration_limit, d.chain.acceleration_limit)
    np.testing.assert_array_equal(u.chain.jerk_limit, d.chain.jerk_limit)
    np.testing.assert_allclose(u.chain.lower, d.chain.lower)
    # capsule shapes identical to the DH model's (cylinders read as capsules)
    for name, g in d.links.items():
        for cu, cd in zip(u.links["panda_" + name].capsules, g.capsules):
            ends = sorted([tuple(np.round(cu.p0, 12)), tuple(np.round(cu.p1, 12))])
            assert ends == sorted([tuple(np.round(cd.p0, 12)), tuple(np.round(cd.p1, 12))]) and cu.radius == cd.radius


def test_ur5_urdf_matches_standard_dh_on_100_configurations():
    u = load_urdf(bundled_urdf("ur5"))
    dh = SerialChain([0, -0.425, -0.39225, 0, 0, 0], [0.089159, 0, 0, 0.10915, 0.09465, 0.0823],
                     [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0], convention="standard")
    q = dh.random_configurations(100, np.random.default_rng(1))
    Fs, Fu = dh.fk(q), u.chain.fk(q)
    # URDF link i+1 = DH frame i turned by q_{i+1} about its z: same origin
    np.testing.assert_allclose(Fu[:, 2:7, :3, 3], Fs[:, 1:6, :3, 3], atol=1e-9, rtol=0)
    np.testing.assert_allclose(u.chain.fixed_frame(q, "tool0"), Fs[:, 6], atol=1e-9, rtol=0)
    # the Jacobian is the finite-difference derivative of the tool position
    q0, eps = q[3], 1e-6
    J = u.chain.jacobian(q0, 6, np.array([[0.0, 0.0, 0.0823]]))[0][:3]
    fd = np.stack([(u.chain.fixed_frame(q0 + eps * e, "tool0")[:3, 3] - u.chain.fixed_frame(q0 - eps * e, "tool0")[:3, 3]) / (2 * eps)
                   for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(J, fd, atol=1e-7)


def test_prismatic_and_fixed_joints_and_bad_files(tmp_path):
    f = tmp_path / "slider.urdf"
    f.write_text("""<robot name="s"><link name="a"><collision><geometry><box size="0.1 0.1 0.4"/></geometry></collision></link>
      <link name="m"/><link name="b"><collision><geometry><sphere radius="0.05"/></geometry></collision></link><link name="tip"/>
      <joint name="f" type="fixed"><parent link="a"/><child link="m"/><origin xyz="0 0 1"/></joint>
      <joint name="p" type="prismatic"><parent link="m"/><child link="b"/><axis xyz="1 0 0"/><limit lower="0" upper="0.5" velocity="1"/></joint>
      <joint name="r" type="revolute"><parent link="b"/><child link="tip"/><origin xyz="0.2 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="2"/></joint>
    </robot>""")
    r = load_urdf(f)
    assert r.chain.joint_types == ("prismatic", "revolute")
    F = r.chain.fk([0.3, np.pi / 2])
    np.testing.assert_allclose(F[1, :3, 3], [0.3, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose(F[2, :3, 3], [0.5, 0, 1.0], atol=1e-12)
    J = r.chain.jacobian([0.3, 0.2], 2, np.array([[0.1, 0.0, 0.0]]))[0]
    np.testing.assert_allclose(J[:3, 0], [1, 0, 0], atol=1e-12)  # prismatic column: the axis
    np.testing.assert_allclose(J[3:, 0], 0, atol=1e-12)
    box = r.geometry("a").capsules[0]
    assert box.radius == pytest.approx(0.5 * np.hypot(0.1, 0.1))
    bad = tmp_path / "mesh.urdf"
    bad.write_text('<robot name="m"><link name="a"/><link name="b"><collision><geometry><mesh filename="x.stl"/></geometry>'
                   '</collision></link><joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint></robot>')
    with pytest.raises(FileFormatError, match="mesh 'x.stl' not found"):
        load_urdf(bad)
    (tmp_path / "x.urdf").write_text("<robot><link")
    with pytest.raises(FileFormatError, match="not valid XML"):
        load_urdf(tmp_path / "x.urdf")


def test_segment_closest_points_against_brute_force():
    rng = np.random.default_rng(2)
    s = np.linspace(0, 1, 801)
    for k in range(60):
        P = rng.normal(size=(4, 3))
        if k % 4 == 0:
            P[3] = P[2] + 0.7 * (P[1] - P[0])  # parallel
        ca, cb = segment_closest_points(*P)
        A, B = P[0] + s[:, None] * (P[1] - P[0]), P[2] + s[:, None] * (P[3] - P[2])
        brute = np.min(np.linalg.norm(A[:, None] - B[None], axis=-1))
        # the closest pair is never farther than any sampled pair, and the samples come within discretisation
        assert brute - 2e-3 <= np.linalg.norm(ca - cb) <= brute + 1e-12
