"""Heat-kernel GP on point clouds (thesis Eq. 4.10-4.17, 4.31, Table A.2) and the exploration loop."""

import numpy as np

import heatfields as hf
import pytest
from scipy.spatial.transform import Rotation

from heatfields.diffusion.spectral import SpectralBasis
from heatfields.errors import InputError
from heatfields.estimation import (
    ExplorationConfig,
    HeatKernelGP,
    LocalBOController,
    asymptotic_reference,
    expected_information_density,
    explore,
    rmse,
    ucb_acquisition,
)
from heatfields.geometry import PointCloud, shapes

from _shapes import jittered_square


def _bumpy_patch(n_side=20, seed=0):
    P = jittered_square(n_side, size=0.06, jitter=0.3, seed=seed)
    P[:, 2] = 0.004 * np.sin(70 * P[:, 0] + 0.3) * np.cos(45 * P[:, 1]) + 0.05 * P[:, 0] ** 2
    return P


@pytest.fixture(scope="module")
def gp_setup():
    cloud = PointCloud(_bumpy_patch())
    basis = SpectralBasis(hf.laplacian(cloud), 90)
    P = cloud.points
    truth = 30 + 20 * np.exp(-np.sum((P[:, :2] - [0.01, 0.005]) ** 2, axis=1) / (2 * 0.008**2))
    return cloud, basis, truth


def _dense_reference(basis, ell, s2, noise, idx, y, m):
    """Eq. 4.11-4.12 from scratch: dense kernel (4.17 with C_inf), dense solve."""
    Phi, lam, mass = basis.eigenvectors, basis.eigenvalues, basis.mass
    w = np.exp(-0.5 * ell**2 * lam)
    Kt = (Phi * w) @ Phi.T
    c_inf = np.sum(np.diag(Kt) * mass) / np.sum(mass)
    K = s2 / c_inf * Kt
    A = K[np.ix_(idx, idx)] + noise * np.eye(idx.size)
    mean = m + K[:, idx] @ np.linalg.solve(A, y - m)
    var = np.diag(K) - np.einsum("ij,ji->i", K[:, idx], np.linalg.solve(A, K[idx, :]))
    return mean, var, K


