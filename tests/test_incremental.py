"""Incremental updates of the fast Laplacian and of heat solves equal rebuilds to 1e-8."""

import numpy as np
import pytest

import heatfields as hf
from _shapes import fibonacci_sphere
from heatfields.diffusion.incremental import IncrementalHeatSolver
from heatfields.errors import GeometryError, InputError
from heatfields.operators.incremental import FastLaplacianUpdater


def _scene(n=2500, seed=0):
    rng = np.random.default_rng(seed)
    P = fibonacci_sphere(n) * np.array([1.0, 0.7, 0.5])
    rem = np.flatnonzero(np.linalg.norm(P - P[10], axis=1) < 0.12)  # an occluded patch
    add = P[rem[::2]] + rng.normal(0.0, 2e-3, (rem[::2].size, 3))  # re-scanned, moved a little
    return P, rem, add


def _rel(A, B):
    return abs(A - B).max() / abs(B).max()


def test_initial_updater_equals_fast_laplacian():
    P, _, _ = _scene()
    up = FastLaplacianUpdater(P)
    L = hf.laplacian(hf.PointCloud(P), method="fast")
    assert _rel(up.C, L.C) < 1e-12
    np.testing.assert_allclose(up.m, L.mass, rtol=1e-12)


@pytest.mark.parametrize("mode", ["remove", "add", "replace"])
def test_update_equals_rebuild(mode):
    P, rem, add = _scene()
    up = FastLaplacianUpdater(P)
    r = rem if mode != "add" else ()
    a = add if mode != "remove" else None
    res = up.update(remove=r, add=a)
    kept = np.setdiff1d(np.arange(P.shape[0]), r)
    Pn = P[kept] if a is None else np.vstack([P[kept], a])
    L = hf.laplacian(hf.PointCloud(Pn), method="fast")
    assert res.local
    assert res.affected.size < 0.2 * Pn.shape[0]  # the update really is local
    np.testing.assert_array_equal(res.kept, kept)
    assert _rel(up.C, L.C) < 1e-8
    np.testing.assert_allclose(up.m, L.mass, rtol=1e-8)
    # a second update on top of the first
    up.update(remove=np.arange(40, 60))
    L2 = hf.laplacian(hf.PointCloud(np.delete(Pn, np.arange(40, 60), axis=0)), method="fast")
    assert _rel(up.C, L2.C) < 1e-8


@pytest.mark.parametrize("max_rank", [0, 10**6])
def test_incremental_heat_solver_equals_rebuild(max_rank):
    P, rem, add = _scene()
    S = IncrementalHeatSolver(P, beta=200.0, max_rank=max_rank)
    S.update(remove=rem, add=add)
    if max_rank:
        assert S.rank > 0 and S.n_refactorisations == 1  # corrected, not refactorised
    else:
        assert S.rank == 0 and S.n_refactorisations == 2
    Pn = np.vstack([np.delete(P, rem, axis=0), add])
    ref = hf.HeatSolver(hf.laplacian(hf.PointCloud(Pn), method="fast"), tau=S.tau)
    u0 = np.zeros((S.n, 2))
    u0[:30, 0] = 1.0
    u0[-5:, 1] = 1.0
    np.testing.assert_allclose(S.solve(u0), ref.solve(u0), rtol=0, atol=1e-8 * np.abs(ref.solve(u0)).max())
    S.update(remove=np.arange(100, 120))
    ref2 = hf.HeatSolver(hf.laplacian(hf.PointCloud(np.delete(Pn, np.arange(100, 120), axis=0)), method="fast"),
                         tau=S.tau)
    v0 = np.zeros(S.n)
    v0[:30] = 1.0
    r2 = ref2.solve(v0)
    assert np.abs(S.solve(v0) - r2).max() < 1e-8 * np.abs(r2).max()


def test_bad_updates_raise():
    P, _, _ = _scene(400)
    up = FastLaplacianUpdater(P)
    with pytest.raises(InputError):
        up.update(remove=[10**6])
    with pytest.raises(GeometryError):
        up.update(remove=np.arange(390))
    with pytest.raises(InputError):
        IncrementalHeatSolver(P)


def test_update_with_mollification_falls_back_to_exact_reassembly():
    P, rem, add = _scene(1200)
    up = FastLaplacianUpdater(P, mollify_factor=0.5)  # so large that every triangle is shifted
    res = up.update(remove=rem, add=add)
    Pn = np.vstack([np.delete(P, rem, axis=0), add])
    L = hf.laplacian(hf.PointCloud(Pn), method="fast", mollify_factor=0.5)
    assert not res.local and res.touched.size == Pn.shape[0]
    assert _rel(up.C, L.C) < 1e-8
    np.testing.assert_allclose(up.m, L.mass, rtol=1e-8)
