"""PC-HEDAC on point clouds (thesis Sec. 4.3): diffusion, footprint, gradient, incremental step."""

import math

import numpy as np

import heatfields as hf
import pytest
import scipy.linalg as sla

from heatfields.diffusion.spectral import SpectralBasis
from heatfields.ergodic.metrics import normalized_ergodicity
from heatfields.ergodic.surface import (
    SurfaceErgodicController,
    SurfaceIndex,
    fit_tangent_plane,
    gaussian_footprint,
    polynomial_gradient,
    tangent_coordinates,
)
from heatfields.ergodic.surface._kernels import _wls_gradient
from heatfields.ergodic.surface._numpy_path import _poly_design
from heatfields.errors import HeatfieldsError, InputError
from heatfields.geometry import PointCloud, shapes

from _shapes import fibonacci_sphere, jittered_square


@pytest.fixture(scope="module")
def patch():
    """A bumpy jittered square patch (no symmetry) with its Laplacian basis."""
    P = jittered_square(24, size=0.1, jitter=0.3, seed=3)
    P[:, 2] = 0.006 * np.sin(40 * P[:, 0]) * np.cos(25 * P[:, 1]) + 0.004 * P[:, 0] / 0.1
    cloud = PointCloud(P)
    basis = SpectralBasis(hf.laplacian(cloud), 80)
    q = np.exp(-np.sum((P[:, :2] - [0.025, -0.02]) ** 2, axis=1) / (2 * 0.015**2))
    q += 0.7 * np.exp(-np.sum((P[:, :2] - [-0.03, 0.03]) ** 2, axis=1) / (2 * 0.01**2))
    return cloud, basis, q


def test_footprint_has_gaussian_values_at_known_distances():
    r = 0.004
    k = gaussian_footprint([0.0, r, 2 * r, 0.5 * r], r / math.sqrt(2))
    np.testing.assert_allclose(k, [1.0, math.exp(-1), math.exp(-4), math.exp(-0.25)], rtol=1e-14)


def test_controller_footprint_is_the_gaussian_of_the_euclidean_distance(patch):
    """After one step the coverage is exp(-d^2 / r^2) on the footprint points and 0 elsewhere
    (not a flat disk: the public reference squared an already squared distance)."""
    cloud, basis, q = patch
    c = SurfaceErgodicController(cloud, q, basis=basis, footprint_sigma=0.006 / math.sqrt(2), start=100)
    x0 = c.position
    nb = c.agent.neighbors[: c.footprint_neighbors]
    c.step()
    d = np.linalg.norm(cloud.points - x0, axis=1)
    expect = np.zeros(cloud.n_points)
    expect[nb] = np.exp(-(d[nb] ** 2) / 0.006**2)
    np.testing.assert_allclose(c.coverage, expect, rtol=1e-12, atol=1e-15)
    # the footprint is the K_f nearest points, and it is far from flat across them
    assert set(nb) == set(np.argsort(d)[: c.footprint_neighbors])
    assert expect[nb].max() > 0.9 and expect[nb].min() < 0.2


def test_spectral_field_equals_dense_exponential_on_a_small_cloud():
    """With (almost) the full basis, Phi exp(-lam tau) Phi^T M s equals expm(-tau M^-1 C) s."""
    P = jittered_square(11, size=0.05, jitter=0.25, seed=1)
    P[:, 2] = 0.003 * np.sin(60 * P[:, 1])
    cloud = PointCloud(P)
    L = hf.laplacian(cloud)
    N = cloud.n_points
    basis = SpectralBasis(L, N - 2)
    q = np.linspace(0.1, 1.0, N)
    beta = 30.0
    c = SurfaceErgodicController(cloud, q, basis=basis, beta=beta, n_neighbors=16, footprint_sigma=0.004 / math.sqrt(2))
    m = L.mass
    A = L.C.toarray() / m[:, None]  # -Delta = M^-1 C
    heat = sla.expm(-c.tau * A) @ c.source
    far = sla.expm(-c.far_time * c.tau * A) @ c.source
    # the two omitted modes are damped by exp(-lam tau) < 1e-12 here (checked)
    assert math.exp(-basis.eigenvalues[-1] * c.tau) < 1e-12
    np.testing.assert_allclose(c.field(), heat + c.far_field * far, rtol=0, atol=1e-10 * np.abs(heat).max())
    pure = SurfaceErgodicController(cloud, q, basis=basis, beta=beta, n_neighbors=16, footprint_sigma=0.004 / math.sqrt(2),
                                    far_field=0.0)
    np.testing.assert_allclose(pure.field(), heat, rtol=0, atol=1e-10 * np.abs(heat).max())


