"""Laplacian and surface gradient against closed forms."""

import numpy as np
import pytest
import scipy.sparse as sp

import heatfields as hf
from heatfields.errors import InputError

from _shapes import fibonacci_sphere, jittered_square, random_rotation


@pytest.fixture(scope="module")
def sphere10k():
    return hf.PointCloud(fibonacci_sphere(10000))


def test_laplacian_sign_and_structure(sphere10k):
    C, M = hf.laplacian(sphere10k)
    assert isinstance(C, sp.csr_matrix)
    np.testing.assert_allclose(C.sum(axis=1), 0.0, atol=1e-9)  # constants in the kernel
    assert abs(C - C.T).max() < 1e-12
    x = sphere10k.points[:, 0]
    # int |grad x|^2 over the unit sphere = 8 pi / 3 ; C is PSD with this sign
    assert x @ (C @ x) == pytest.approx(8 * np.pi / 3, rel=2e-3)
    assert M.diagonal().sum() == pytest.approx(4 * np.pi, rel=2e-3)


def test_sphere_eigenvalues_l_l_plus_1(sphere10k):
    """First 16 eigenvalues of the unit sphere: l(l+1) with multiplicity 2l+1, within 2%."""
    S = hf.SpectralBasis(sphere10k, 16)
    expected = np.concatenate([[l * (l + 1)] * (2 * l + 1) for l in range(4)])[:16]
    assert S.eigenvalues[0] == pytest.approx(0.0, abs=1e-8)
    np.testing.assert_allclose(S.eigenvalues[1:], expected[1:], rtol=0.02)


def test_eigenvalues_scale_with_radius_and_invariant_under_rigid_motion():
    P = fibonacci_sphere(3000)
    base = hf.SpectralBasis(hf.PointCloud(P), 9).eigenvalues
    R = random_rotation(1)
    moved = hf.SpectralBasis(hf.PointCloud(2.0 * P @ R.T + [1, 2, 3]), 9).eigenvalues
    # lam ~ 1/R^2; robust_laplacian's local Delaunay tie-breaks change with the coordinates,
    # so invariance holds to discretisation noise (measured 7e-4), not to round-off
    np.testing.assert_allclose(moved[1:] * 4.0, base[1:], rtol=2e-3)


def test_gradient_of_linear_function_exact_on_plane():
    c = hf.PointCloud(jittered_square(30, jitter=0.3))
    P = c.points
    u = 2.0 * P[:, 0] - 3.0 * P[:, 1] + 0.5
    g = hf.surface_gradient_operator(c).apply(u)
    np.testing.assert_allclose(g, np.broadcast_to([2.0, -3.0, 0.0], g.shape), atol=1e-10)


def test_gradient_on_sphere_matches_tangent_projection(sphere10k):
    P = sphere10k.points
    g = hf.surface_gradient_operator(sphere10k).apply(P[:, 2])
    exact = np.array([0, 0, 1.0]) - P[:, 2:3] * P
    assert np.max(np.linalg.norm(g - exact, axis=1)) < 0.02  # O(h) curvature error, h ~ 0.018


def test_divergence_is_negative_adjoint(sphere10k):
    rng = np.random.default_rng(0)
    G = hf.surface_gradient_operator(sphere10k)
    m = hf.laplacian(sphere10k).mass
    u = rng.standard_normal(sphere10k.n_points)
    X = rng.standard_normal((sphere10k.n_points, 3))
    lhs = np.sum(m[:, None] * G.apply(u) * X)
    rhs = -np.sum(m * u * G.divergence(X, m))
    assert lhs == pytest.approx(rhs, rel=1e-10)


def test_laplacian_rejects_unknown_type():
    with pytest.raises(InputError, match="PointCloud"):
        hf.laplacian(np.zeros((10, 3)))


def test_laplacian_is_translation_invariant():
    """Regression: robust_laplacian on raw coordinates changed C by up to 55% under a 0.3 m shift
    of a 10 cm object; PointCloud.laplacian centres the points first."""
    P = 0.05 * fibonacci_sphere(3000) * np.array([2.0, 1.0, 0.8])
    L1 = hf.laplacian(hf.PointCloud(P))
    L2 = hf.laplacian(hf.PointCloud(P + [0.3, -0.2, 1.5]))
    assert abs(L1.C - L2.C).max() <= 1e-9 * abs(L1.C).max()
    assert abs(L1.M - L2.M).max() <= 1e-9 * L1.M.max()


@pytest.mark.parametrize("k", [None, 9])
def test_compiled_gradient_equals_the_numpy_assembly(k):
    """The compiled rows of the surface gradient against the numpy/scipy twin: the same sorted
    CSR pattern, entries equal up to rounding (a random sphere and a jittered square)."""
    from heatfields._numba import HAVE_NUMBA
    from heatfields.operators.gradient import _build_gradient, _gradient_numpy

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: the compiled path is the numpy one")
    for P in (fibonacci_sphere(1500) @ random_rotation(2).T, jittered_square(30)):
        c = hf.PointCloud(P)
        dist, idx = c.knn if k is None else c.query(P, k)
        a = _build_gradient(c, k).G
        b = _gradient_numpy(c.points, c.frames, idx[:, 1:], dist[:, 1:]).G
        b.sort_indices()
        np.testing.assert_array_equal(a.indptr, b.indptr)
        np.testing.assert_array_equal(a.indices, b.indices)
        np.testing.assert_allclose(a.data, b.data, rtol=1e-11, atol=1e-12 * np.abs(b.data).max())