@pytest.mark.parametrize("form", ["table", "lowrank"])
def test_posterior_equals_dense_reference_with_batch_updates(gp_setup, form):
    cloud, basis, truth = gp_setup
    rng = np.random.default_rng(0)
    gp = HeatKernelGP(basis, form=form, lengthscale=0.006, signal_variance=2.0, noise_variance=0.3,
                      prior_mean=31.0)
    all_idx, all_y = [], []
    for b in range(5):  # batches of different sizes, repeated points included
        idx = rng.integers(0, cloud.n_points, 7 + 6 * b)
        y = truth[idx] + rng.normal(0, 0.5, idx.size)
        gp.add(idx, y)
        all_idx.append(idx)
        all_y.append(y)
        idx_c, y_c = np.concatenate(all_idx), np.concatenate(all_y)
        mean, var, K = _dense_reference(basis, 0.006, 2.0, 0.3, idx_c, y_c, 31.0)
        np.testing.assert_allclose(gp.mean, mean, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(gp.variance, var, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(gp.kernel([3, 9], [1, 2, 3]), K[np.ix_([3, 9], [1, 2, 3])], rtol=1e-12)


def test_table_and_lowrank_forms_agree_and_batching_does_not_matter(gp_setup):
    cloud, basis, truth = gp_setup
    rng = np.random.default_rng(1)
    idx = rng.integers(0, cloud.n_points, 120)
    y = truth[idx] + rng.normal(0, 0.5, idx.size)
    one = HeatKernelGP(basis, form="table", noise_variance=0.25)
    one.add(idx, y)
    many = HeatKernelGP(basis, form="lowrank", noise_variance=0.25)
    for part in np.array_split(np.arange(idx.size), 6):
        many.add(idx[part], y[part])
    np.testing.assert_allclose(many.mean, one.mean, rtol=1e-9)
    np.testing.assert_allclose(many.variance, one.variance, rtol=1e-7, atol=1e-10)
    m, v = one.dense_posterior()
    np.testing.assert_allclose(one.mean, m, rtol=1e-10)


def test_c_inf_normalisation_and_prior_mean_rule(gp_setup):
    cloud, basis, truth = gp_setup
    gp = HeatKernelGP(basis, signal_variance=3.0, lengthscale=0.005)
    # Eq. 4.17: C_inf makes the mass-weighted mean prior variance equal sigma^2
    assert np.average(gp.prior_variance, weights=basis.mass) == pytest.approx(3.0, rel=1e-12)
    assert gp.prior_mean == 0.0  # no data yet
    gp.add([0, 1, 2], [40.0, 10.0, 25.0])
    assert gp.prior_mean == pytest.approx(10.0 + 0.1 * 10.0)  # Table A.2: k_min + 0.1 k_min
    assert np.all(gp.variance <= gp.prior_variance + 1e-12)
    assert gp.variance[1] < 0.5 * gp.prior_variance[1]


def test_kernel_unchanged_by_rigid_motion():
    """The kernel is built from the intrinsic operator only, so a rigid motion of the geometry
    leaves it unchanged. Checked on a triangulated bumpy patch (cotangent Laplacian, exactly
    invariant). Note: robust_laplacian's *point-cloud* Laplacian is itself not invariant here
    (a translation by ~1 m changes entries by ~15 %, a rotation by ~3-6 %; reported upstream),
    so a point-cloud version of this test would measure that library, not the GP."""
    from scipy.spatial import Delaunay

    from heatfields.geometry import Mesh

    P = _bumpy_patch(16, seed=4)
    F = Delaunay(P[:, :2]).simplices
    R = Rotation.from_euler("xyz", [0.7, -0.4, 1.9]).as_matrix()
    a = Mesh(P, F)
    b = Mesh(P @ R.T + np.array([0.3, -1.2, 0.5]), F)
    ka = HeatKernelGP(SpectralBasis(hf.laplacian(a), 60), form="table", lengthscale=0.006).kernel()
    kb = HeatKernelGP(SpectralBasis(hf.laplacian(b), 60), form="table", lengthscale=0.006).kernel()
    np.testing.assert_allclose(kb, ka, rtol=0, atol=1e-8 * np.abs(ka).max())
    gb = HeatKernelGP(SpectralBasis(hf.laplacian(b), 60), form="lowrank", lengthscale=0.006)
    np.testing.assert_allclose(gb.kernel([0, 5], None), ka[[0, 5]], rtol=0, atol=1e-8 * np.abs(ka).max())


def test_expected_information_density():
    mu = np.array([1.0, 2.0, 3.0, 6.0])
    sd = np.array([1.0, 1.0, 2.0, 0.0])
    q = expected_information_density(mu, sd, 0.25)
    ex = np.maximum(mu - mu.mean(), 0)  # mean 3 -> [0, 0, 0, 3]
    np.testing.assert_allclose(q, 0.25 * ex / ex.sum() + 0.75 * sd / sd.sum())
    assert q.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(expected_information_density(mu, sd, 0.0), sd / sd.sum())
    flat = expected_information_density(np.ones(4), sd, 0.9)  # flat mean: uncertainty only
    np.testing.assert_allclose(flat, sd / sd.sum())
    np.testing.assert_allclose(expected_information_density(np.ones(4), np.zeros(4), 0.5), 0.25)
    with pytest.raises(InputError):
        expected_information_density(mu, sd, 1.5)
    with pytest.raises(InputError):
        expected_information_density(mu, -sd, 0.5)
    assert rmse([1.0, 3.0], [2.0, 2.0]) == pytest.approx(1.0)
    np.testing.assert_allclose(ucb_acquisition(mu, sd**2, 2.0), mu + 2 * sd)


def test_gp_bad_inputs(gp_setup):
    cloud, basis, _ = gp_setup
    with pytest.raises(InputError):
        HeatKernelGP(basis, noise_variance=0.0)
    with pytest.raises(InputError):
        HeatKernelGP(basis, form="dense")
    gp = HeatKernelGP(basis)
    with pytest.raises(InputError):
        gp.add([0, 1], [1.0])
    with pytest.raises(InputError):
        gp.add([cloud.n_points], [1.0])
    with pytest.raises(InputError):
        gp.add([0], [np.nan])


@pytest.fixture(scope="module")
def dimple():
    cloud = shapes.gaussian_dimple(500, rng=0, flip_normals=True)
    basis = SpectralBasis(hf.laplacian(cloud), 100)
    return cloud, shapes.phantom_stiffness(cloud), basis


def test_exploration_reduces_rmse_and_stops_by_rmse(dimple):
    cloud, truth, basis = dimple
    cfg = ExplorationConfig(dt=0.2, lengthscale=0.012, n_eigs=100, noise_std=1.0, max_time=300.0, rmse_threshold=0.0)
    r = explore(cloud, truth, cfg, basis=basis, rng=0)
    assert r.stop_reason == "time" and r.t_stop == pytest.approx(300.0)
    assert r.rmse[-1] < 0.5 * r.rmse[0], r.rmse
    assert r.samples.size == r.n_samples[-1] == 300.0 / 0.2
    # a reachable threshold stops the run early, with reason "rmse"
    cfg2 = ExplorationConfig(dt=0.2, lengthscale=0.012, n_eigs=100, noise_std=1.0, rmse_threshold=float(r.rmse[-1]) * 1.5)
    r2 = explore(cloud, truth, cfg2, basis=basis, rng=0)
    assert r2.stop_reason == "rmse" and r2.t_stop < 300.0
    # the asymptotic reference is the converged reconstruction: a smoothed version of the truth
    gp = HeatKernelGP(basis, lengthscale=0.012, signal_variance=400.0, noise_variance=1.0)
    ref = asymptotic_reference(gp, truth)
    assert rmse(ref, truth) < 0.5 * np.std(truth)  # far better than the best constant map
    assert np.corrcoef(ref, truth)[0, 1] > 0.8


def test_exploration_plateau_rule_and_baselines_run(dimple):
    cloud, truth, basis = dimple
    cfg = ExplorationConfig(dt=0.2, lengthscale=0.012, n_eigs=100, stop_rules=("plateau", "time"), plateau_window=20.0,
                            plateau_tol=1.0, plateau_max=1.0, max_time=200.0)
    r = explore(cloud, truth, cfg, basis=basis, rng=1)
    assert r.stop_reason == "plateau" and r.t_stop <= 30.0 + 1e-9
    for m in ("bo", "smc_poly", "smc_exp", "uv_smc"):
        cfg = ExplorationConfig(method=m, dt=0.2, lengthscale=0.012, n_eigs=100, max_time=60.0, stop_rules=("time",))
        r = explore(cloud, truth, cfg, basis=basis, rng=2)
        # (no RMSE claim for 60 s: with Table A.2's prior mean 1.1 k_min, a run whose first
        # samples all lie on an inclusion predicts the whole unexplored surface too stiff)
        assert r.t_stop == pytest.approx(60.0) and np.all(np.isfinite(r.rmse)), m
        assert r.samples.size == 300 and np.all(np.isfinite(r.estimate)), m
        d, _ = cloud.nearest(r.trajectory)
        assert d.max() < 3 * cloud.h, m  # every method stays on the surface
    with pytest.raises(InputError):
        ExplorationConfig(method="random").validate()


def test_local_bo_goes_to_the_acquisition_maximum(dimple):
    cloud, truth, basis = dimple
    bo = LocalBOController(cloud, radius=0.2, dt=0.2, max_speed=0.01, start=0)
    acq = -np.linalg.norm(cloud.points - cloud.points[250], axis=1)  # a single peak at point 250
    bo.set_target(acq)
    r = bo.run(200)
    d = np.linalg.norm(r.positions - cloud.points[250], axis=1)
    assert d.min() < 2 * cloud.h
    assert bo.goals_chosen >= 1


@pytest.mark.slow
def test_quick_alpha_sweep_trend(tmp_path):
    """Table 4.1 trend at the quick scale: the share of samples on the inclusions rises with
    alpha and the convergence time is much longer at alpha >= 0.6 than at its minimum, which
    lies at alpha <= 0.4. (The thesis's threefold faster middle is not reproduced: see
    docs/tactile.md.) Slow (minutes): runs ``heatfields reproduce table4.1 --quick``."""
    from heatfields.experiments import run_experiment

    s = run_experiment("table4.1", tmp_path, quick=True)
    times = np.array([r["time_mean"] for r in s["rows"]])
    share = np.array([r["share_mean"] for r in s["rows"]])
    alphas = np.array([r["alpha"] for r in s["rows"]])
    assert alphas[np.argmin(times)] <= 0.4, dict(zip(alphas, times))
    assert times[alphas >= 0.6].min() > 1.5 * times.min()
    assert share[-1] > 5 * share[0] and share[4] > share[0]
