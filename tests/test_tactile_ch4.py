"""Tactile exploration of Ch. 4: the coverage policy that lets alpha act (Eq. 4.31), the full
heat-kernel GP (Eq. 4.16-4.17), the plateau rule's units and the leave-one-out error (Eq. 4.33-4.34)."""

import numpy as np
import pytest

import heatfields as hf
from heatfields.diffusion.spectral import SpectralBasis
from heatfields.errors import InputError
from heatfields.estimation import (
    DenseBasis,
    ExplorationConfig,
    HeatKernelGP,
    explore,
    high_region,
    kernel_truncation_error,
    leave_one_out_rmse,
    plateau_time,
)
from heatfields.geometry import shapes


@pytest.fixture(scope="module")
def dimple():
    cloud = shapes.gaussian_dimple(600, rng=0, flip_normals=True)
    return cloud, shapes.phantom_stiffness(cloud), SpectralBasis(hf.laplacian(cloud), 120), DenseBasis(cloud)


def test_dense_basis_is_m_orthonormal_and_reproduces_the_laplacian(dimple):
    cloud, _, basis, D = dimple
    L = hf.laplacian(cloud)
    Phi, lam, m = D.eigenvectors, D.eigenvalues, D.mass
    assert D.k == D.n == cloud.n_points
    np.testing.assert_allclose(Phi.T @ (m[:, None] * Phi), np.eye(D.n), atol=1e-8)
    # C = M Phi Lam Phi^T M (all modes), and the low end agrees with the sparse solver's
    C = L.C.toarray()
    np.testing.assert_allclose((m[:, None] * Phi * lam) @ (Phi.T * m[None, :]), C, atol=1e-8 * np.abs(C).max())
    np.testing.assert_allclose(lam[: basis.k], basis.eigenvalues, rtol=1e-6, atol=1e-8)


def test_truncation_error_is_zero_for_the_full_basis_and_falls_with_more_modes(dimple):
    cloud, _, _, D = dimple
    L = hf.laplacian(cloud)
    assert kernel_truncation_error(D, D, 0.01)["max_abs"] < 1e-12
    errs = [kernel_truncation_error(SpectralBasis(L, k), D, 0.006)["rel_fro"] for k in (40, 120, 300)]
    assert errs[0] > errs[1] > errs[2] > 0, errs


def test_full_kernel_gp_stays_at_its_prior_far_from_the_data(dimple):
    """1,000 samples on one inclusion (on its high part: a step at its rim, sharper than the
    lengthscale, makes any exact GP overshoot a few lengthscales out): beyond 3 lengthscales the
    full-kernel posterior mean is within 5 kPa of the prior (the truncated kernel's is not: a weight-space artefact)."""
    cloud, truth, basis, D = dimple
    P = cloud.points
    ell = 0.008
    i0 = int(np.argmax(truth))
    near = np.flatnonzero((np.linalg.norm(P - P[i0], axis=1) < 0.006) & high_region(truth))
    rng = np.random.default_rng(0)
    idx = rng.choice(near, 1000)
    y = truth[idx] + rng.normal(0.0, 1.0, idx.size)
    d = np.min(np.linalg.norm(P[:, None, :] - P[idx][None, :, :], axis=2), axis=1)
    far = d > 3 * ell
    assert far.sum() > 0.5 * cloud.n_points
    full = HeatKernelGP(D, lengthscale=ell, signal_variance=400.0, noise_variance=1.0, prior_mean=125.0, form="table")
    full.add(idx, y)
    dev_full = np.abs(full.mean[far] - 125.0).max()
    trunc = HeatKernelGP(basis, lengthscale=ell, signal_variance=400.0, noise_variance=1.0, prior_mean=125.0, form="lowrank")
    trunc.add(idx, y)
    dev_trunc = np.abs(trunc.mean[far] - 125.0).max()
    assert dev_full < 5.0, dev_full
    assert dev_trunc > 2 * dev_full
    # and it fits the data where it has them
    assert np.abs(full.mean[near] - truth[near]).mean() < 5.0


def test_alpha_moves_the_share_of_samples_on_the_inclusions(dimple):
    """With the coverage reset at each GP update, the share of samples on the inclusions rises
    at least fivefold from alpha 0 to 0.8 (kept coverage: far less, the defect of issue 10)."""
    cloud, truth, basis, D = dimple
    high = high_region(truth)
    assert 0.01 < np.mean(high) < 0.1

    def share(alpha, policy):
        s = []
        for seed in range(2):
            cfg = ExplorationConfig(alpha=alpha, dt=0.2, lengthscale=0.01, noise_std=1.0, max_time=150.0,
                                    stop_rules=("time",), coverage_policy=policy)
            s.append(explore(cloud, truth, cfg, basis=basis, gp_basis=D, rng=seed).share_high)
        return float(np.mean(s))

    s0, s8 = share(0.0, "reset"), share(0.8, "reset")
    assert s8 >= 5 * s0 and s8 > 0.3, (s0, s8)
    d0, d8 = share(0.0, "decay"), share(0.8, "decay")  # the default policy
    assert d8 >= 5 * d0, (d0, d8)
    k0, k8 = share(0.0, "keep"), share(0.8, "keep")
    assert (s8 - s0) > 2 * (k8 - k0), (s0, s8, k0, k8)
    with pytest.raises(InputError):
        ExplorationConfig(coverage_policy="forget").validate()
    with pytest.raises(InputError):
        ExplorationConfig(coverage_policy="decay", coverage_decay=1.0).validate()


