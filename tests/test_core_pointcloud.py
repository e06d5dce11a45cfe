"""PointCloud: spacing, normals, boundary, frames, validation."""

import numpy as np
import pytest

import heatfields as hf
from heatfields.errors import GeometryError, InputError

from _shapes import fibonacci_sphere, jittered_square, random_rotation


def test_sphere_normals_are_outward_and_accurate():
    P = fibonacci_sphere(3000)
    c = hf.PointCloud(P)
    cosang = np.einsum("ij,ij->i", c.normals, P)
    assert np.all(cosang > 0.99)  # PCA on 16 neighbours of a unit sphere: error << 1 degree


def test_normals_consistent_after_rigid_motion():
    P = fibonacci_sphere(2000)
    R, t = random_rotation(3), np.array([0.3, -1.0, 2.0])
    c = hf.PointCloud(P @ R.T + t)
    cosang = np.einsum("ij,ij->i", c.normals, (P @ R.T))
    assert np.all(cosang > 0.99)


def test_viewpoint_orients_single_view_scan():
    P = jittered_square(40)
    up = hf.PointCloud(P, viewpoint=[0, 0, 1.0]).normals
    down = hf.PointCloud(P, viewpoint=[0, 0, -1.0]).normals
    np.testing.assert_allclose(up[:, 2], 1.0, atol=1e-9)
    np.testing.assert_allclose(down[:, 2], -1.0, atol=1e-9)


def test_spacing_h_of_regular_grid():
    n = 30
    g = (np.arange(n) + 0.5) / n
    x, y = np.meshgrid(g, g)
    c = hf.PointCloud(np.c_[x.ravel(), y.ravel(), np.zeros(n * n)])
    assert c.h == pytest.approx(1.0 / n, rel=1e-9)  # every nearest neighbour is one cell away


def test_boundary_of_square_and_closed_sphere():
    c = hf.PointCloud(jittered_square(40, jitter=0.1))
    P = c.points
    edge = np.max(np.abs(P[:, :2]), axis=1) > 0.5 - 1.0 / 40
    interior = np.max(np.abs(P[:, :2]), axis=1) < 0.5 - 3.0 / 40
    assert c.boundary[edge].mean() > 0.95
    assert not c.boundary[interior].any()
    assert not hf.PointCloud(fibonacci_sphere(2000)).boundary.any()


def test_frames_orthonormal_right_handed():
    c = hf.PointCloud(fibonacci_sphere(500))
    F = c.frames
    np.testing.assert_allclose(np.einsum("nji,njk->nik", F, F), np.broadcast_to(np.eye(3), F.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-12)
    np.testing.assert_allclose(F[:, :, 2], c.normals, atol=1e-12)


@pytest.mark.parametrize(
    "points, error",
    [
        (np.array([[0, 0, np.nan]] * 40), InputError),
        (np.array([[0, 0, np.inf]] * 40), InputError),
        (np.zeros((40, 2)), InputError),
        (np.random.default_rng(0).normal(size=(10, 3)), GeometryError),  # fewer than k+1 points
        (np.c_[np.linspace(0, 1, 50), np.linspace(0, 2, 50), np.linspace(0, 3, 50)], GeometryError),  # collinear
    ],
)
def test_bad_clouds_raise(points, error):
    with pytest.raises(error):
        hf.PointCloud(points)


def test_duplicates_raise_or_merge():
    P = fibonacci_sphere(200)
    Pd = np.vstack([P, P[:5]])
    with pytest.raises(GeometryError, match="coincide"):
        hf.PointCloud(Pd)
    c = hf.PointCloud(Pd, on_duplicates="merge")
    assert c.n_points == 200
    np.testing.assert_array_equal(c.kept_index, np.arange(200))
    hf.laplacian(c)  # no assertion inside robust_laplacian


def test_index_validation():
    c = hf.PointCloud(fibonacci_sphere(100))
    with pytest.raises(InputError, match="out of range"):
        c.check_indices([0, 100])
    with pytest.raises(InputError):
        c.check_indices([-1])


def test_nearest_queries():
    P = fibonacci_sphere(500)
    c = hf.PointCloud(P)
    d, idx = c.nearest(P[[3, 7]] * 1.1)
    np.testing.assert_array_equal(idx, [3, 7])
    np.testing.assert_allclose(d, 0.1, rtol=1e-12)
