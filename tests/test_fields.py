"""Surface orientation fields (thesis Sec. 6.2.2), keypoints (App. B.1.1) and bad input."""

from __future__ import annotations

import numpy as np
import pytest

import heatfields as hf
from heatfields.errors import GeometryError, HeatfieldsError, InputError
from heatfields.fields import (
    Keypoints,
    OrientationField,
    auto_keypoints,
    boundary_keypoints,
    elongation,
    frames_from_directions,
    orthonormal_check,
)
from heatfields.geometry import shapes


def fib_sphere(n: int, r: float = 1.0) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return r * np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]


@pytest.fixture(scope="module")
def sphere_field():
    cloud = hf.PointCloud(fib_sphere(2500))
    return OrientationField(cloud, keypoints=([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]), beta=100)


@pytest.fixture(scope="module")
def banana():
    return shapes.banana(1500)


@pytest.fixture(scope="module")
def banana_field(banana):
    return OrientationField(banana, keypoints="auto", beta=1000)


def assert_rotations(F, atol=1e-10):
    err, det = orthonormal_check(F)
    assert err < atol, f"frames not orthonormal: max|R^T R - I| = {err}"
    assert abs(det - 1.0) < 1e-9, f"frames not right-handed: min det = {det}"
    assert np.all(np.isfinite(F))


@pytest.mark.parametrize("make", [
    lambda: shapes.banana(1200), lambda: shapes.pear(1200), lambda: shapes.bent_capsule(1200), lambda: shapes.t_shape(1500),
])
def test_surface_frames_orthonormal_right_handed(make):
    cloud = make()
    kp = "auto" if cloud.params["shape"] != "t_shape" else (cloud.ends[0], cloud.ends[1])  # a T is not elongated
    field = OrientationField(cloud, keypoints=kp, beta=1000)
    F = field.surface_frames
    assert F.shape == (cloud.n_points, 3, 3)
    assert_rotations(F)
    # z is the outward normal, x is tangent
    np.testing.assert_allclose(F[:, :, 2], cloud.normals, atol=1e-12)
    assert np.abs(np.einsum("ij,ij->i", F[:, :, 0], cloud.normals)).max() < 1e-10
    assert not F.flags.writeable


def test_sphere_poles_x_follows_meridians(sphere_field):
    """Keypoints at the poles: x points along the meridians, from the start (south) pole to
    the goal (north) pole."""
    f = sphere_field
    p = f.cloud.points
    north = np.array([0.0, 0.0, 1.0])
    e_north = north - p[:, 2:3] * p
    away = np.abs(p[:, 2]) < 0.95  # the poles themselves are the keypoint singularities
    e_north = e_north[away] / np.linalg.norm(e_north[away], axis=1, keepdims=True)
    cosang = np.einsum("ij,ij->i", f.surface_frames[away, :, 0], e_north)
    assert cosang.min() > 0.99, f"worst angle to the meridian {np.degrees(np.arccos(cosang.min())):.2f} deg"
    # y is along the parallels (east), z outward
    assert np.abs(np.einsum("ij,ij->i", f.surface_frames[away, :, 1], e_north)).max() < 0.15
    np.testing.assert_allclose(f.surface_frames[:, :, 2], p, atol=0.02)  # PCA normals on a unit sphere


def test_progress_runs_from_start_to_goal(sphere_field):
    f = sphere_field
    s = f.progress
    assert s[f.keypoints.start].max() == 0.0 and s[f.keypoints.goal].min() == 1.0
    eq = np.abs(f.cloud.points[:, 2]) < 0.02
    np.testing.assert_allclose(s[eq], 0.5, atol=0.03)  # the equator is halfway (graph geodesics)
    # moving along x increases the progress
    i = np.flatnonzero(np.abs(f.cloud.points[:, 2]) < 0.8)
    ahead = f.cloud.points[i] + 0.05 * f.surface_frames[i, :, 0]
    _, j = f.cloud.nearest(ahead)
    assert np.mean(s[j] > s[i]) > 0.97


