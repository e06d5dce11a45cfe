"""Regular grids, their Neumann finite-volume Laplacian, and grid diffusion (Eq. 2.28, 3.1-3.3)."""

from __future__ import annotations

import numpy as np

import heatfields as hf
import pytest
from scipy.interpolate import RegularGridInterpolator

from heatfields.diffusion.grid import ExplicitDiffusion, ScreenedPoisson, max_stable_dt
from heatfields.errors import InputError, StabilityError
from heatfields.geometry.grid import Grid


# ----------------------------------------------------------------------------- grid basics
def test_grid_coordinates_roundtrip_and_contains():
    g = Grid((4, 5, 6), 0.5, origin=(1.0, -2.0, 0.25))
    c = g.cell_centers()
    assert c.shape == (120, 3)
    np.testing.assert_allclose(c[0], [1.25, -1.75, 0.5])
    np.testing.assert_allclose(g.upper, [3.0, 0.5, 3.25])
    idx = g.world_to_index(c)
    np.testing.assert_allclose(idx, np.round(idx), atol=1e-12)  # centres sit on integer indices
    np.testing.assert_allclose(g.index_to_world(idx), c, atol=1e-12)
    # C-order flattening: cell (i, j, k) is row i*30 + j*6 + k
    np.testing.assert_allclose(c[1 * 30 + 2 * 6 + 3], g.index_to_world([1, 2, 3]))
    assert g.contains([[1.0, -2.0, 0.25], [3.0, 0.5, 3.25]]).all()  # closed box
    assert not g.contains([3.01, 0.0, 1.0])
    np.testing.assert_array_equal(g.cell_index([[1.1, -1.9, 0.3], [10, 10, 10]]), [[0, 0, 0], [3, 4, 5]])
    with pytest.raises(InputError, match="outside the grid"):
        g.cell_index([10.0, 0.0, 0.0], clip=False)


def test_grid_rejects_bad_input():
    with pytest.raises(InputError):
        Grid((4,), 1.0)
    with pytest.raises(InputError):
        Grid((4, 0), 1.0)
    with pytest.raises(InputError):
        Grid((4, 4), -1.0)
    with pytest.raises(InputError, match="NaN"):
        Grid((4, 4), 1.0, origin=(0.0, np.nan))
    g = Grid((4, 4), 1.0)
    with pytest.raises(InputError, match=r"\(\.\.\., 2\)"):
        g.interpolate(np.zeros((4, 4)), np.zeros((3, 3)))
    with pytest.raises(InputError, match="shape"):
        g.interpolate(np.zeros((5, 4)), np.zeros((3, 2)))


def test_from_bounds():
    g = Grid.from_bounds([0.3, -0.25, 0.05], [0.8, 0.25, 0.55], 0.01)
    assert g.shape == (50, 50, 50)
    np.testing.assert_allclose(g.upper, [0.8, 0.25, 0.55])


# ----------------------------------------------------------------------------- Laplacian
@pytest.mark.parametrize("shape", [(7, 5), (4, 3, 5)])
def test_laplacian_neumann_properties(shape):
    dx = 0.3
    g = Grid(shape, dx)
    L = hf.laplacian(g)
    C, M = L
    d = len(shape)
    assert L.kind == f"grid{d}d" and L.h == dx
    Cd = C.toarray()
    np.testing.assert_allclose(Cd, Cd.T, atol=0)
    np.testing.assert_allclose(Cd.sum(axis=1), 0.0, atol=1e-12)  # constants in the kernel
    ev = np.linalg.eigvalsh(Cd)
    assert ev.min() > -1e-12  # positive semi-definite
    assert np.sum(np.abs(ev) < 1e-10) == 1  # connected grid: one zero mode only
    np.testing.assert_allclose(M.diagonal(), dx**d)
    # -M^{-1} C is the finite-volume stencil used by the explicit stepper
    rng = np.random.default_rng(1)
    u = rng.standard_normal(shape)
    step = ExplicitDiffusion(g, alpha=1.0)
    np.testing.assert_allclose(L.apply(u.ravel()).reshape(shape), step.rate(u), atol=1e-12)