def test_polynomial_gradient_is_exact_for_a_cubic():
    rng = np.random.default_rng(0)
    xi = rng.uniform(-0.01, 0.01, (30, 2))
    coef = rng.normal(size=10)
    u = _poly_design(xi / 0.01) @ coef
    # d/dxi at the origin of sum coef_k m_k(xi / 0.01) is (coef[1], coef[2]) / 0.01
    xi_c = xi - xi.mean(axis=0)  # centred so the origin is inside the neighbourhood
    u_c = _poly_design(xi_c / 0.01) @ coef
    np.testing.assert_allclose(polynomial_gradient(xi_c, u_c), coef[1:3] / 0.01, rtol=1e-9)
    # the compiled fit gives the same as the numpy one (different solvers)
    G, rhs = np.empty((10, 10)), np.empty(10)
    g = _wls_gradient(np.ascontiguousarray(xi_c[:, 0]), np.ascontiguousarray(xi_c[:, 1]), u_c, 30, G, rhs)
    np.testing.assert_allclose(g, coef[1:3] / 0.01, rtol=1e-8)
    assert u.shape == (30,)


def test_polynomial_gradient_matches_analytic_surface_gradient_on_a_sphere_patch():
    """f(x) = a.x + (b.x)^2 on a sphere; surface gradient = (I - n n^T) grad f."""
    R = 0.05
    P = fibonacci_sphere(20000, radius=R)
    cloud = PointCloud(P, normals=P / R)
    a = np.array([0.3, -1.0, 0.5])
    b = np.array([0.2, 0.4, -0.1]) * 30
    f = P @ a + (P @ b) ** 2
    rng = np.random.default_rng(1)
    errs = []
    for i in rng.integers(0, P.shape[0], 12):
        x = P[i]
        _, nb = cloud.query(x, 32)
        V = P[nb[0]]
        xr, n = fit_tangent_plane(V, reference_normal=x / R)
        x_par, xi, T = tangent_coordinates(x, V, xr, n)
        g2 = polynomial_gradient(xi, f[nb[0]])
        g = T @ g2
        nrm = x / R
        grad = a + 2 * (x @ b) * b
        g_true = grad - (grad @ nrm) * nrm
        errs.append(np.linalg.norm(g - g_true) / np.linalg.norm(g_true))
        assert abs(np.dot(g, n)) < 1e-12 * np.linalg.norm(g)  # tangent by construction (Eq. 4.30)
    # the chart (normal projection onto the fitted plane) and the sagitta of the curved patch
    # bias the gradient at the second order in (patch radius / R) ~ 1e-2
    assert max(errs) < 0.02, errs


def test_incremental_step_equals_full_recomputation(patch):
    """Coefficients, field and trajectory of the incremental step equal the naive full
    spectral step to 1e-10 (same dynamics), including after a target replacement."""
    cloud, basis, q = patch
    kw = dict(basis=basis, start=50)
    inc = SurfaceErgodicController(cloud, q, **kw)
    nai = SurfaceErgodicController(cloud, q, method="naive", **kw)
    r1 = inc.run(150)
    r2 = nai.run(150)
    full = basis.project(inc.target * np.exp(-inc.coverage))
    np.testing.assert_allclose(inc.coefficients, full, rtol=0, atol=1e-10 * np.abs(full).max())
    np.testing.assert_allclose(inc.field(), basis.diffuse(inc.source, inc.tau), rtol=0, atol=1e-10)
    np.testing.assert_allclose(r1.positions, r2.positions, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r1.gradients, r2.gradients, rtol=1e-8, atol=1e-10)
    q2 = np.roll(q, 57)
    inc.set_target(q2)
    nai.set_target(q2)
    r1 = inc.run(100)
    r2 = nai.run(100)
    np.testing.assert_allclose(r1.positions, r2.positions, rtol=0, atol=1e-10)
    np.testing.assert_allclose(inc.coverage, nai.coverage, rtol=1e-10, atol=1e-12)
    full = basis.project(inc.target * np.exp(-inc.coverage))
    np.testing.assert_allclose(inc.coefficients, full, rtol=0, atol=1e-10 * np.abs(full).max())