def _moved_fields(R, t):
    cloud = shapes.pear(1200, rng=3)
    kp = (cloud.ends[0], cloud.ends[1])
    f0 = OrientationField(hf.PointCloud(cloud.points), keypoints=kp, beta=300)
    moved = hf.PointCloud(cloud.points @ R.T + t)
    f1 = OrientationField(moved, keypoints=(R @ kp[0] + t, R @ kp[1] + t), beta=300)
    np.testing.assert_array_equal(f0.keypoints.indices, f1.keypoints.indices)
    return f0, f1


def test_rotation_rotates_frames():
    """Rotating the cloud and its keypoints rotates the frames by the same rotation."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    f0, f1 = _moved_fields(R, np.zeros(3))
    np.testing.assert_allclose(f1.surface_frames, R @ f0.surface_frames, atol=1e-7)


def test_rigid_motion_moves_frames():
    """Moving the cloud and its keypoints rigidly (rotation and translation) rotates the frames."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    f0, f1 = _moved_fields(R, np.array([0.5, -0.2, 1.0]))
    np.testing.assert_allclose(f1.surface_frames, R @ f0.surface_frames, atol=1e-6)


def _sheet(bend_radius: float | None):
    """A 0.2 x 0.08 m sheet sampled on a grid; optionally bent isometrically around a cylinder."""
    u, v = np.meshgrid(np.linspace(0, 0.2, 60), np.linspace(0, 0.08, 24), indexing="ij")
    u, v = u.ravel(), v.ravel()
    if bend_radius is None:
        P = np.c_[u, v, np.zeros_like(u)]
        eu = np.tile([1.0, 0.0, 0.0], (u.size, 1))
    else:
        R = bend_radius
        P = np.c_[R * np.sin(u / R), v, R * (1 - np.cos(u / R))]
        eu = np.c_[np.cos(u / R), np.zeros_like(u), np.sin(u / R)]
    ev = np.tile([0.0, 1.0, 0.0], (u.size, 1))
    n = np.cross(eu, ev)
    cloud = hf.PointCloud(P, normals=-n)  # normals on the convex side, the same for both
    return cloud, eu, ev


def test_isometric_bending_leaves_field_unchanged_in_local_terms():
    flat, eu0, ev0 = _sheet(None)
    bent, eu1, ev1 = _sheet(0.08)  # bent by 143 degrees, no stretching
    kp = (0, flat.n_points - 1)  # opposite corners: a field that is not aligned with the grid
    f0 = OrientationField(flat, keypoints=kp, beta=200)
    f1 = OrientationField(bent, keypoints=kp, beta=200)
    a0 = np.arctan2(np.einsum("ij,ij->i", f0.surface_frames[:, :, 0], ev0), np.einsum("ij,ij->i", f0.surface_frames[:, :, 0], eu0))
    a1 = np.arctan2(np.einsum("ij,ij->i", f1.surface_frames[:, :, 0], ev1), np.einsum("ij,ij->i", f1.surface_frames[:, :, 0], eu1))
    d = np.degrees(np.abs((a1 - a0 + np.pi) % (2 * np.pi) - np.pi))
    interior = ~(flat.boundary | bent.boundary)
    # the point-cloud Laplacian and gradient are intrinsic up to discretisation: a few degrees
    assert np.median(d) < 1.0 and np.percentile(d[interior], 95) < 4.0, (np.median(d), np.percentile(d, 95))
    # reusing the factorisation after the isometric deformation (with_points) gives the same
    f2 = f0.with_points(bent.points)
    assert f2.solver is f0.solver
    a2 = np.arctan2(np.einsum("ij,ij->i", f2.surface_frames[:, :, 0], ev1), np.einsum("ij,ij->i", f2.surface_frames[:, :, 0], eu1))
    d2 = np.degrees(np.abs((a2 - a0 + np.pi) % (2 * np.pi) - np.pi))
    assert np.median(d2) < 1.0