def test_residual_source_with_kept_coverage_lets_alpha_act(dimple):
    """The notebook's formulation (normalised residual source ``q/Q - p/P``, coverage kept across
    updates) makes the run's time share follow the target's: at alpha 0 the share of samples on
    the inclusions is about their share of the surface, and it rises at least fivefold by 0.8."""
    cloud, truth, basis, D = dimple
    area = float(np.mean(high_region(truth)))

    def share(alpha):
        s = []
        for seed in range(2):
            cfg = ExplorationConfig(alpha=alpha, dt=0.2, lengthscale=0.01, noise_std=1.0, max_time=150.0,
                                    stop_rules=("time",), coverage_policy="keep", source="residual")
            s.append(explore(cloud, truth, cfg, basis=basis, gp_basis=D, rng=seed).share_high)
        return float(np.mean(s))

    s0, s8 = share(0.0), share(0.8)
    assert 0.3 * area < s0 < 3 * area, (s0, area)  # uncertainty-driven: no preference for the inclusions
    assert s8 >= 5 * s0, (s0, s8)
    with pytest.raises(InputError):
        ExplorationConfig(source="squared").validate()


def test_relative_metric_and_plateau_rule(dimple):
    cloud, truth, basis, D = dimple
    cfg = ExplorationConfig(alpha=0.3, dt=0.2, lengthscale=0.01, noise_std=1.0, max_time=200.0, stop_rules=("time",))
    r = explore(cloud, truth, cfg, basis=basis, gp_basis=D, rng=3, record_maps=True)
    # the relative metric starts near 1 (little coverage against the target) and falls
    assert 0.8 < r.metric_rel[0] <= 1.0 and r.metric_rel[-1] < 0.9 * r.metric_rel[0]
    # the library's metric is |qbar| times it: about 1/sqrt(N), far below the thesis's 0.3
    assert r.metric.max() < 0.1
    assert r.maps.shape == (r.times.size, cloud.n_points)
    np.testing.assert_allclose(r.maps[-1], r.estimate)
    # the plateau rule on the relative metric: a loose tolerance stops at its first chance
    cfg2 = ExplorationConfig(alpha=0.3, dt=0.2, lengthscale=0.01, noise_std=1.0, max_time=200.0,
                             stop_rules=("plateau", "time"), plateau_tol=1.0, plateau_max=1.0)
    r2 = explore(cloud, truth, cfg2, basis=basis, gp_basis=D, rng=3)
    assert r2.stop_reason == "plateau" and r2.t_stop == pytest.approx(20.0) == r2.plateau_time
    # the thesis's thresholds on the relative scale: a stop only once the metric is below 0.3
    cfg3 = ExplorationConfig(alpha=0.3, dt=0.2, lengthscale=0.01, noise_std=1.0, max_time=200.0,
                             stop_rules=("plateau", "time"))
    r3 = explore(cloud, truth, cfg3, basis=basis, gp_basis=D, rng=3)
    if r3.stop_reason == "plateau":
        assert r3.metric_rel[-1] < 0.3
    else:
        assert np.isnan(r3.plateau_time) and r3.t_stop == pytest.approx(200.0)


def test_plateau_time_on_a_recorded_series():
    """The offline rule on a series that decays to a constant: it holds at the first update whose
    20 s window has varied by less than the tolerance while below the ceiling."""
    t = np.arange(1, 41) * 5.0  # updates every 5 s
    m = np.maximum(1.0 - t / 100.0, 0.2)  # falls 0.05 per update, constant 0.2 from t = 80 s
    # window [80, 100] is the first one with no variation: it holds at t = 100 s
    assert plateau_time(t, m, window=20.0, tol=1e-3, max_value=0.3) == pytest.approx(100.0)
    assert np.isnan(plateau_time(t, m, window=20.0, tol=1e-3, max_value=0.1))  # never below 0.1
    # a loose tolerance (0.2 per 20 s = the 0.05 drop per update x 4) holds once below the ceiling
    assert plateau_time(t, m, tol=0.21, max_value=0.3) == pytest.approx(75.0)


def test_leave_one_out_rmse_closed_form_and_loop():
    rng = np.random.default_rng(1)
    K, N, s = 8, 4000, 2.0
    ref = rng.uniform(30, 60, N)
    Q = ref + rng.normal(0, s, (K, N))
    loo = leave_one_out_rmse(Q)
    for k in range(K):
        other = np.delete(Q, k, axis=0).mean(axis=0)
        assert loo[k] == pytest.approx(np.sqrt(np.mean((Q[k] - other) ** 2)), rel=1e-12)
    # independent errors of std s: E[RMSE^2] = s^2 (1 + 1 / (K - 1))
    assert np.mean(loo**2) == pytest.approx(s * s * (1 + 1 / (K - 1)), rel=0.03)
    with pytest.raises(InputError):
        leave_one_out_rmse(Q[:1])


