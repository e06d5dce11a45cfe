"""Backward-Euler diffusion with Dirichlet rows (App. B.1.3): exactness at the fixed points,
agreement with a dense solve of the full constrained system, and the harmonic limit."""

from __future__ import annotations

import numpy as np
import pytest

import heatfields as hf
from heatfields.diffusion.dirichlet import DirichletHeatSolver
from heatfields.errors import InputError
from heatfields.geometry import Grid, shapes


def _dense_reference(L, fixed, g, dt, n_steps, u0):
    """Full system with the fixed rows replaced by identity rows (dense numpy solve)."""
    A = (L.M + dt * L.C).toarray()
    n = A.shape[0]
    u = u0.copy()
    for _ in range(n_steps):
        b = L.mass * u
        Ad = A.copy()
        Ad[fixed] = 0.0
        Ad[fixed, fixed] = 1.0
        b[fixed] = g
        u = np.linalg.solve(Ad, b)
    assert u.shape == (n,)
    return u


def test_dirichlet_matches_dense_constrained_solve():
    c = shapes.sphere(400, radius=0.05, rng=0)
    L = hf.laplacian(c)
    fixed = np.array([3, 150, 311])
    g = np.array([1.0, -2.0, 0.5])
    rng = np.random.default_rng(1)
    u0 = rng.normal(size=c.n_points)
    s = DirichletHeatSolver(L, fixed, beta=50.0, n_steps=3)
    u = s.solve(g, u0)
    np.testing.assert_array_equal(u[fixed], g)
    ref = _dense_reference(L, fixed, g, s.dt, 3, u0)
    np.testing.assert_allclose(u, ref, rtol=1e-9, atol=1e-12)
    # k fields at once equal k single solves
    G = np.stack([g, 2 * g], axis=1)
    U = s.solve(G)
    np.testing.assert_allclose(U[:, 1], 2 * s.solve(g), rtol=1e-12, atol=1e-14)
    # a maximum principle: with zero initial values the field stays within the fixed values' range
    assert s.solve(g).max() <= g.max() + 1e-12 and s.solve(g).min() >= g.min() - 1e-12


def test_dirichlet_long_time_is_harmonic_interpolation_on_a_strip():
    """On a grid strip with the first and last columns fixed at 0 and 1 (Neumann elsewhere) the
    harmonic interpolant is linear in x; a single step with tau -> infinity approaches it."""
    nx, ny = 20, 4
    grid = Grid((nx, ny), dx=0.01)
    L = hf.laplacian(grid)
    ix = np.repeat(np.arange(nx), ny)  # C order: u[ix, iy] flattened
    left, right = np.flatnonzero(ix == 0), np.flatnonzero(ix == nx - 1)
    fixed = np.concatenate([left, right])
    g = np.concatenate([np.zeros(left.size), np.ones(right.size)])
    exact = ix / (nx - 1)
    errs = []
    for tau in (1e-2, 1e0, 1e2, 1e4):
        errs.append(np.abs(DirichletHeatSolver(L, fixed, tau=tau).solve(g) - exact).max())
    assert errs[-1] < 1e-6
    assert all(a > b for a, b in zip(errs, errs[1:]))  # monotone approach to the harmonic limit
    # a short time leaves the far side near its initial value 0
    assert DirichletHeatSolver(L, fixed, tau=1e-6).solve(g)[ix == nx // 2].max() < 1e-3


def test_dirichlet_input_errors():
    c = shapes.sphere(200, radius=0.05, rng=0)
    L = hf.laplacian(c)
    with pytest.raises(InputError, match="distinct"):
        DirichletHeatSolver(L, [1, 1], beta=10.0)
    with pytest.raises(InputError, match="exactly one"):
        DirichletHeatSolver(L, [1], beta=10.0, tau=1.0)
    s = DirichletHeatSolver(L, [1, 2], beta=10.0)
    with pytest.raises(InputError, match="values must have shape"):
        s.solve([1.0])
    with pytest.raises(InputError, match="u0 must have shape"):
        s.solve([1.0, 2.0], np.zeros(3))