def test_keypoint_positions_snap_and_equal_indices(banana):
    e = banana.ends
    f_pos = OrientationField(banana, keypoints=(e[0] + 1e-4, e[1]), beta=100)
    _, i0 = banana.nearest(e)
    f_idx = OrientationField(banana, keypoints=(int(i0[0]), int(i0[1])), beta=100)
    np.testing.assert_array_equal(f_pos.keypoints.indices, f_idx.keypoints.indices)
    np.testing.assert_allclose(f_pos.surface_frames, f_idx.surface_frames)


def test_keypoint_errors(banana):
    with pytest.raises(InputError, match="from the nearest surface point"):
        OrientationField(banana, keypoints=([1.0, 1.0, 1.0], banana.ends[1]))
    with pytest.raises(InputError, match="coincide"):
        OrientationField(banana, keypoints=(5, 5))
    with pytest.raises(InputError, match="coincide"):
        OrientationField(banana, keypoints=(banana.ends[0], banana.ends[0] + 1e-5))
    with pytest.raises(InputError, match="out of range"):
        OrientationField(banana, keypoints=(0, banana.n_points))
    with pytest.raises(InputError, match="give a position as floats"):
        OrientationField(banana, keypoints=([0, 0, -1], 3))
    with pytest.raises(InputError, match="keypoints string"):
        OrientationField(banana, keypoints="ends")
    with pytest.raises(InputError):
        OrientationField(banana, keypoints=(0, 1), beta=0.0)
    with pytest.raises(InputError, match="PointCloud"):
        OrientationField(np.zeros((10, 3)), keypoints=(0, 1))
    with pytest.raises(InputError):
        Keypoints([1, 2], [0.0, 1.0])  # zero value
    # weighted sources and sinks, dict form
    f = OrientationField(banana, keypoints={"indices": [0, 1, 500], "weights": [-1.0, -0.5, 2.0]}, beta=100)
    assert f.keypoints.kind == "weighted" and f.keypoints.start.size == 2
    assert_rotations(f.surface_frames)


def test_disconnected_cloud_names_the_pieces():
    a = fib_sphere(800, 0.05)
    b = fib_sphere(400, 0.03) + [0.3, 0.0, 0.0]
    cloud = hf.PointCloud(np.vstack([a, b]))
    with pytest.raises(GeometryError, match=r"start keypoint is on piece \[0\] \(\[800\] points\).*goal is on piece \[1\]"):
        OrientationField(cloud, keypoints=(0, 900))
    with pytest.raises(GeometryError, match=r"keypoints are on piece\(s\) \[0\].*reach piece\(s\) \[1\]"):
        OrientationField(cloud, keypoints=(0, 799))
    f = OrientationField(cloud, keypoints=(0, 799), disconnected="keypoint_piece", beta=100)
    assert f.n_points == 800 and np.array_equal(f.kept_index, np.arange(800))
    assert_rotations(f.surface_frames)


def test_vanishing_directions_are_reported_not_nan():
    P = fib_sphere(500)
    D = np.cross(P, [0.0, 0.0, 1.0])  # vanishes exactly at nothing but is tiny near the poles
    D[:5] = 0.0  # exactly vanishing
    F, singular = frames_from_directions(D, P, P)
    assert singular[:5].all() and singular.sum() >= 5
    assert_rotations(F)
    with pytest.raises(GeometryError, match="vanishes everywhere"):
        frames_from_directions(np.zeros_like(P), P, P)