def test_coefficients_stay_exact_while_the_source_decays(patch):
    """The source shrinks by orders of magnitude; the running sum is resynchronised so the
    coefficients stay relatively exact (a plain running sum would be all round-off)."""
    cloud, basis, q = patch
    c = SurfaceErgodicController(cloud, q, basis=basis, coverage_rate=3.0, start=300)
    c.run(3000)
    full = basis.project(c.target * np.exp(-c.coverage))
    assert np.abs(full).max() < 1e-3 * np.abs(basis.project(c.target)).max()  # really decayed
    np.testing.assert_allclose(c.coefficients, full, rtol=0, atol=1e-9 * np.abs(full).max())
    assert c.resync_count >= 1


def test_compiled_step_matches_numpy_reference(patch):
    cloud, basis, q = patch
    a = SurfaceErgodicController(cloud, q, basis=basis, start=10)
    b = SurfaceErgodicController(cloud, q, basis=basis, start=10, method="numpy")
    ra, rb = a.run(40, metric_every=10), b.run(40, metric_every=10)
    # different least-squares solvers (Cholesky of normal equations vs lstsq): ~1e-13 per
    # step, amplified by the closed loop over 40 steps
    np.testing.assert_allclose(ra.positions, rb.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.coverage, b.coverage, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(ra.metric, rb.metric, rtol=1e-7)


def test_metric_equals_library_metric_and_step_equals_run(patch):
    cloud, basis, q = patch
    c = SurfaceErgodicController(cloud, q, basis=basis, start=5)
    r = c.run(60, metric_every=20)
    assert r.metric.shape == (3,) and list(r.metric_steps) == [20, 40, 60]
    assert c.metric() == pytest.approx(normalized_ergodicity(q, c.coverage, basis.mass), rel=1e-12)
    assert r.metric[-1] == pytest.approx(c.metric(), rel=1e-12)
    d = SurfaceErgodicController(cloud, q, basis=basis, start=5)
    pos = np.array([d.step() for _ in range(60)])
    np.testing.assert_allclose(pos, r.positions, rtol=0, atol=1e-12)


def test_replace_coverage_and_orientation(patch):
    cloud, basis, q = patch
    c = SurfaceErgodicController(cloud, q, basis=basis)
    c.run(20)
    p = np.zeros(cloud.n_points)
    p[: cloud.n_points // 2] = 5.0  # a camera says half the patch is clean
    c.set_coverage(p)
    np.testing.assert_allclose(c.source, c.target * np.exp(-p))
    np.testing.assert_allclose(c.coefficients, basis.project(c.source), atol=1e-14)
    R = c.orientation()
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], c.normal)
    _, i = cloud.nearest(c.position)
    assert np.dot(c.normal, cloud.normals[i[0]]) > 0.9  # the orientation target is the normal


def test_voxel_index_knn_is_exact():
    P = jittered_square(30, size=0.1, jitter=0.3, seed=5)
    P[:, 2] = 0.01 * np.sin(30 * P[:, 0])
    cloud = PointCloud(P)
    rng = np.random.default_rng(2)
    for k in (12, 40, 150):
        ix = SurfaceIndex(P, k, tree=cloud.tree)
        for x in np.vstack([P[rng.integers(0, len(P), 20)] + rng.normal(0, 0.002, (20, 3)),
                            [[0.2, 0.2, 0.1], [-0.08, 0.0, 0.0]]]):  # also far outside the grid
            idx, d = ix.query(x)
            dd, ii = cloud.tree.query(x[None], k=k)
            np.testing.assert_allclose(d, np.ravel(dd), rtol=1e-12)
            assert set(idx) == set(np.ravel(ii))


def test_coverage_metric_decreases_on_the_plate(shared_data):
    """The real plate scan (down-sampled to 3 mm), its hand-drawn target from the red channel."""
    from heatfields.geometry import load, target_weights
    from heatfields.geometry.noise import voxel_downsample

    plate = voxel_downsample(load(shared_data / "plate_shapes.ply"), 0.003)
    q = (target_weights(plate) > 0.5).astype(float)
    c = SurfaceErgodicController(plate, q, n_eigs=150)
    m0 = c.metric()
    r = c.run(1500, metric_every=300)
    assert r.metric[0] < 0.9 * m0 and r.metric[1] < r.metric[0], (m0, r.metric)
    assert r.metric[-1] < 0.7 * m0, (m0, r.metric)