def test_laplacian_eigenvalues_are_dct_closed_form():
    """Cell-centred Neumann cosines are exact eigenvectors with 4 sin^2(pi k / 2n) / dx^2."""
    g = Grid((12, 9), 0.25)
    x, y = g.axes()
    kx, ky = 3, 2
    phi = np.cos(np.pi * kx * x / g.extent[0])[:, None] * np.cos(np.pi * ky * y / g.extent[1])[None, :]
    lam = (4 * np.sin(np.pi * kx / 24) ** 2 + 4 * np.sin(np.pi * ky / 18) ** 2) / g.dx**2
    np.testing.assert_allclose(hf.laplacian(g).apply(phi.ravel()), -lam * phi.ravel(), atol=1e-10)


# ----------------------------------------------------------------------------- explicit diffusion
def test_cfl_bound_values_and_refusal():
    g2, g3 = Grid((10, 10), 0.1), Grid((6, 6, 6), 0.1)
    alpha = 2.5
    assert max_stable_dt(g2, alpha) == pytest.approx(0.1**2 / (4 * alpha), rel=1e-14)
    assert max_stable_dt(g3, alpha) == pytest.approx(0.1**2 / (6 * alpha), rel=1e-14)
    # with the screening term of Eq. 3.1 the monotone bound shrinks to 1/(2 d alpha/dx^2 + 1)
    assert max_stable_dt(g2, alpha, decay=1.0) == pytest.approx(1.0 / (4 * alpha / 0.01 + 1.0))
    for g in (g2, g3):
        dt_max = max_stable_dt(g, alpha)
        ExplicitDiffusion(g, alpha, dt=dt_max)  # accepted
        with pytest.raises(StabilityError, match="exceeds the stability bound"):
            ExplicitDiffusion(g, alpha, dt=1.01 * dt_max)
    # the defective 3D bound dx^3/(8 D) of public code exceeds dx^2/(6 D) for dx > 4/3: refused
    g_coarse = Grid((6, 6, 6), 2.0)
    with pytest.raises(StabilityError):
        ExplicitDiffusion(g_coarse, 1.0, dt=2.0**3 / 8)


@pytest.mark.parametrize("shape,backend", [((30, 20), "numba"), ((30, 20), "numpy"), ((12, 10, 8), "numba"), ((12, 10, 8), "numpy")])
def test_neumann_diffusion_conserves_integral(shape, backend):
    g = Grid(shape, 0.05)
    rng = np.random.default_rng(2)
    u = rng.random(shape) + 0.5
    total0 = g.integrate(u)
    # alpha != 1 at the largest step: a stencil scaling only the neighbours by alpha blows up here
    step = ExplicitDiffusion(g, alpha=3.7, backend=backend)
    step.advance(u, n_steps=301)
    assert abs(g.integrate(u) - total0) / total0 < 1e-12
    # monotone step: no new extrema
    assert u.max() <= 1.5 + 1e-12 and u.min() >= 0.5 - 1e-12


def test_numba_and_numpy_steps_agree_with_source_and_decay():
    g = Grid((17, 13, 5), 0.2)
    rng = np.random.default_rng(3)
    u0, src = rng.random(g.shape), rng.random(g.shape)
    a = ExplicitDiffusion(g, 0.7, decay=1.0, backend="numba").run(u0, src, 9)
    b = ExplicitDiffusion(g, 0.7, decay=1.0, backend="numpy").run(u0, src, 9)
    # reference: forward Euler with the sparse matrix
    L = hf.laplacian(g)
    step = ExplicitDiffusion(g, 0.7, decay=1.0)
    w = u0.ravel().copy()
    for _ in range(9):
        w = w + step.dt * (0.7 * L.apply(w) - w + src.ravel())
    np.testing.assert_allclose(a, b, atol=1e-13)
    np.testing.assert_allclose(a.ravel(), w, atol=1e-13)


