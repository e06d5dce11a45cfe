"""Workspace orientation fields by Walk on Spheres (Sec. 6.2.3), multi-surface scenes with
primitives (Sec. 6.3.5), the nearest-frame baseline and Table B.1 (App. B.2.3)."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import GeometryError, InputError
from heatfields.fields import (
    FieldScene,
    OrientationField,
    compare_on_slice,
    grid_smoothness,
    orthonormal_check,
    orthonormalize,
    vector_diffusion_frames,
)
from heatfields.geometry import shapes
from heatfields.geometry.primitives import Line, Plane, Sphere
from heatfields.lie import rotation_angle


@pytest.fixture(scope="module")
def field():
    return OrientationField(shapes.banana(1500), keypoints="auto", beta=1000)


def offsets(field, d, n=40, seed=0):
    rng = np.random.default_rng(seed)
    i = rng.choice(field.n_points, n, replace=False)
    return i, field.cloud.points[i] + d * field.cloud.normals[i]


def test_workspace_frames_orthonormal_right_handed(field):
    _, X = offsets(field, 0.02)
    far = np.array([[0.3, 0.2, -0.1], [0.0, 0.0, 0.5]])
    F = field.frames(np.vstack([X, far]), n_walks=256, rng=1)
    assert F.shape == (X.shape[0] + 2, 3, 3)
    err, det = orthonormal_check(F)
    assert err < 1e-10 and abs(det - 1) < 1e-10


def test_workspace_frames_match_surface_near_it(field):
    i, X = offsets(field, 0.5 * field.cloud.h)  # inside the epsilon-shell: walks stop at once
    F = field.frames(X, n_walks=64, rng=2)
    ang = rotation_angle(F, field.surface_frames[i])
    assert np.degrees(ang).max() < 1e-6
    i, X = offsets(field, 0.006)
    q = field.query(X, n_walks=256, rng=3)
    ang = np.degrees(rotation_angle(q.frames, field.surface_frames[i]))
    assert np.median(ang) < 6.0, np.median(ang)  # smooth extension: close to the surface frame
    np.testing.assert_allclose(q.distance, 0.006, atol=0.5 * field.cloud.h)
    assert np.all(np.abs(q.smoothed_distance - 0.006) < 0.003)
    assert np.all((q.progress >= 0) & (q.progress <= 1))
    np.testing.assert_allclose(q.surface_progress, field.progress[i], atol=0.05)


def test_same_seed_same_frames(field):
    _, X = offsets(field, 0.02, n=5)
    a = field.frames(X, rng=7)
    b = field.frames(X, rng=7)
    np.testing.assert_array_equal(a, b)


def test_workspace_rotation_equivariance():
    """Rotating cloud and keypoints rotates the WoS frames (up to Monte Carlo error)."""
    from scipy.spatial.transform import Rotation

    import heatfields as hf

    c = shapes.pear(1000, rng=3)
    R = Rotation.from_rotvec([0.0, 0.9, 0.4]).as_matrix()
    kp = (c.ends[0], c.ends[1])
    f0 = OrientationField(hf.PointCloud(c.points), keypoints=kp, beta=300)
    f1 = OrientationField(hf.PointCloud(c.points @ R.T), keypoints=(R @ kp[0], R @ kp[1]), beta=300)
    X = c.points[::100] + 0.015 * c.normals[::100]
    F0 = f0.frames(X, n_walks=512, rng=0)
    F1 = f1.frames(X @ R.T, n_walks=512, rng=1)
    ang = np.degrees(rotation_angle(F1, R @ F0))
    assert np.median(ang) < 3.0 and ang.max() < 12.0, (np.median(ang), ang.max())


def test_scene_with_plane_line_and_enclosing_sphere(field):
    """Sec. 6.3.5 / Fig. 6.6B: a cloud on a table (plane) with a line and an enclosing sphere."""
    P = field.cloud.points
    z0 = P[:, 2].min() - 0.02
    table = Plane((0.0, 0.0, z0), (0.0, 0.0, 1.0), x_axis=(1.0, 0.0, 0.0))
    line = Line((0.15, -0.05, z0 + 0.05), (0.15, 0.05, z0 + 0.05))
    big = Sphere(P.mean(axis=0), 0.4)
    scene = FieldScene([field], [table, line], enclosing=(big, np.eye(3)))
    X = np.array([[0.0, 0.1, z0 + 0.002], [0.05, 0.0, 0.0], [0.1, 0.1, 0.1]])
    q = scene.query(X, n_walks=256, rng=4)
    err, det = orthonormal_check(q.frames)
    assert err < 1e-10 and abs(det - 1) < 1e-10
    # just above the table: the table's analytic frame (z up, x along its x_axis)
    assert np.degrees(rotation_angle(q.frames[0], np.eye(3))) < 5.0
    assert q.distance[0] == pytest.approx(0.002, abs=1e-9)
    assert q.boundary_fraction.shape == (3, 4)
    np.testing.assert_allclose(q.boundary_fraction.sum(axis=1), 1.0)
    with pytest.raises(InputError, match="outside the enclosing"):
        scene.query([[0.0, 0.0, 1.0]])
    # an enclosing sphere makes every walk end (no escapes)
    assert q.n_escaped.sum() == 0


def test_empty_scene_and_bad_primitives():
    with pytest.raises(InputError, match="scene is empty"):
        FieldScene([], [])
    with pytest.raises(InputError):
        FieldScene(["not a field"])
    with pytest.raises(InputError):
        FieldScene([], [("not a primitive", np.eye(3))])
    only_plane = FieldScene([], [Plane((0, 0, 0), (0, 0, 1))], epsilon=1e-4)  # unbounded: no length scale
    F = only_plane.frames([[0.0, 0.0, 0.3]], n_walks=64, rng=0)
    assert np.degrees(rotation_angle(F[0], Plane((0, 0, 0), (0, 0, 1)).frame_at([[0.0, 0.0, 0.3]])[0])) < 1e-6


def test_inside_and_far_queries(field):
    P = field.cloud.points
    c = field.cloud.ends.mean(axis=0) * 0 + P[np.argmin(np.abs(field.progress - 0.5))]
    inside = c - 0.008 * field.cloud.normals[np.argmin(np.abs(field.progress - 0.5))]
    q = field.query(inside[None], n_walks=128, rng=0)
    assert q.inside[0] and q.distance[0] < 0
    assert orthonormal_check(q.frames)[0] < 1e-10
    with pytest.raises(GeometryError, match="inside an object"):
        field.query(inside[None], inside="raise")
    with pytest.raises(InputError, match="far outside the scene"):
        field.query([[50.0, 0.0, 0.0]])
    # far but allowed: walks escape, more walks are added until enough terminate
    q = field.query([[1.5, 0.0, 0.0]], n_walks=64, rng=1, min_terminated=8)
    assert q.n_terminated[0] >= 8 and np.all(np.isfinite(q.frames))
    with pytest.raises(InputError):
        field.query([[np.nan, 0.0, 0.0]])
    with pytest.raises(InputError):
        field.query([[0.0, 0.0, 0.1]], inside="maybe")


def test_nearest_frame_rougher_than_workspace_diffusion(field):
    """App. B.2.3 / Fig. B.5: the nearest-frame baseline has a larger mean neighbour angle on
    a slice through the banana's plane of symmetry (thesis: about 1.5x)."""
    P = field.cloud.points
    c = 0.5 * (P.max(axis=0) + P.min(axis=0))
    cmp = compare_on_slice(field, c, [1, 0, 0], [0, 0, 1], 0.12, 20, n_walks=256, rng=0,
                           methods=("orientation diffusion", "nearest frame"))
    assert cmp.mask.sum() > 200
    ratio = cmp.ratio("nearest frame")
    assert ratio > 1.2, ratio  # measured 1.5-1.9 at 12-28 grid points per side
    assert cmp.stats["nearest frame"].max > cmp.stats["orientation diffusion"].max


