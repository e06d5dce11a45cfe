"""The transcription of the authors' notebook loop (the ``notebook`` bench record)."""

from pathlib import Path

import numpy as np
import pytest

from heatfields.bench._notebook import (
    NotebookLoop,
    cubic_features,
    disk_coverage,
    eps_l2,
    notebook_cloud,
    path_length,
    poly_gradient,
)

PLATE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "plate_shapes.ply"


def test_eps_l2_closed_forms():
    g = np.array([1.0, 1.0, 0.0, 0.0])
    assert eps_l2(g, g) == pytest.approx(0.0, abs=1e-15)
    assert eps_l2(g, np.zeros(4)) == pytest.approx(1.0)  # no coverage: the whole target is missing
    # all coverage on the first target point: residual (0, 1/2) against |g| = 1/sqrt(2)
    assert eps_l2(g, np.array([3.0, 0, 0, 0])) == pytest.approx(0.5 / np.sqrt(0.5))
    # coverage off the target only: the same as none (it is a distribution, scale-free)
    assert eps_l2(g, np.array([0, 0, 5.0, 1.0])) == pytest.approx(1.0)


def test_cubic_fit_u_derivative_exact_and_v_derivative_defect():
    rng = np.random.default_rng(0)
    uv = rng.uniform(-1.0, 1.0, (20, 2))  # unit scale: pinv keeps every monomial (mm scale drops the cubic ones)
    u, v = uv[:, 0], uv[:, 1]
    assert cubic_features(u, v).shape == (20, 20)
    # a cubic without mixed u^2 v / u v^2 / u v terms: both derivatives exact at uv[0]
    f = 2.0 + 3.0 * u - 5.0 * v + 7.0 * u**2 - 4.0 * v**2 + 11.0 * u**3 + 13.0 * v**3
    gu, gv = poly_gradient(uv, f)
    u0, v0 = uv[0]
    assert gu == pytest.approx(3.0 + 14.0 * u0 + 33.0 * u0**2, rel=1e-6)
    assert gv == pytest.approx(-5.0 - 8.0 * v0 + 39.0 * v0**2, rel=1e-6)
    # f = u^2 v: d/du = 2 u v (right), d/dv = u^2; the notebook writes 2 c u v instead
    f = u**2 * v
    gu, gv = poly_gradient(uv, f)
    assert gu == pytest.approx(2 * u0 * v0, rel=1e-6)
    assert gv == pytest.approx(2 * u0 * v0, rel=1e-6)
    assert abs(gv - u0**2) > 0.1 * abs(u0**2)


def _flat_grid(n=40, s=0.0025):
    x, y = np.meshgrid(np.arange(n) * s, np.arange(n) * s)
    P = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    return P


def test_disk_coverage_straight_path_counts():
    from scipy.spatial import cKDTree

    P = _flat_grid()
    tree = cKDTree(P)
    X = np.array([[0.03, 0.05, 0.0], [0.07, 0.05, 0.0]])  # 4 cm along a grid row
    cov = disk_coverage(tree, len(P), X, 0.02, spacing=0.01, radius=0.001)  # 3 samples, 2 cm
    # radius 1 mm < spacing 2.5 mm: each sample on a grid point covers exactly that point
    assert cov.sum() == 3.0
    assert path_length(X) == pytest.approx(0.04)


def test_notebook_loop_on_a_flat_plate_moves_up_to_twice_the_speed_limit():
    P = _flat_grid()
    goal = (P[:, 0] > 0.06).astype(float)
    # Laplacian-free basis: the constant mode only (diffusion then keeps only the mean), enough
    # for the kinematics checked here
    phi = np.full((len(P), 1), 1.0 / np.sqrt(len(P) * 0.0025**2))
    loop = NotebookLoop(P, goal, np.zeros(1), phi, np.full(len(P), 0.0025**2))
    assert loop.h == pytest.approx(0.0025 * (1 + 1e-9), rel=0.03)  # mean 3-NN distance on the grid
    assert loop.dt == pytest.approx(100 * loop.h**2)
    traj, cov, _ = loop.run(P[5 * 40 + 5], 60)
    steps = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    assert steps.max() <= 0.006 + 1e-12  # x += v + a / 2 with |v| <= 3 mm, |a| <= 6 mm
    assert steps.max() > 0.003  # the defect: beyond the 3 mm speed limit
    assert np.allclose(traj[:, 2], 0.0, atol=1e-12)  # stays on the plane
    assert cov.sum() > 0


@pytest.mark.skipif(not PLATE.exists(), reason="needs ../shared/data/plate_shapes.ply")
def test_notebook_voxelisation_gives_the_notebooks_6228_points():
    P, goal = notebook_cloud(PLATE)
    assert P.shape == (6228, 3)  # the count the notebook prints for a 3 mm voxel
    assert 0 < goal.sum() < len(goal) and set(np.unique(goal)) <= {0.0, 1.0}


def test_run_to_length_stops_at_the_first_chunk_past_the_length():
    from heatfields.bench.tactile import _run_to_length
    from heatfields.ergodic import SurfaceErgodicController
    from heatfields.geometry import shapes

    pc = shapes.hemisphere(600, rng=0)
    q = (np.asarray(pc.points)[:, 0] > 0.02).astype(float) + 0.05
    c = SurfaceErgodicController(pc, q, n_eigs=30, start=0)
    step = c.agent.max_speed * c.agent.dt
    pos = _run_to_length(c, 0, 120 * step, 50)
    L = path_length(pos)
    assert pos.shape[0] % 50 == 0 and L >= 120 * step
    assert path_length(pos[:-50]) < 120 * step  # one chunk fewer would not have been enough
    # the strongest-naive stepping (full projection every step) follows the same path
    pos2 = _run_to_length(SurfaceErgodicController(pc, q, basis=c.basis, footprint_sigma=c.footprint_sigma, start=0),
                          0, 120 * step, 50, strongest=True)
    np.testing.assert_allclose(pos2, pos, atol=1e-9)
