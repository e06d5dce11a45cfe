"""Alternatives (App. B.1.3: directed and oriented keypoints) and baselines (App. B.2.3:
vector projection, Euclidean diffusion), with the singularity detector of Fig. B.6."""

from __future__ import annotations

import numpy as np
import pytest

import heatfields as hf
from heatfields.errors import InputError
from heatfields.fields import (
    OrientationField,
    directed_keypoint_field,
    euclidean_diffusion_frames,
    find_singularities,
    oriented_keypoint_field,
    orthonormal_check,
    poincare_index,
    vector_projection_frames,
)
from heatfields.geometry import shapes
from heatfields.lie import rotation_angle


def _ok(F):
    err, det = orthonormal_check(F)
    assert err < 1e-9 and abs(det - 1.0) < 1e-9 and np.all(np.isfinite(F))


def test_directed_keypoints_interpolate_given_directions():
    c = shapes.pear(1500, rng=1)
    idx = np.array([100, 900])
    V = np.cross(c.normals[idx], [0.0, 0.0, 1.0])  # horizontal tangent directions (along parallels)
    f = directed_keypoint_field(c, idx, V)
    _ok(f.surface_frames)
    assert f.kind == "directed"
    vt = V / np.linalg.norm(V, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", f.surface_frames[idx, :, 0], vt), 1.0, atol=0.02)
    np.testing.assert_allclose(f.surface_frames[:, :, 2], c.normals, atol=1e-12)
    # the workspace extension works the same way as for a diffused field
    _ok(f.frames(c.points[:5] + 0.01 * c.normals[:5], n_walks=64, rng=0))
    with pytest.raises(InputError, match="normal to the surface"):
        directed_keypoint_field(c, [3], c.normals[[3]])


def test_oriented_keypoints_spin3_diffusion():
    from scipy.spatial.transform import Rotation

    c = shapes.banana(1500, rng=2)
    idx = np.array([50, 700, 1400])
    R = Rotation.from_rotvec([[0.2, 0.1, 0.0], [0.0, 0.6, 0.3], [-0.4, 0.0, 0.5]]).as_matrix()
    f = oriented_keypoint_field(c, idx, R, beta=300)
    _ok(f.surface_frames)
    # Dirichlet values (App. B.1.3): the field reproduces the given orientation at each keypoint
    assert np.degrees(rotation_angle(f.surface_frames[idx], R)).max() < 1e-6
    # magnitude compensation (Eq. B.9): equal keypoint orientations give that orientation everywhere
    same = oriented_keypoint_field(c, idx, np.repeat(R[:1], 3, axis=0), beta=300, solver=f.solver)
    assert np.degrees(rotation_angle(same.surface_frames, R[0])).max() < 1e-6
    # world-frame independence: rotating the cloud and the keypoint orientations rotates the field
    Q = Rotation.from_rotvec([0.0, 1.2, -0.3]).as_matrix()
    g = oriented_keypoint_field(hf.PointCloud(c.points @ Q.T, normals=c.normals @ Q.T), idx, Q @ R, beta=300)
    assert np.degrees(rotation_angle(g.surface_frames, Q @ f.surface_frames)).max() < 1e-5
    with pytest.raises(InputError):
        oriented_keypoint_field(c, [1, 1], R[:2])
    with pytest.raises(InputError):
        oriented_keypoint_field(c, idx, R + 0.1)  # not rotations


def test_oriented_keypoints_are_held_at_beta_1000():
    """At the thesis default beta = 1000 the keypoint orientations are reproduced (< 1 deg),
    the field is continuous next to them, and a keypoint's neighbours are pulled towards it."""
    from scipy.spatial.transform import Rotation

    c = shapes.banana(1500, rng=2)
    idx = np.array([50, 700, 1400])
    R = Rotation.from_rotvec([[0.9, 0.1, 0.0], [0.0, -0.8, 0.3], [-0.4, 0.0, 1.1]]).as_matrix()
    f = oriented_keypoint_field(c, idx, R, beta=1000.0)
    _ok(f.surface_frames)
    assert np.degrees(rotation_angle(f.surface_frames[idx], R)).max() < 1.0
    _, nb = c.tree.query(c.points[idx], k=6)
    near = np.degrees(rotation_angle(f.surface_frames[nb[:, 1:]], R[:, None]))
    far = np.degrees(rotation_angle(f.surface_frames[idx[[1, 2, 0]]], R))  # other keypoints' orientations
    assert near.max() < 0.5 * far.min()
    from heatfields.diffusion.dirichlet import DirichletHeatSolver

    with pytest.raises(InputError, match="DirichletHeatSolver"):
        oriented_keypoint_field(c, idx, R, solver=hf.HeatSolver(hf.laplacian(c), beta=10.0))
    with pytest.raises(InputError, match="other keypoint"):
        oriented_keypoint_field(c, idx, R, solver=DirichletHeatSolver(hf.laplacian(c), [1, 2, 3], beta=10.0))


def test_poincare_index_on_a_sphere():
    """Sources and sinks have index +1; a smooth field elsewhere has index 0."""
    cloud = shapes.sphere(2000, radius=1.0)
    f = OrientationField(cloud, keypoints=([0, 0, -1.0], [0, 0, 1.0]), beta=100)
    ind = poincare_index(cloud.points, f.surface_frames[:, :, 0], cloud.normals)
    z = cloud.points[:, 2]
    assert np.all(ind[np.abs(z) < 0.9] == 0)
    assert ind[z < -0.9].sum() >= 1 and ind[z > 0.9].sum() >= 1
    rep = find_singularities(cloud.points, f.surface_frames[:, :, 0], cloud.normals, keypoints=f.keypoint_positions)
    assert rep.n_total == 2 and rep.n_spurious == 0


@pytest.mark.parametrize("case", ["t_shape", "bent_capsule"])
def test_vector_projection_has_spurious_singularities(case):
    """Fig. B.6: the vector-projection baseline creates sources/sinks away from the keypoints;
    the diffused field has none beyond the keypoints. (On convex elongated shapes such as the
    banana both are singularity-free; the T-shape with a source and a sink on two arms, and a
    strongly bent capsule, show the difference.)"""
    if case == "t_shape":
        c = shapes.t_shape(2500)
        kp = (c.landmarks["tips"][0], c.landmarks["tips"][2])
    else:
        c = shapes.bent_capsule(2500, curvature=30.0, rng=1)
        kp = (c.ends[0], c.ends[1])
    f = OrientationField(c, keypoints=kp, beta=1000)
    ours = find_singularities(c.points, f.surface_frames[:, :, 0], c.normals, keypoints=f.keypoint_positions)
    Fv, _ = vector_projection_frames(f)
    _ok(Fv)
    vp = find_singularities(c.points, Fv[:, :, 0], c.normals, keypoints=f.keypoint_positions)
    assert ours.n_spurious == 0, [len(m) for m in ours.clusters]
    assert ours.n_total >= 2  # the keypoints themselves
    assert vp.n_spurious >= 1


def test_euclidean_diffusion_cuts_across_the_concavity():
    """Fig. B.7: on a T-shape with a source and a sink on two arms, free-space diffusion
    ignores the surface; its x-axes follow the geodesics to the goal less well than ours,
    most of all in the concave crease."""
    c = shapes.t_shape(2500)
    tips = c.landmarks["tips"]
    f = OrientationField(c, keypoints=(tips[0], tips[2]), beta=1000)
    Fe, _ = euclidean_diffusion_frames(f)
    _ok(Fe)
    d = hf.GeodesicSolver(c).distance(f.keypoints.goal)
    g = -hf.surface_gradient_operator(c).apply(d)
    g -= np.einsum("ij,ij->i", g, c.normals)[:, None] * c.normals
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    crease = np.linalg.norm(c.points, axis=1) < 0.035
    ours = np.einsum("ij,ij->i", f.surface_frames[:, :, 0], g)
    eucl = np.einsum("ij,ij->i", Fe[:, :, 0], g)
    assert ours[crease].mean() > eucl[crease].mean() + 0.05, (ours[crease].mean(), eucl[crease].mean())
    assert ours.mean() > eucl.mean() + 0.1  # measured 0.82 vs 0.62
    # with explicit normals (e.g. the WoS z-axes) the baseline uses them
    Fz, _ = euclidean_diffusion_frames(f, c.points[:10], f.surface_frames[:10, :, 2])
    np.testing.assert_allclose(Fz[:, :, 2], c.normals[:10], atol=1e-12)