def test_table_b1_orientation_diffusion_smoothest(field):
    P = field.cloud.points
    c = 0.5 * (P.max(axis=0) + P.min(axis=0))
    cmp = compare_on_slice(field, c, [1, 0, 0], [0, 0, 1], 0.12, 16, n_walks=256, rng=1)
    t = cmp.table()
    ours = t["orientation diffusion"]["mean_deg"]
    assert ours < t["vector diffusion (Z-fixed)"]["mean_deg"]
    assert ours < 1.05 * t["vector diffusion (SVD)"]["mean_deg"]  # thesis: 6.25 vs 7.12 deg (SVD)


def test_grid_smoothness_closed_form():
    """A field whose x-axis turns by a fixed angle per grid step has exactly that metric."""
    H, W, step = 6, 8, np.radians(3.0)
    a = step * (np.arange(W)[None, :] + 0 * np.arange(H)[:, None])
    F = np.zeros((H, W, 3, 3))
    F[..., 0, 0], F[..., 2, 0] = np.cos(a), np.sin(a)  # x-axis in the xz plane
    F[..., 1, 1] = 1.0
    F[..., :, 2] = np.cross(F[..., :, 0], F[..., :, 1])
    s = grid_smoothness(F, plane=(np.array([1.0, 0, 0]), np.array([0, 0, 1.0])))
    pairs = H * (W - 1) + (H - 1) * W
    assert s.n_pairs == pairs
    np.testing.assert_allclose(s.mean, 3.0 * H * (W - 1) / pairs)
    np.testing.assert_allclose(s.max, 3.0)
    s3 = grid_smoothness(F)  # 3-D angle: the same here
    np.testing.assert_allclose(s3.mean, s.mean, atol=1e-6)
    const = np.tile(np.eye(3), (4, 4, 1, 1))
    assert grid_smoothness(const).max == 0.0
    with pytest.raises(InputError):
        grid_smoothness(const, mask=np.zeros((4, 4), bool))