def test_auto_keypoints_at_the_ends_of_50_deformed_bananas():
    """App. B.1.1: two-stage (iterated) diffusion from the centre finds both ends of 50
    randomly scaled, bent and twisted banana-like shapes (Eq. 6.8-6.9)."""
    from heatfields.geometry.deform import random_deformation

    base = shapes.banana(700)
    worst = 0.0
    for i in range(50):
        c = random_deformation(np.random.default_rng(i))(base)
        ak = auto_keypoints(c, beta=1000)
        e = c.ends
        P = c.points[[ak.start, ak.goal]]
        d = np.linalg.norm(P[:, None, :] - e[None, :, :], axis=2)
        assert d[0].argmin() != d[1].argmin(), f"banana {i}: both keypoints at the same end"
        L = np.linalg.norm(e[0] - e[1])
        worst = max(worst, d.min(axis=1).max() / L)
    # within 8% of the end-to-end length of a true end (measured: max 4-5% at 700-1000 points)
    assert worst < 0.08, worst


def test_auto_keypoints_reuse_the_field_factorisation(banana_field):
    f = banana_field
    assert f.keypoints.kind == "auto" and f.auto is not None
    assert "keypoints" in f.timings and "factorisation" in f.timings
    ak = auto_keypoints(f.cloud, f.solver)
    assert {ak.start, ak.goal} == {f.auto.start, f.auto.goal}
    e = f.cloud.ends
    d = np.linalg.norm(f.cloud.points[[ak.start, ak.goal]][:, None] - e[None], axis=2).min(axis=1)
    assert d.max() < 0.01


def test_auto_keypoints_refuse_round_objects():
    sph = hf.PointCloud(fib_sphere(600, 0.05))
    assert elongation(sph.points) < 1.05
    with pytest.raises(GeometryError, match="not elongated"):
        OrientationField(sph, keypoints="auto")
    ak = auto_keypoints(sph, min_elongation=None)  # forced: returns two distinct points
    assert ak.start != ak.goal


def test_boundary_keypoints_for_coverage():
    bowl = shapes.bowl(1500)
    b = boundary_keypoints(bowl)
    r = np.linalg.norm(bowl.points[b, :2], axis=1)
    assert b.size > 30 and r.min() > 0.9 * np.linalg.norm(bowl.points[:, :2], axis=1).max()
    f = OrientationField(bowl, keypoints="boundary", beta=10)
    assert f.keypoints.kind == "boundary" and f.keypoints.goal.size == 0
    # x points inward: towards the axis of the bowl
    inner = np.flatnonzero((f.progress > 0.1) & (f.progress < 0.8))
    radial = -bowl.points[inner, :2] / np.linalg.norm(bowl.points[inner, :2], axis=1, keepdims=True)
    assert np.mean(np.einsum("ij,ij->i", f.surface_frames[inner, :2, 0], radial) > 0) > 0.95
    with pytest.raises(GeometryError, match="no open boundary"):
        boundary_keypoints(hf.PointCloud(fib_sphere(800)))


def test_errors_share_the_root(banana):
    with pytest.raises(HeatfieldsError):
        OrientationField(banana, keypoints=(0, 0))


def test_mesh_geometry_uses_the_mesh_laplacian():
    """A Mesh works like a cloud (its vertex normals and cotangent Laplacian); on an
    icosphere with keypoints at the poles the x-axes follow the meridians."""
    mesh = shapes.icosphere(1.0, 3)
    f = OrientationField(mesh, keypoints=([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]), beta=50)
    assert f.geometry is mesh and f.n_points == mesh.n_vertices
    assert_rotations(f.surface_frames)
    p = f.cloud.points
    away = np.abs(p[:, 2]) < 0.9
    e_north = np.array([0.0, 0.0, 1.0]) - p[:, 2:3] * p
    e_north = e_north[away] / np.linalg.norm(e_north[away], axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", f.surface_frames[away, :, 0], e_north).min() > 0.98
    F = f.frames(p[:3] * 1.05, n_walks=64, rng=0)  # the workspace uses the vertices as a cloud
    assert orthonormal_check(F)[0] < 1e-10
