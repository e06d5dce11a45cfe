"""Baselines of Sec. 4.4.1 (Laplacian-eigenbasis SMC, UV-map SMC) and the cover / explore commands."""

import json
import math

import numpy as np

import heatfields as hf
import pytest

from heatfields.diffusion.spectral import SpectralBasis
from heatfields.ergodic.surface_baselines import EigenSMCController, UVSMCController, laplacian_smc_weights, pca_uv_map
from heatfields.errors import InputError
from heatfields.geometry import PointCloud, shapes

from _shapes import jittered_square


@pytest.fixture(scope="module")
def patch():
    P = jittered_square(22, size=0.1, jitter=0.3, seed=8)
    P[:, 2] = 0.005 * np.sin(35 * P[:, 0])
    cloud = PointCloud(P)
    basis = SpectralBasis(hf.laplacian(cloud), 60)
    q = np.exp(-np.sum((P[:, :2] - [0.02, 0.02]) ** 2, axis=1) / (2 * 0.012**2))
    return cloud, basis, q


def test_laplacian_smc_weights_formula():
    lam = np.array([0.0, 100.0, 400.0])
    A = 0.04
    r = np.sqrt(lam * A) / math.pi
    np.testing.assert_allclose(laplacian_smc_weights(lam, A, "poly"), (1 + r) ** -2)
    np.testing.assert_allclose(laplacian_smc_weights(lam, A, "exp", gamma=0.5), np.exp(-0.5 * r))
    # on the unit square the first Neumann eigenvalue pi^2 has sqrt(lam~) = |k| = 1
    assert laplacian_smc_weights([math.pi**2], 1.0, "poly")[0] == pytest.approx(0.25)
    with pytest.raises(InputError):
        laplacian_smc_weights(lam, A, "cosine")


@pytest.mark.parametrize("weighting", ["poly", "exp"])
def test_eigen_smc_coefficients_exact_and_metric_decreases(patch, weighting):
    cloud, basis, q = patch
    c = EigenSMCController(cloud, q, basis=basis, weighting=weighting, start=3)
    e0 = c.spectral_metric()
    c.run(600)
    pm = basis.mass * c.coverage
    np.testing.assert_allclose(c.coefficients, basis.eigenvectors.T @ pm, rtol=0, atol=1e-10 * np.abs(c.coefficients).max())
    assert c.spectral_metric() < 0.5 * e0
    assert c.metric() < 0.8 * np.linalg.norm(q * basis.mass / np.sum(q * basis.mass))


def test_uv_map_is_a_similarity_into_the_unit_square(patch):
    cloud, _, _ = patch
    uv, axes, scale = pca_uv_map(cloud.points)
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    np.testing.assert_allclose(axes.T @ axes, np.eye(2), atol=1e-12)
    i, j = 10, 200
    d3 = np.linalg.norm((cloud.points[i] - cloud.points[j]) @ axes)
    assert np.linalg.norm(uv[i] - uv[j]) * scale == pytest.approx(d3, rel=1e-12)


def test_uv_smc_time_average_and_metric(patch):
    cloud, basis, q = patch
    u = UVSMCController(cloud, q, footprint_sigma=0.006 / math.sqrt(2), start=0)
    f0, _ = u._basis(u.z)
    u.run(1)
    # the time average after one step is the basis at the first UV point (no off-by-one)
    np.testing.assert_allclose(u._ck / u.n_steps, f0)
    e0 = u.spectral_metric()
    u.run(800)
    assert u.spectral_metric() < e0
    assert np.all((u.z >= 0) & (u.z <= 1))
    d, _ = cloud.nearest(u.position)
    assert d[0] < 2 * cloud.h  # lifted back onto the cloud


def test_cover_command_writes_self_contained_outputs(tmp_path):
    from heatfields.cli import main
    from heatfields.geometry import save
    from heatfields.viz.html import external_urls

    plate = shapes.plate(900, target="x")
    path = tmp_path / "plate.ply"
    save(path, plate)
    out = tmp_path / "out"
    assert main(["cover", "--cloud", str(path), "--steps", "300", "--eigs", "50", "--out", str(out)]) == 0
    out = out / "plate"
    s = json.loads((out / "summary.json").read_text())
    assert s["n_points"] == 900 and s["steps"] == 300 and s["target_source"] == "red channel"
    assert s["metric_final"] < s["metric_initial"]
    html = (out / "view.html").read_text()
    assert "Plotly.newPlot" in html and external_urls(html) == []
    assert (out / "metric.png").stat().st_size > 1000
    z = np.load(out / "trajectory.npz")
    assert z["positions"].shape == (300, 3) and z["coverage"].shape == (900,)
    # a target file instead of the red channel; bad targets are reported, not raised
    tgt = tmp_path / "t.npy"
    np.save(tgt, np.zeros(900))
    assert main(["cover", "--cloud", str(path), "--target", str(tgt), "--steps", "10", "--eigs", "20",
                 "--out", str(out)]) == 2


def test_explore_command_quick(tmp_path):
    from heatfields.commands.explore import run_explore

    s = run_explore("dimple", n_points=400, n_eigs=80, max_time=60.0, dt=0.2, out_dir=tmp_path)
    assert s["phantom"] == "gaussian_dimple" and s["t_stop"] <= 60.0 + 1e-9
    # the full-kernel GP (default up to 4000 points): Table A.2's 5 mm, but at least two spacings
    from heatfields.experiments.tactile import phantom_setup

    h = float(phantom_setup("gaussian_dimple", 400, 80)[0].h)
    assert s["gp_kernel"] == "full" and s["lengthscale"] == pytest.approx(max(0.005, 2 * h))
    t = run_explore("dimple", n_points=400, n_eigs=80, max_time=20.0, dt=0.2, out_dir=tmp_path / "t",
                    gp_kernel="truncated")
    assert t["lengthscale"] == 0.01  # 5 mm is not resolved by 80 eigenpairs: the coarser scale
    for f in s["files"]:
        assert (tmp_path / f).exists()