def test_orthonormalize_svd_and_gram_schmidt():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    R = Rotation.random(50, random_state=1).as_matrix()
    M = R + 0.1 * rng.normal(size=R.shape)
    S = orthonormalize(M, "svd")
    Z = orthonormalize(M, "gram_schmidt_z")
    G = orthonormalize(M, "gram_schmidt")
    for A in (S, Z, G):
        err, det = orthonormal_check(A)
        assert err < 1e-12 and abs(det - 1) < 1e-12
    # SVD is the Frobenius-nearest rotation: never farther than the Gram-Schmidt variants
    dS = np.linalg.norm(M - S, axis=(1, 2))
    assert np.all(dS <= np.linalg.norm(M - Z, axis=(1, 2)) + 1e-12)
    assert np.all(dS <= np.linalg.norm(M - G, axis=(1, 2)) + 1e-12)
    # Z-fixed keeps the direction of the z column
    zc = M[:, :, 2] / np.linalg.norm(M[:, :, 2], axis=1, keepdims=True)
    np.testing.assert_allclose(Z[:, :, 2], zc, atol=1e-12)
    np.testing.assert_allclose(vector_diffusion_frames(2.0 * R, "svd"), R, atol=1e-12)
    with pytest.raises(InputError):
        orthonormalize(M, "qr")


def test_scene_with_two_surfaces(field):
    """Two objects (Fig. 6.6A): each query is influenced by both; near each object its own
    frames dominate."""
    import heatfields as hf

    other_cloud = hf.PointCloud(field.cloud.points + [0.15, 0.0, 0.0], normals=field.cloud.normals)
    other = OrientationField(other_cloud, keypoints=tuple(field.keypoints.indices[::-1]), beta=1000)
    scene = FieldScene([field, other])
    i, X = offsets(field, 0.004, n=10, seed=5)
    q = scene.query(X, n_walks=256, rng=0)
    assert np.all(q.boundary_fraction[:, 0] > 0.6)
    ang = np.degrees(rotation_angle(q.frames, field.surface_frames[i]))
    assert np.median(ang) < 10.0
    mid = np.array([[0.075 + field.cloud.points[:, 0].mean(), 0.0, 0.0]])
    qm = scene.query(mid, n_walks=512, rng=1)
    assert 0.2 < qm.boundary_fraction[0, 0] < 0.8  # halfway: walks end on both
    assert orthonormal_check(qm.frames)[0] < 1e-10


def test_enclosing_sphere_cost_against_exact_exterior_and_finite_escape():
    """Sec. 6.3.5: with the exact exterior jump an escape costs one move, so an enclosing
    sphere cannot save walk steps here (the thesis' 1.5x saving is against walks that must
    travel out to a far escape radius). With the objects' shell width on the sphere it costs
    few extra steps, and it is much cheaper than a finite escape sphere (walk counts are
    deterministic for a seed)."""
    c = shapes.banana(2000, rng=0)
    f = OrientationField(c, keypoints=(c.ends[0], c.ends[1]), beta=1000.0)
    P = c.points
    sel = np.random.default_rng(0).choice(P.shape[0], 20, replace=False)
    X = P[sel] + 0.02 * c.normals[sel]
    ctr = P.mean(axis=0)
    R0 = float(np.linalg.norm(P - ctr, axis=1).max())
    alone = FieldScene([f])
    enc = FieldScene([f], enclosing=Sphere(ctr, 2 * R0))
    assert enc.wos.epsilon[-1] == pytest.approx(enc.wos.epsilon[0])  # the cloud's shell width
    far = FieldScene([f], enclosing=Sphere(ctr, 20 * R0))  # a finite escape radius, as without exact exterior
    steps = {k: s.wos.estimate(X, n_walks=128, rng=1).mean_steps.mean() for k, s in
             (("alone", alone), ("enclosing", enc), ("far", far))}
    assert steps["enclosing"] < 1.15 * steps["alone"], steps
    assert steps["far"] > 1.5 * steps["enclosing"], steps
    thin = FieldScene([f], enclosing=Sphere(ctr, 2 * R0), epsilon=1e-3 * 2 * R0)  # the old default shell
    assert thin.wos.estimate(X, n_walks=128, rng=1).mean_steps.mean() > 1.15 * steps["enclosing"]