def test_agent_stays_on_the_sampled_surface_of_the_open_bunny_scan(shared_data):
    """Started on the open boundary moving fast outwards, the agent never leaves its
    neighbours' tangent hull (largest angular gap <= pi, recomputed here with the cloud's own
    frames) and stays within two local spacings of the nearest point; the guard did act."""
    from heatfields.ergodic.surface import largest_angular_gap
    from heatfields.geometry import load, target_weights
    from heatfields.geometry.noise import voxel_downsample

    bunny = voxel_downsample(load(shared_data / "bun270_X.ply"), 0.003)
    n_comp, lab = bunny.components
    bunny = bunny.subset(np.flatnonzero(lab == np.argmax(np.bincount(lab))))
    q = target_weights(bunny) + 0.02
    start = int(np.flatnonzero(bunny.boundary)[0])
    out = bunny.points[start] - bunny.points[bunny.knn[1][start]].mean(axis=0)
    c = SurfaceErgodicController(bunny, q, n_eigs=60, start=start, source="residual")
    c.agent.v[:] = 3 * c.agent.max_speed * out / np.linalg.norm(out)
    r = c.run(3000)
    assert np.all(np.isfinite(r.positions))
    assert r.guard_count > 0  # the boundary was met and handled
    nn = bunny.tree.query(bunny.points, k=2)[0][:, 1]
    d, idx = bunny.tree.query(r.positions, k=32)
    local = nn[idx].mean(axis=1)
    # the hole leash (2 local spacings); 15%: the kernel averages over the neighbours of the
    # agent before its projection, this over those of the final position
    assert np.all(d[:, 0] <= 2.0 * local * 1.15), (d[:, 0] / local).max()
    gaps = []
    for x, nb in zip(r.positions[::5], idx[::5]):
        F = bunny.frames[nb[0]]
        gaps.append(largest_angular_gap((bunny.points[nb] - x) @ F[:, :2])[0])
    # the guard keeps the projected agent on the hull (gap <= pi); this frame is the nearest
    # point's, not the agent's fitted plane, hence a small tolerance
    assert max(gaps) < np.pi + 0.3, max(gaps)


def test_bad_inputs_raise_clear_errors(patch):
    cloud, basis, q = patch
    N = cloud.n_points
    with pytest.raises(InputError, match="zero everywhere"):
        SurfaceErgodicController(cloud, np.zeros(N), basis=basis)
    with pytest.raises(InputError, match="negative"):
        SurfaceErgodicController(cloud, -np.ones(N), basis=basis)
    bad = q.copy()
    bad[3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        SurfaceErgodicController(cloud, bad, basis=basis)
    col = np.zeros((N, 3))
    col[0, 0] = np.nan
    with pytest.raises(HeatfieldsError, match="NaN"):
        PointCloud(cloud.points, colors=col)
    with pytest.raises(InputError, match="from the nearest cloud point"):
        SurfaceErgodicController(cloud, q, basis=basis, start=[0.0, 0.0, 1.0])
    with pytest.raises(InputError, match="at most"):
        SurfaceErgodicController(cloud, q, n_eigs=N)
    with pytest.raises(InputError, match="shape"):
        SurfaceErgodicController(cloud, q[:-1], basis=basis)
    with pytest.raises(InputError):
        SurfaceErgodicController(cloud, q, basis=basis, n_neighbors=5)
    c = SurfaceErgodicController(cloud, q, basis=basis)
    with pytest.raises(InputError):
        c.set_coverage(-np.ones(N))
    with pytest.raises(InputError):
        c.set_target(np.zeros(N))


def test_procedural_plate_x_target_is_covered():
    """No data needed: the procedural plate with an X target. The agent reaches and covers the
    X, so the metric drops (later it rises again as the saturating source q exp(-p) leaves the
    agent tracing the edges of the covered band; see docs/tactile.md)."""
    plate = shapes.plate(1500, target="x")
    c = SurfaceErgodicController(plate, plate.target, n_eigs=100)
    m0 = c.metric()
    r = c.run(500, metric_every=250)
    assert r.metric[0] < 0.7 * m0, (m0, r.metric)