def test_leave_one_out_rmse_of_explorations_against_a_dense_reference(dimple):
    """On a small cloud, the LOO error of explored maps tracks their error against the dense
    (full-data, full-kernel) reconstruction: both are the spread of runs about the converged map."""
    cloud, truth, basis, D = dimple
    cfg = ExplorationConfig(alpha=0.2, dt=0.2, lengthscale=0.01, noise_std=1.0, max_time=300.0, stop_rules=("time",))
    runs = [explore(cloud, truth, cfg, basis=basis, gp_basis=D, rng=10 + k) for k in range(4)]
    F = np.array([r.estimate for r in runs])
    loo = leave_one_out_rmse(F)
    gp = HeatKernelGP(D, lengthscale=0.01, signal_variance=cfg.signal_variance, noise_variance=1.0, form="table")
    gp.add(np.arange(cloud.n_points), truth)
    dense = np.array([np.sqrt(np.mean((f - gp.mean) ** 2)) for f in F])
    assert np.all(loo > 0) and np.all(np.isfinite(loo))
    # the consensus of the other runs is at least as close as each run to the dense map, and
    # the LOO error is within a factor of the dense-reference error
    assert np.all(loo < 2.5 * dense.max()) and np.median(loo) > 0.3 * np.median(dense)


def test_explore_command_on_a_user_cloud(tmp_path, capsys):
    """``heatfields explore --cloud FILE``: a .npy stiffness map and a colour channel."""
    from heatfields.cli import main
    from heatfields.geometry import PointCloud, save

    rng = np.random.default_rng(0)
    g = np.linspace(-0.03, 0.03, 16)
    x, y = (a.ravel() + rng.uniform(-5e-4, 5e-4, 256) for a in np.meshgrid(g, g))
    P = np.c_[x, y, 5.0 * (x**2 + y**2)]
    stiff = 30.0 + 20.0 * (np.hypot(x - 0.01, y) < 0.008)
    np.save(tmp_path / "cloud.npy", P)
    np.save(tmp_path / "stiff.npy", stiff)
    out = tmp_path / "run"
    rc = main(["explore", "--cloud", str(tmp_path / "cloud.npy"), "--stiffness", str(tmp_path / "stiff.npy"),
               "--max-time", "30", "--rmse", "0", "--eigs", "40", "--out", str(out)])
    assert rc == 0
    err = capsys.readouterr().err
    assert "building the Laplacian basis" in err and "exploring" in err and "stopped by" in err
    import json

    out = out / "cloud"
    s = json.loads((out / "summary.json").read_text())
    assert s["n_points"] == 256 and s["gp_kernel"] == "full" and s["t_stop"] == pytest.approx(30.0)
    est = np.load(out / "result.npz")["estimate"]
    assert est.shape == (256,) and np.all(np.isfinite(est))
    # a colour channel mapped onto a range gives the same map
    colors = np.zeros((256, 3))
    colors[:, 1] = (stiff - 30.0) / 20.0
    save(tmp_path / "cloud.ply", PointCloud(P, colors=colors))
    rc = main(["explore", "--cloud", str(tmp_path / "cloud.ply"), "--stiffness", "green", "--stiffness-range", "30,50",
               "--max-time", "10", "--eigs", "40", "--out", str(tmp_path / "run2")])
    assert rc == 0
    np.testing.assert_allclose(np.load(tmp_path / "run2" / "cloud" / "result.npz")["truth"], stiff, atol=1e-2)
    # mistakes are clear errors
    from heatfields.commands.explore import stiffness_from_cloud

    with pytest.raises(InputError, match="stiffness-range"):
        stiffness_from_cloud(PointCloud(P, colors=colors), "green")
    with pytest.raises(InputError, match="256 points"):
        stiffness_from_cloud(PointCloud(P), np.zeros(10))


def test_bench_strongest_naive_baseline_has_the_same_dynamics():
    """The ``strongest_naive`` bench baseline (full projection every step via ``resync``) runs
    exactly PC-HEDAC's dynamics: same path and coverage up to round-off."""
    from heatfields.bench.tactile import _blas_limits
    from heatfields.ergodic import SurfaceErgodicController

    pc = shapes.hemisphere(800, rng=0)
    P = np.asarray(pc.points)
    q = (P[:, 0] > 0.02).astype(float) + 0.05
    a = SurfaceErgodicController(pc, q, n_eigs=40, start=0)
    b = SurfaceErgodicController(pc, q, basis=a.basis, footprint_sigma=a.footprint_sigma, start=0)
    ra = a.run(80)
    pos = []
    for _ in range(80):
        b.resync()
        pos.append(b.run(1).positions[0])
    np.testing.assert_allclose(np.array(pos), ra.positions, atol=1e-9)
    np.testing.assert_allclose(b.coverage, a.coverage, atol=1e-9)
    limits, threads = _blas_limits()
    with limits:
        assert threads() == 1