def test_explicit_step_converges_to_cosine_mode_decay():
    """u0 = cos(pi x / L) is a Neumann eigenmode; u(t) = exp(-alpha (pi/L)^2 t) u0."""
    L_len, alpha, t_end = 1.0, 0.3, 0.4
    errors = []
    for n in (16, 32, 64):
        g = Grid((n, 3), L_len / n)
        x = g.axes()[0]
        u0 = np.repeat(np.cos(np.pi * x / L_len)[:, None], 3, axis=1)
        dt_max = max_stable_dt(g, alpha)
        n_steps = int(np.ceil(t_end / dt_max))
        step = ExplicitDiffusion(g, alpha, dt=t_end / n_steps)
        u = step.run(u0, n_steps=n_steps)
        # discrete exactness: the amplification factor of the mode is 1 - alpha dt lambda_h
        lam_h = 4 * np.sin(np.pi / (2 * n)) ** 2 / g.dx**2
        np.testing.assert_allclose(u, (1 - alpha * step.dt * lam_h) ** n_steps * u0, atol=1e-12)
        exact = np.exp(-alpha * (np.pi / L_len) ** 2 * t_end) * u0
        errors.append(np.abs(u - exact).max())
    # second-order convergence (dt ~ dx^2): error ratio ~4 per halving of dx
    assert errors[-1] < 1e-4
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5


def test_advance_refuses_wrong_buffers():
    g = Grid((5, 5), 1.0)
    step = ExplicitDiffusion(g, 0.1)
    with pytest.raises(InputError, match="in place"):
        step.advance(np.zeros((5, 5), dtype=np.float32))
    with pytest.raises(InputError):
        step.advance(np.zeros(25))


# ----------------------------------------------------------------------------- stationary
@pytest.mark.parametrize("backend", ["splu", "cholespy", "dct"])
def test_screened_poisson_residual_and_cosine_closed_form(backend):
    g = Grid((40, 30), 0.025)
    k = 2e-3
    sol = ScreenedPoisson(g, k=k, backend=backend)
    assert sol.backend == backend
    rng = np.random.default_rng(4)
    mu = rng.random(g.shape)
    u = sol.solve(mu)
    assert sol.residual(u, mu) < 1e-10
    # same solution as the continuous-form equation k Delta u - u + mu = 0 with the stencil
    np.testing.assert_allclose(k * hf.laplacian(g).apply(u.ravel()) - u.ravel() + mu.ravel(), 0.0, atol=1e-9)
    # cosine source: u = mu / (1 + k |kappa|^2) (continuous), exactly with lambda_h (discrete)
    x, y = g.axes()
    Lx, Ly = g.extent
    mu_c = np.cos(np.pi * x / Lx)[:, None] * np.cos(2 * np.pi * y / Ly)[None, :]
    u_c = sol.solve(mu_c)
    lam_h = (4 * np.sin(np.pi / 80) ** 2 + 4 * np.sin(2 * np.pi / 60) ** 2) / g.dx**2
    np.testing.assert_allclose(u_c, mu_c / (1 + k * lam_h), atol=1e-12)
    lam = (np.pi / Lx) ** 2 + (2 * np.pi / Ly) ** 2
    np.testing.assert_allclose(u_c, mu_c / (1 + k * lam), atol=2e-3)


def test_screened_poisson_3d_backends_agree():
    g = Grid((9, 8, 7), 0.1)
    mu = np.random.default_rng(5).random(g.shape)
    a = ScreenedPoisson(g, 0.05, backend="dct").solve(mu)
    b = ScreenedPoisson(g, 0.05, backend="splu").solve(mu)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_many_explicit_steps_reach_the_stationary_solution():
    """N_k -> infinity of Eq. 3.1 equals Eq. 2.28 with k = alpha (thesis Sec. 3.2.1)."""
    g = Grid((20, 16), 0.05)
    mu = np.random.default_rng(6).random(g.shape)
    alpha = 4e-3
    u = ExplicitDiffusion(g, alpha, decay=1.0).run(np.zeros(g.shape), mu, n_steps=4000)
    np.testing.assert_allclose(u, ScreenedPoisson(g, alpha).solve(mu), atol=1e-10)


