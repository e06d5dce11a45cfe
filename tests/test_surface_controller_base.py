"""The shared surface-controller base: one run() record and read-outs for PC-HEDAC, the
baselines and local BO; the configuration dataclass; renamed arguments."""

import dataclasses
import math

import numpy as np

import heatfields as hf
import pytest

from heatfields.diffusion.spectral import SpectralBasis
from heatfields.ergodic.metrics import normalized_ergodicity
from heatfields.ergodic.surface import (
    SurfaceController,
    SurfaceErgodicConfig,
    SurfaceErgodicController,
    SurfaceRun,
    default_footprint_sigma,
    gaussian_footprint,
)
from heatfields.ergodic.surface_baselines import EigenSMCController, UVSMCController
from heatfields.errors import HeatfieldsError, InputError, RenamedArgumentError
from heatfields.estimation import ExplorationConfig, LocalBOController
from heatfields.geometry import PointCloud

from _shapes import jittered_square


@pytest.fixture(scope="module")
def patch():
    P = jittered_square(20, size=0.1, jitter=0.3, seed=5)
    P[:, 2] = 0.004 * np.sin(30 * P[:, 0])
    cloud = PointCloud(P)
    basis = SpectralBasis(hf.laplacian(cloud), 50)
    q = np.exp(-np.sum((P[:, :2] - [0.03, 0.02]) ** 2, axis=1) / (2 * 0.015**2))
    return cloud, basis, q


def _controllers(cloud, basis, q):
    bo = LocalBOController(cloud, start=0)
    bo.set_target(q)  # acquisition
    bo.set_metric_target(q)
    return [
        SurfaceErgodicController(cloud, q, basis=basis, start=0),
        SurfaceErgodicController(cloud, q, basis=basis, start=0, method="numpy"),
        EigenSMCController(cloud, q, basis=basis, start=0),
        UVSMCController(cloud, q, start=0),
        bo,
    ]


def test_every_surface_controller_shares_the_run_record_and_metric(patch):
    cloud, basis, q = patch
    for c in _controllers(cloud, basis, q):
        assert isinstance(c, SurfaceController)
        c.run(3)
        run = c.run(12, metric_every=4)
        assert isinstance(run, SurfaceRun)
        assert run.positions.shape == run.normals.shape == run.gradients.shape == (12, 3)
        np.testing.assert_array_equal(run.metric_steps, [7, 11, 15])  # counted from the controller's start
        assert c.n_steps == 15 and c.time == pytest.approx(15 * c.dt)
        assert run.wall_time >= 0 and run.guard_count >= 0
        # the metric is the library's normalised ergodicity (independent implementation)
        assert c.metric() == pytest.approx(normalized_ergodicity(q, c.coverage, hf.laplacian(cloud).mass), rel=1e-10)
        assert run.metric[-1] == pytest.approx(c.metric(), rel=1e-12)
        # read-outs are copies: changing one leaves the controller alone
        cov = c.coverage
        cov[:] = -1.0
        assert np.all(c.coverage >= 0)
        assert np.linalg.norm(c.position - run.positions[-1]) < 10 * cloud.h


def test_config_round_trip_gives_the_same_controller(patch):
    cloud, basis, q = patch
    a = SurfaceErgodicController(cloud, q, basis=basis, start=3, n_neighbors=20, dt=0.05, far_field=0.05)
    assert a.config == SurfaceErgodicConfig(n_neighbors=20, dt=0.05, far_field=0.05)
    b = SurfaceErgodicController(cloud, q, a.config, basis=basis, start=3)
    c = SurfaceErgodicController(cloud, q, SurfaceErgodicConfig(n_neighbors=12), basis=basis, start=3,
                                 n_neighbors=20, dt=0.05, far_field=0.05)  # keywords override the config
    ra, rb, rc = a.run(40), b.run(40), c.run(40)
    np.testing.assert_array_equal(ra.positions, rb.positions)
    np.testing.assert_array_equal(ra.positions, rc.positions)
    assert dataclasses.replace(a.config, dt=0.1) == SurfaceErgodicConfig(n_neighbors=20, far_field=0.05)
    with pytest.raises(InputError, match="SurfaceErgodicConfig"):
        SurfaceErgodicController(cloud, q, basis=basis, n_neighbours=20)
    with pytest.raises(InputError, match="SurfaceErgodicConfig"):
        SurfaceErgodicController(cloud, q, {"dt": 0.05}, basis=basis)
    with pytest.raises(InputError, match="beta"):
        EigenSMCController(cloud, q, SurfaceErgodicConfig(beta=2.0), basis=basis)


def test_footprint_sigma_is_the_standard_deviation(patch):
    cloud, basis, q = patch
    s = 0.003
    np.testing.assert_allclose(gaussian_footprint([s, 2 * s], s), [math.exp(-0.5), math.exp(-2.0)], rtol=1e-14)
    c = SurfaceErgodicController(cloud, q, basis=basis)
    assert c.footprint_sigma == pytest.approx(math.sqrt(c.tau) / 2, rel=1e-14)
    assert default_footprint_sigma(cloud, basis) == pytest.approx(c.footprint_sigma, rel=1e-14)
    # one step deposits exp(-d^2 / (2 sigma^2)) on the footprint points
    c2 = SurfaceErgodicController(cloud, q, basis=basis, footprint_sigma=s, start=50)
    x0 = c2.position
    nb = c2.agent.neighbors[: c2.footprint_neighbors]
    c2.step()
    d = np.linalg.norm(cloud.points[nb] - x0, axis=1)
    np.testing.assert_allclose(c2.coverage[nb], np.exp(-d**2 / (2 * s * s)), rtol=1e-12)


@pytest.mark.parametrize("make", [
    lambda cloud, basis, q: SurfaceErgodicController(cloud, q, basis=basis, footprint_radius=0.004),
    lambda cloud, basis, q: EigenSMCController(cloud, q, basis=basis, footprint_radius=0.004),
    lambda cloud, basis, q: UVSMCController(cloud, q, footprint_radius=0.004),
    lambda cloud, basis, q: LocalBOController(cloud, footprint_radius=0.004),
    lambda cloud, basis, q: SurfaceErgodicConfig(footprint_radius=0.004),
    lambda cloud, basis, q: ExplorationConfig(footprint_radius=0.004),
])
def test_renamed_footprint_radius_names_footprint_sigma(patch, make):
    with pytest.raises(RenamedArgumentError, match="footprint_sigma") as info:
        make(*patch)
    assert isinstance(info.value, HeatfieldsError) and "sqrt(2)" in str(info.value)


def test_unknown_keyword_of_a_baseline_is_a_type_error(patch):
    cloud, _, q = patch
    with pytest.raises(TypeError):
        UVSMCController(cloud, q, n_mode=3)
