"""Heat solver, spectral basis, heat kernel, geodesics: closed forms and references."""

import numpy as np
import pytest
import scipy.linalg

import heatfields as hf
from heatfields.errors import InputError

from _shapes import fibonacci_sphere, jittered_square


@pytest.fixture(scope="module")
def small_cloud():
    return hf.PointCloud(fibonacci_sphere(400))


def test_backward_euler_matches_dense_solve(small_cloud):
    L = hf.laplacian(small_cloud)
    C, M = L.C.toarray(), L.M.toarray()
    tau = 0.05
    rng = np.random.default_rng(0)
    u0 = rng.standard_normal((small_cloud.n_points, 3))
    ref = np.linalg.solve(M + tau * C, M @ u0)
    from heatfields.diffusion.factor import qdldl_available

    for backend in ("cholespy", "superlu") + (("qdldl",) if qdldl_available() else ()):
        out = hf.HeatSolver(L, tau, backend=backend).solve(u0)
        np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-12)


def test_heat_solver_conserves_mass_and_substeps_converge(small_cloud):
    L = hf.laplacian(small_cloud)
    u0 = np.zeros(small_cloud.n_points)
    u0[0] = 1.0
    m = L.mass
    tau = 0.1
    exact = scipy.linalg.expm(-tau * np.diag(1 / m) @ L.C.toarray()) @ u0
    errs = []
    for n in (1, 4, 16):
        u = hf.HeatSolver(L, tau, n_steps=n).solve(u0)
        assert np.sum(m * u) == pytest.approx(np.sum(m * u0), rel=1e-10)  # Neumann: heat is conserved
        errs.append(np.max(np.abs(u - exact)))
    assert errs[0] > errs[1] > errs[2]  # backward Euler is first order: error ~ 1/n
    assert errs[2] < errs[0] / 8  # 16x the steps: error down by (about) 16x, at least 8x


def test_diffusion_time_and_beta(small_cloud):
    assert hf.diffusion_time(small_cloud, 3.0) == pytest.approx(3.0 * small_cloud.h**2)
    s = hf.HeatSolver(small_cloud, beta=3.0)
    assert s.tau == pytest.approx(3.0 * small_cloud.h**2)
    with pytest.raises(InputError):
        hf.HeatSolver(small_cloud, tau=0.0)
    with pytest.raises(InputError):
        hf.HeatSolver(small_cloud, tau=-1.0)
    with pytest.raises(InputError):
        hf.HeatSolver(small_cloud, tau=1.0, beta=1.0)
    with pytest.raises(InputError):
        s.solve(np.zeros(3))


def test_spectral_basis_m_orthonormal_and_dense_exponential(small_cloud):
    L = hf.laplacian(small_cloud)
    S = hf.SpectralBasis(L, small_cloud.n_points - 2)
    m = S.mass
    G = S.eigenvectors.T @ (m[:, None] * S.eigenvectors)
    np.testing.assert_allclose(G, np.eye(S.k), atol=1e-9)
    # with (almost) the full basis, spectral diffusion equals the dense matrix exponential of -M^-1 C
    tau = 0.02
    u0 = np.exp(-np.sum((small_cloud.points - [0, 0, 1]) ** 2, axis=1) / 0.2)
    exact = scipy.linalg.expm(-tau * np.diag(1 / m) @ L.C.toarray()) @ u0
    np.testing.assert_allclose(S.diffuse(u0, tau), exact, atol=5e-6 * np.abs(exact).max())


def test_heat_kernel_on_flat_patch_is_gaussian():
    """Eq. 2.18 on a square patch, far from the boundary: K = exp(-r^2/4t) / (4 pi t).

    The grid is jittered: on a perfectly regular grid every quad is co-circular and the
    point-cloud Laplacian's tufted triangulation double-counts area (measured: 29% too much).
    """
    c = hf.PointCloud(jittered_square(70, jitter=0.25))
    S = hf.SpectralBasis(c, 300)
    centre = int(c.nearest([0.0, 0.0, 0.0])[1][0])
    tau = 0.004  # sigma = sqrt(2 tau) ~ 0.09: well inside the unit square, resolved by 300 modes
    K = S.heat_kernel(tau, rows=[centre])[0]
    r2 = np.sum((c.points - c.points[centre]) ** 2, axis=1)
    g = np.exp(-r2 / (4 * tau)) / (4 * np.pi * tau)
    near = r2 < (3 * np.sqrt(2 * tau)) ** 2
    np.testing.assert_allclose(K[near], g[near], atol=0.03 * g.max())


def test_varadhan_distance_short_time():
    c = hf.PointCloud(jittered_square(70, jitter=0.25))
    S = hf.SpectralBasis(c, 300)
    centre = int(c.nearest([0.0, 0.0, 0.0])[1][0])
    d = S.varadhan_distance(0.004, [centre])[0]
    r = np.linalg.norm(c.points - c.points[centre], axis=1)
    ring = (r > 0.05) & (r < 0.15)
    np.testing.assert_allclose(d[ring], r[ring], rtol=0.1)


def test_spectral_rejects_too_many_pairs(small_cloud):
    with pytest.raises(InputError, match="at most"):
        hf.SpectralBasis(small_cloud, small_cloud.n_points)


