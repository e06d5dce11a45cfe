"""Grid ergodic control: metrics (Eq. 3.14), coverage footprints, HEDAC (Eq. 2.27-2.28, 3.1-3.3), SMC."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.diffusion.grid import ExplicitDiffusion, ScreenedPoisson
from heatfields.ergodic.coverage import GridCoverage
from heatfields.ergodic.hedac import HEDAC, HEDACAgents
from heatfields.ergodic.metrics import fourier_ergodic_metric, normalized_ergodicity, probability_masses, sobolev_weights
from heatfields.ergodic.smc import SMC, SMCAgents
from heatfields.errors import InputError
from heatfields.geometry.grid import Grid


# ----------------------------------------------------------------------------- metrics
def test_normalized_ergodicity_values_and_convention():
    p = np.array([1.0, 1.0, 2.0, 0.0])
    # coverage proportional to the target at any raw scale: zero (normalised-coverage convention)
    assert normalized_ergodicity(p, 7.3 * p) == 0.0
    # empty coverage: ||p / sum p||_2
    assert normalized_ergodicity(p, np.zeros(4)) == pytest.approx(np.linalg.norm(p / 4.0))
    # a hand-computed case: c = (0, 1, 1, 2)/4, p = (1, 1, 2, 0)/4 -> max(p - c, 0) = (1/4, 0, 1/4, 0)
    assert normalized_ergodicity(p, [0.0, 1.0, 1.0, 2.0]) == pytest.approx(np.sqrt(2) / 4)
    # masses weight the samples: doubling the mass of the last two cells changes p and c
    m = np.array([1.0, 1.0, 2.0, 2.0])
    pm, cm = p * m / (p * m).sum(), np.array([0, 1, 1, 2.0]) * m / (np.array([0, 1, 1, 2.0]) * m).sum()
    assert normalized_ergodicity(p, [0.0, 1.0, 1.0, 2.0], m) == pytest.approx(np.linalg.norm(np.maximum(pm - cm, 0)))


def test_metric_rejects_bad_targets():
    with pytest.raises(InputError, match="negative"):
        normalized_ergodicity([1.0, -0.1], [1.0, 1.0])
    with pytest.raises(InputError, match="NaN"):
        normalized_ergodicity([1.0, np.nan], [1.0, 1.0])
    with pytest.raises(InputError, match="zero total"):
        normalized_ergodicity([0.0, 0.0], [1.0, 1.0])
    with pytest.raises(InputError, match="same size"):
        normalized_ergodicity([1.0, 1.0], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(probability_masses([1.0, 3.0], 2.0), [0.25, 0.75])


def test_sobolev_weights_use_squared_norm():
    k = np.array([[0, 0], [1, 2], [3, 0]])
    np.testing.assert_allclose(sobolev_weights(k), [1.0, 6.0**-1.5, 10.0**-1.5])
    np.testing.assert_allclose(sobolev_weights(np.array([[1, 1, 1]])), [4.0**-2])
    assert fourier_ergodic_metric([1.0, 2.0], [1.0, 0.0], [0.5, 0.25]) == pytest.approx(1.0)


# ----------------------------------------------------------------------------- coverage
def test_footprint_is_gaussian_not_a_disk():
    g = Grid((21, 21), 0.1)
    cov = GridCoverage(g, sigma=0.2, gain=1.0, truncate=4.0)
    centre = g.index_to_world([10, 10])
    cov.deposit(centre)
    d2 = ((g.centers() - centre) ** 2).sum(-1)
    want = np.where(d2 <= (0.8 + 1e-9) ** 2, np.exp(-d2 / (2 * 0.2**2)), 0.0)
    np.testing.assert_allclose(cov.raw, want, atol=1e-14)
    # integral ~ 2 pi sigma^2 (truncation at 4 sigma loses e^-8)
    assert cov.raw.sum() * g.cell_volume == pytest.approx(cov.footprint_integral(), rel=1e-3)


def test_agents_outside_the_domain_do_not_crash_coverage():
    g = Grid((10, 10), 1.0)
    cov = GridCoverage(g, sigma=1.0)
    cov.deposit([[-50.0, 3.0], [1e12, -1e12]])  # far outside: nothing deposited
    assert cov.raw.sum() == 0.0
    cov.deposit([[-0.5, 5.5]])  # just outside: only the inside part of the footprint
    assert cov.raw.sum() > 0 and cov.raw[0, 5] == pytest.approx(np.exp(-1.0 / 2))
    with pytest.raises(InputError):
        cov.deposit([[np.nan, 1.0]])


# ----------------------------------------------------------------------------- HEDAC
def _blob(g, c, s):
    return np.exp(-((g.centers() - np.asarray(c)) ** 2).sum(-1) / (2 * s**2))


def test_hedac_rejects_bad_targets():
    g = Grid((8, 8), 1.0)
    bad = np.ones(g.shape)
    bad[2, 3] = -1.0
    with pytest.raises(InputError, match="negative"):
        HEDAC(g, bad)
    bad[2, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        HEDAC(g, bad)
    with pytest.raises(InputError, match="zero everywhere"):
        HEDAC(g, np.zeros(g.shape))
    with pytest.raises(InputError, match="shape"):
        HEDAC(g, np.ones((8, 9)))


@pytest.mark.parametrize("mode", ["average", "raw"])
def test_hedac_source_is_target_times_exp_minus_coverage(mode):
    g = Grid((30, 20), 0.05)
    q = _blob(g, [0.7, 0.5], 0.2)
    h = HEDAC(g, q, coverage_mode=mode, coverage_gain=0.7)
    rng = np.random.default_rng(0)
    for _ in range(5):
        h.deposit(g.origin + rng.random((3, 2)) * g.extent)
    c = h.coverage.raw
    p_s = 0.7 * c / c.mean() if mode == "average" else c  # raw mode: footprint peak = gain
    np.testing.assert_allclose(h.source, h.target * np.exp(-p_s), rtol=1e-12, atol=1e-300)
    if mode == "raw":
        assert c.max() > 0.7  # three agents can overlap: peak gain per footprint
    np.testing.assert_allclose(h.target.sum() * g.cell_volume, 1.0)


def test_hedac_fields_solve_their_equations():
    g = Grid((24, 18), 0.05)
    q = _blob(g, [0.4, 0.6], 0.15)
    pts = np.array([[0.3, 0.3], [0.9, 0.7]])
    # non-stationary: n_k explicit steps of Eq. 3.1 with decay 1, continuing from the field
    h = HEDAC(g, q, alpha=4e-3, n_k=3)
    h.step(pts)
    u = ExplicitDiffusion(g, 4e-3, decay=1.0).run(np.zeros(g.shape), h.source, 3)
    np.testing.assert_allclose(h.field, u, atol=1e-14)
    h.step(pts)
    u = ExplicitDiffusion(g, 4e-3, decay=1.0).run(u, h.source, 3)
    np.testing.assert_allclose(h.field, u, atol=1e-14)
    # stationary: Eq. 2.28 to solver tolerance
    hs = HEDAC(g, q, stationary=True, alpha=0.01)
    hs.step(pts)
    assert ScreenedPoisson(g, 0.01).residual(hs.field, hs.source) < 1e-10


def test_hedac_agents_stay_in_domain_and_cover_target_2d():
    g = Grid((40, 40), 0.025)
    q = _blob(g, [0.3, 0.7], 0.1) + _blob(g, [0.7, 0.3], 0.1)
    h = HEDAC(g, q, alpha=(4 * g.dx) ** 2, n_k=5)
    agents = HEDACAgents(h, [[0.5, 0.5], [0.99, 0.01]], speed=0.2)  # huge steps: clamping matters
    for _ in range(30):
        agents.step()
        assert g.contains(agents.positions).all()
    h2 = HEDAC(g, q, alpha=(4 * g.dx) ** 2, n_k=5)
    out = HEDACAgents(h2, [[0.5, 0.5], [0.5, 0.45]], speed=g.dx).run(400, record_every=100)
    e = out["ergodicity"]
    assert out["trajectory"].shape == (401, 2, 2)
    # coverage concentrates on the target: far below the metric of a uniform coverage
    assert e[-1] < 0.5 * normalized_ergodicity(q, np.ones(g.shape))


def test_hedac_3d_agents_explore():
    g = Grid((16, 16, 16), 1.0 / 16)
    q = np.zeros(g.shape)
    q[4:12, 4:12, 4:12] = 1.0
    h = HEDAC(g, q, alpha=(2 * g.dx) ** 2, n_k=3)
    agents = HEDACAgents(h, [[0.5, 0.5, 0.5], [0.3, 0.6, 0.4]], speed=g.dx)
    out = agents.run(300, record_every=100)
    assert np.all(np.diff(out["ergodicity"]) < 0)
    assert g.contains(agents.positions).all()


# ----------------------------------------------------------------------------- SMC
def test_smc_target_coefficients_closed_form_2d():
    """q = (1 + a cos(pi x / Lx)) (1 + b cos(2 pi y / Ly)) / (Lx Ly): four non-zero phi_k."""
    g = Grid((40, 30), 0.05, origin=(0.2, -0.1))
    Lx, Ly = g.extent
    X = g.centers() - g.origin
    a, b = 0.6, -0.4
    q = (1 + a * np.cos(np.pi * X[..., 0] / Lx)) * (1 + b * np.cos(2 * np.pi * X[..., 1] / Ly))
    smc = SMC(g, 5.0 * q, n_basis=6)  # scale of the target is irrelevant
    phi = smc.target_coeffs.reshape(6, 6)
    want = np.zeros((6, 6))
    want[0, 0] = 1 / np.sqrt(Lx * Ly)
    want[1, 0] = a / (2 * np.sqrt(Lx * Ly / 2))
    want[0, 2] = b / (2 * np.sqrt(Lx * Ly / 2))
    want[1, 2] = a * b / (4 * np.sqrt(Lx * Ly / 4))
    np.testing.assert_allclose(phi, want, atol=1e-12)


def test_smc_basis_orthonormal_and_gradient_3d():
    g = Grid((12, 10, 8), 0.1)
    smc = SMC(g, np.ones(g.shape), n_basis=4)
    F = smc.basis(g.cell_centers())  # (cells, 64)
    np.testing.assert_allclose(F.T @ F * g.cell_volume, np.eye(64), atol=1e-12)
    # uniform target: phi = (1/sqrt(V), 0, ...)
    want = np.zeros(64)
    want[0] = 1 / np.sqrt(np.prod(g.extent))
    np.testing.assert_allclose(smc.target_coeffs, want, atol=1e-12)
    x = np.array([[0.33, 0.41, 0.27]])
    G = smc.basis_gradient(x)[0]
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        fd = (smc.basis(x + e) - smc.basis(x - e))[0] / (2 * h)
        np.testing.assert_allclose(G[:, i], fd, atol=1e-6)


def test_smc_time_average_counts_every_sample():
    g = Grid((10, 10), 0.1)
    smc = SMC(g, _blob(g, [0.5, 0.5], 0.2), n_basis=5)
    rng = np.random.default_rng(3)
    xs = rng.random((7, 2))
    for x in xs:
        smc.add_samples(x)
    assert smc.n_samples == 7
    np.testing.assert_allclose(smc.coefficients, smc.basis(xs).mean(axis=0), atol=1e-14)
    np.testing.assert_allclose(smc.coefficients, smc.coefficients_of(xs), atol=1e-14)
    assert smc.metric() == pytest.approx(fourier_ergodic_metric(smc.basis(xs).mean(0), smc.target_coeffs, smc.weights))


def test_smc_direction_decreases_the_metric_of_the_next_sample():
    g = Grid((20, 20), 0.05)
    smc = SMC(g, _blob(g, [0.3, 0.7], 0.1), n_basis=10)
    rng = np.random.default_rng(4)
    for x in rng.random((30, 2)):
        smc.add_samples(x)
    x = np.array([[0.6, 0.4]])
    d = smc.direction(x)
    assert np.linalg.norm(d) == pytest.approx(1.0)

    def metric_with(next_x):
        s = SMC.__new__(SMC)
        s.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in smc.__dict__.items()})
        s.add_samples(next_x)
        return s.metric()

    eps = 1e-4
    assert metric_with(x + eps * d) < metric_with(x) < metric_with(x - eps * d)


def test_smc_agents_reduce_metric():
    g = Grid((30, 30), 1.0 / 30)
    smc = SMC(g, _blob(g, [0.3, 0.7], 0.12) + _blob(g, [0.7, 0.3], 0.12), n_basis=10)
    agents = SMCAgents(smc, [[0.5, 0.5]], speed=g.dx)
    vals = []
    for t in range(400):
        agents.step()
        if t in (20, 399):
            vals.append(smc.metric())
    assert vals[1] < 0.2 * vals[0]
    assert g.contains(agents.positions).all()


def test_smc_agents_3d_reduce_metric():
    g = Grid((12, 12, 12), 1.0 / 12)
    q = np.zeros(g.shape)
    q[2:6, 2:10, 3:9] = 1.0
    smc = SMC(g, q, n_basis=5)
    agents = SMCAgents(smc, [[0.5, 0.5, 0.5]], speed=g.dx)
    agents.step()
    m0 = smc.metric()
    for _ in range(300):
        agents.step()
    assert smc.metric() < 0.3 * m0
    assert g.contains(agents.positions).all()