# ----------------------------------------------------------------------------- interpolation
def test_interpolation_is_exact_for_linear_fields_2d_3d():
    rng = np.random.default_rng(7)
    for shape in ((6, 5), (5, 4, 6)):
        g = Grid(shape, 0.2, origin=np.full(len(shape), -0.3))
        a = rng.standard_normal(len(shape))
        u = g.centers() @ a + 0.7
        # points in the hull of the cell centres (beyond it the field is extended constantly)
        lo, hi = g.origin + g.dx / 2, g.upper - g.dx / 2
        p = lo + rng.random((50, len(shape))) * (hi - lo)
        np.testing.assert_allclose(g.interpolate(u, p), p @ a + 0.7, atol=1e-12)
        np.testing.assert_allclose(g.interpolate_gradient(u, p), np.broadcast_to(a, p.shape), atol=1e-12)
        # batch shapes are kept
        assert g.interpolate_gradient(u, p.reshape(5, 10, -1)).shape == (5, 10, len(shape))


def test_gradient_interpolation_matches_analytic_field():
    rng = np.random.default_rng(8)
    p = rng.random((300, 2)) * [2.0, 1.5]
    grad_exact = np.stack([2 * np.cos(2 * p[:, 0]) * np.cos(3 * p[:, 1]), -3 * np.sin(2 * p[:, 0]) * np.sin(3 * p[:, 1])], 1)
    errs = []
    for n in (40, 80):
        g = Grid((n, 3 * n // 4), 2.0 / n)  # [0, 2] x [0, 1.5]
        X = g.centers()
        u = np.sin(2 * X[..., 0]) * np.cos(3 * X[..., 1])
        # error bound inside: central differences |u'''| dx^2 / 6 plus interpolation of the
        # gradient |g''| dx^2 / 8 per axis, with all third derivatives <= 27 (one-sided
        # differences in the outermost half cells are excluded)
        inside = np.all((p > 1.5 * g.dx) & (p < np.array([2.0, 1.5]) - 1.5 * g.dx), axis=1)
        err = np.abs(g.interpolate_gradient(u, p) - grad_exact)[inside].max()
        errs.append(err)
        assert err < 27 * g.dx**2 * (1 / 6 + 2 / 8)
        val_err = np.abs(g.interpolate(u, p) - np.sin(2 * p[:, 0]) * np.cos(3 * p[:, 1]))[inside].max()
        assert val_err < (4 + 9) * g.dx**2 / 8  # bilinear error bound (|u_xx| + |u_yy|) dx^2 / 8
    assert errs[0] / errs[1] > 3.0  # second-order convergence


def test_gradient_interpolation_matches_independent_interpolator_3d():
    g = Grid((7, 6, 5), 0.1, origin=(0.0, 0.5, -0.2))
    rng = np.random.default_rng(9)
    u = rng.standard_normal(g.shape)
    G = g.gradient(u)
    lo, hi = g.origin + g.dx / 2, g.upper - g.dx / 2
    p = lo + rng.random((100, 3)) * (hi - lo)
    want = np.stack([RegularGridInterpolator(g.axes(), G[..., a])(p) for a in range(3)], axis=1)
    np.testing.assert_allclose(g.interpolate_gradient(u, p), want, atol=1e-12)
    np.testing.assert_allclose(g.interpolate(u, p), RegularGridInterpolator(g.axes(), u)(p), atol=1e-12)
    # np.gradient with edge_order=2 is the same finite-difference gradient
    np.testing.assert_allclose(G, np.stack(np.gradient(u, g.dx, edge_order=2), axis=-1), atol=1e-12)


def test_points_outside_are_clamped():
    g = Grid((5, 5), 1.0)
    u = np.arange(25.0).reshape(5, 5)
    np.testing.assert_allclose(g.interpolate(u, [[-3.0, -3.0], [99.0, 2.5]]), [u[0, 0], u[4, 2]])


def test_value_and_gradient_in_one_pass_match_separate_calls():
    rng = np.random.default_rng(10)
    for shape in ((9, 7), (6, 5, 7)):
        g = Grid(shape, 0.1)
        u = rng.standard_normal(shape)
        p = g.origin - 0.05 + rng.random((40, len(shape))) * (g.extent + 0.1)  # some outside
        v, gr = g.interpolate_with_gradient(u, p)
        np.testing.assert_allclose(v, g.interpolate(u, p), atol=1e-14)
        np.testing.assert_allclose(gr, g.interpolate_gradient(u, p), atol=1e-14)