def _great_circle_error(d, P, src):
    true = np.arccos(np.clip(P @ P[src], -1, 1))
    mask = true > 0.05
    return float(np.mean(np.abs(d[mask] - true[mask]) / true[mask]))


def test_heat_geodesics_on_sphere_within_3_percent_points_scheme():
    P = fibonacci_sphere(10000)
    solver = hf.GeodesicSolver(hf.PointCloud(P), scheme="points")
    for src in (0, 4321):
        assert _great_circle_error(solver.distance([src]), P, src) < 0.03


def test_face_scheme_geodesics_as_accurate_as_potpourri3d():
    """Measured (10k Fibonacci sphere): faces 1.47/1.05/1.03%, potpourri3d 1.45/1.06/1.05%,
    the points scheme 2.6-2.7%."""
    import potpourri3d as pp3d

    P = fibonacci_sphere(10000)
    solver = hf.GeodesicSolver(hf.PointCloud(P))
    ref = pp3d.PointCloudHeatSolver(P)
    for src in (0, 4321, 7777):
        ours = _great_circle_error(solver.distance([src]), P, src)
        theirs = _great_circle_error(np.asarray(ref.compute_distance(src)), P, src)
        assert ours < 0.016
        assert ours < 1.05 * theirs


def test_face_scheme_default_time_step_is_mean_edge_squared():
    c = hf.PointCloud(fibonacci_sphere(2000))
    g = hf.GeodesicSolver(c)
    from heatfields.operators.fastlaplacian import pointcloud_fans

    T = pointcloud_fans(c)
    P = c.points
    e = np.concatenate([np.linalg.norm(P[T[:, a]] - P[T[:, b]], axis=1) for a, b in ((0, 1), (1, 2), (2, 0))])
    assert g.t == pytest.approx(np.mean(e) ** 2, rel=1e-12)
    with pytest.raises(InputError, match="scheme"):
        hf.GeodesicSolver(c, scheme="edges")


def test_geodesics_agree_with_potpourri3d():
    import potpourri3d as pp3d

    P = fibonacci_sphere(4000)
    ours = hf.geodesic_distance(hf.PointCloud(P), [10])
    ref = pp3d.PointCloudHeatSolver(P).compute_distance(10)
    mask = ref > 0.05
    assert np.mean(np.abs(ours[mask] - ref[mask]) / ref[mask]) < 0.04


def test_parallel_transport_on_plane_is_constant():
    c = hf.PointCloud(jittered_square(30, jitter=0.2))
    v = hf.transport_tangent_vectors(c, [100], [[1.0, 1.0, 0.0]])
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(v, np.broadcast_to([2**-0.5, 2**-0.5, 0.0], v.shape), atol=1e-6)


def test_parallel_transport_on_sphere_along_meridians():
    """From the north pole, e_x transported along meridians is cos(phi) e_theta - sin(phi) e_phi."""
    P = np.vstack([[0.0, 0.0, 1.0], fibonacci_sphere(4000)[5:]])
    c = hf.PointCloud(P)
    v = hf.transport_tangent_vectors(c, [0], [[1.0, 0.0, 0.0]])
    th = np.arccos(np.clip(P[:, 2], -1, 1))
    ph = np.arctan2(P[:, 1], P[:, 0])
    e_th = np.c_[np.cos(th) * np.cos(ph), np.cos(th) * np.sin(ph), -np.sin(th)]
    e_ph = np.c_[-np.sin(ph), np.cos(ph), np.zeros_like(ph)]
    expected = np.cos(ph)[:, None] * e_th - np.sin(ph)[:, None] * e_ph
    band = (th > 0.2) & (th < 2.5)  # away from the source and its antipode (a singular point)
    vn = v[band] / np.linalg.norm(v[band], axis=1, keepdims=True)
    cos_err = np.einsum("ij,ij->i", vn, expected[band])
    assert np.median(cos_err) > np.cos(np.radians(2.0))
    assert np.min(cos_err) > np.cos(np.radians(10.0))
    assert np.max(np.abs(np.einsum("ij,ij->i", v, c.normals))) < 1e-12


def test_qdldl_backend_solves_like_superlu_and_rejects_singular_matrices(small_cloud):
    """The online path's factorisation (QDLDL): one and several right-hand sides agree with
    SuperLU, and an indefinite matrix (a negative shift past the smallest eigenvalue) raises."""
    from heatfields.diffusion.factor import SPDFactor, qdldl_available
    from heatfields.errors import SolverError

    if not qdldl_available():
        pytest.skip("qdldl not installed")
    L = hf.laplacian(small_cloud)
    A = (L.M + 0.05 * L.C).tocsr()
    b = np.random.default_rng(1).standard_normal((small_cloud.n_points, 3))
    q, s = SPDFactor(A, backend="qdldl"), SPDFactor(A, backend="superlu")
    np.testing.assert_allclose(q.solve(b), s.solve(b), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(q.solve(b[:, 1]), s.solve(b[:, 1]), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(A @ q.solve(b), b, rtol=1e-9, atol=1e-11)
    with pytest.raises(SolverError, match="qdldl"):
        SPDFactor((L.C - 0.01 * L.M).tocsr(), backend="qdldl")
