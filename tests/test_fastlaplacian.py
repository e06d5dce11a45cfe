"""The parallel local-Delaunay Laplacian (operators.fastlaplacian) against scipy's Delaunay,
robust_laplacian and the sphere's closed-form spectrum."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

import heatfields as hf
from _shapes import fibonacci_sphere, jittered_square
from heatfields.diffusion import SpectralBasis
from heatfields.errors import InputError
from heatfields.operators.fastlaplacian import fan_triangles, local_delaunay_fans, triangle_soup_laplacian
from heatfields.operators.pointcloud import pointcloud_laplacian

SPHERE_EIGS = np.array([2.0] * 3 + [6.0] * 5 + [12.0] * 7 + [20.0])  # l(l+1), l = 1..4 (first 16 nonzero)


def _random_sphere(n, seed=0):
    x = np.random.default_rng(seed).standard_normal((n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_fans_equal_scipy_delaunay_of_each_projected_neighbourhood():
    P = jittered_square(20, jitter=0.35, seed=3)  # planar: the tangent plane is exact
    cloud = hf.PointCloud(P)
    idx = cloud.query(P, 25)[1]
    fan, count = local_delaunay_fans(P, cloud.normals, idx)
    for i in range(0, P.shape[0], 7):
        nb = idx[i]
        tri = Delaunay(P[nb][:, :2]).simplices
        ref = {frozenset(nb[t]) for t in tri if 0 in t}  # nb[0] == i (self first)
        ours = {frozenset((i, int(a), int(b))) for a, b in fan[i, : count[i]]}
        assert ours == ref, i


def test_compiled_fans_equal_python_twin():
    P = fibonacci_sphere(300)
    cloud = hf.PointCloud(P)
    idx = cloud.query(P, 20)[1]
    from heatfields.operators.fastlaplacian import fans_kernel

    py = getattr(fans_kernel, "py_func", fans_kernel)
    f1, c1 = local_delaunay_fans(P, cloud.normals, idx)
    f2, c2 = py(P, cloud.normals, idx, np.arange(P.shape[0]))
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_array_equal(f1, f2)


def test_flat_grid_soup_gives_exact_planar_laplacian():
    # on a regular planar grid every fan is found by all 3 vertices: C is the cotan Laplacian
    # of a planar triangulation, so C x = 0 for linear x away from the border, M sums to the area
    g = np.arange(12) * 1.0
    x, y = np.meshgrid(g, g, indexing="ij")
    P = np.c_[x.ravel() + 0.01 * (y.ravel() % 2), y.ravel(), np.zeros(x.size)]
    cloud = hf.PointCloud(P)
    T = fan_triangles(P, cloud.normals, cloud.query(P, 12)[1])
    C, m = triangle_soup_laplacian(P, T, mollify_factor=0.0)
    assert abs(C - C.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(C.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    inner = (x.ravel() > 1) & (x.ravel() < 10) & (y.ravel() > 1) & (y.ravel() < 10)
    for f in (P[:, 0], P[:, 1]):
        np.testing.assert_allclose((C @ f)[inner], 0.0, atol=1e-9)
    # the grid's convex hull has area (11.01 - 0) * 11 up to the one sheared border column
    assert m.sum() == pytest.approx(11.0 * 11.0, rel=0.01)


def test_fast_matches_robust_spectrum_on_sphere_within_1_percent():
    cloud = hf.PointCloud(fibonacci_sphere(3000))
    er = SpectralBasis(pointcloud_laplacian(cloud, method="robust"), 17).eigenvalues[1:]
    ef = SpectralBasis(pointcloud_laplacian(cloud, method="fast"), 17).eigenvalues[1:]
    assert np.max(np.abs(ef / er - 1)) < 0.01
    assert np.max(np.abs(ef / SPHERE_EIGS - 1)) < 0.01
    Lr = pointcloud_laplacian(cloud, method="robust")
    Lf = pointcloud_laplacian(cloud, method="fast")
    assert Lf.mass.sum() == pytest.approx(4 * np.pi, rel=2e-3)
    rel = np.sqrt(((Lr.C - Lf.C).power(2)).sum() / Lr.C.power(2).sum())
    assert rel < 0.02


def test_fast_spectrum_on_randomly_sampled_sphere():
    # measured: fast 0.4% mean / 1.4% max off l(l+1); robust_laplacian 5.3% / 6.4% (4k points)
    cloud = hf.PointCloud(_random_sphere(3000))
    ef = SpectralBasis(pointcloud_laplacian(cloud, method="fast"), 17).eigenvalues[1:]
    assert np.mean(np.abs(ef / SPHERE_EIGS - 1)) < 0.01
    assert np.max(np.abs(ef / SPHERE_EIGS - 1)) < 0.025


def test_fast_laplacian_is_psd_symmetric_and_cached():
    cloud = hf.PointCloud(_random_sphere(800, seed=2))
    L = hf.laplacian(cloud, method="fast")
    assert L is hf.laplacian(cloud, method="fast")
    assert L is not hf.laplacian(cloud)
    assert abs(L.C - L.C.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(L.C.sum(axis=1)).ravel(), 0.0, atol=1e-10)
    assert np.all(L.mass > 0)
    lam = np.linalg.eigvalsh(L.C.toarray())
    assert lam[0] > -1e-9 * lam[-1]


def test_fast_laplacian_is_translation_and_rotation_invariant():
    from _shapes import random_rotation

    P = _random_sphere(600, seed=4)
    R = random_rotation(1)
    L1 = hf.laplacian(hf.PointCloud(P), method="fast")
    L2 = hf.laplacian(hf.PointCloud(P @ R.T + [3.0, -2.0, 5.0]), method="fast")
    assert abs(L1.C - L2.C).max() < 1e-8 * abs(L1.C).max()
    np.testing.assert_allclose(L1.mass, L2.mass, rtol=1e-8)


def test_unknown_method_raises():
    with pytest.raises(InputError, match="method"):
        hf.laplacian(hf.PointCloud(fibonacci_sphere(100)), method="fastest")


def test_face_gradient_divergence_is_adjoint_of_the_fast_laplacian():
    from heatfields.operators.fastlaplacian import FaceGradient

    cloud = hf.PointCloud(_random_sphere(1500, seed=5))
    T = fan_triangles(cloud.points, cloud.normals, cloud.query(cloud.points, 31)[1])
    C, m = triangle_soup_laplacian(cloud.points, T, mollify_factor=0.0)
    fg = FaceGradient(cloud.points, T)
    GtWG = fg.G.T @ (fg.G.multiply(np.tile(fg.weight, 3)[:, None])).tocsr()
    assert abs(GtWG - C).max() < 1e-10 * abs(C).max()
    # gradients of linear functions are exact on every face: grad x = e_x minus its normal part
    g = fg.apply(cloud.points[:, 0])
    nrm = np.cross(cloud.points[T[:, 1]] - cloud.points[T[:, 0]], cloud.points[T[:, 2]] - cloud.points[T[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    expect = np.array([1.0, 0.0, 0.0]) - nrm[:, :1] * nrm
    np.testing.assert_allclose(g, expect, atol=1e-9)


@pytest.mark.parametrize("mollify", [1e-5, 0.0, 1e-2])
def test_compiled_soup_assembly_equals_the_scipy_assembly(mollify):
    """The compiled assembly of the triangle soup (direct CSR) against the numpy/scipy twin:
    the same canonical pattern, mass and entries equal up to rounding (the order of summing
    duplicates, the mean edge length of the mollification); with repeated faces, a zero-area face and an unused point."""
    from heatfields._numba import HAVE_NUMBA
    from heatfields.operators.fastlaplacian import _triangle_soup_laplacian_numpy

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: the compiled path is the numpy one")
    P = _random_sphere(500, seed=4)
    cloud = hf.PointCloud(P)
    T = fan_triangles(P, cloud.normals, cloud.query(P, 31)[1])
    T = np.vstack([T, T[:7], [[2, 3, 4]]])  # duplicate faces
    if mollify == 0.0:  # a zero-area face (mollified, it would get cotangents ~1/delta: rounding x 1e6)
        T = np.vstack([T, [[0, 1, 1]]])
    Pu = np.vstack([P, [[3.0, 3.0, 3.0]]])  # a point in no face: its diagonal entry is stored (0)
    C1, m1 = triangle_soup_laplacian(Pu, T, mollify)
    C0, m0 = _triangle_soup_laplacian_numpy(Pu, T, mollify)
    C0.sort_indices()
    np.testing.assert_array_equal(C1.indptr, C0.indptr)
    np.testing.assert_array_equal(C1.indices, C0.indices)
    np.testing.assert_allclose(C1.data, C0.data, rtol=1e-12, atol=1e-12 * np.abs(C0.data).max())
    np.testing.assert_allclose(m1, m0, rtol=1e-13)
    np.testing.assert_allclose(C1 @ np.ones(Pu.shape[0]), 0.0, atol=1e-12 * np.abs(C0.data).max())
