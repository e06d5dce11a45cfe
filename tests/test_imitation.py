"""Tests of heatfields.imitation (thesis Ch. 5): MMD, the receding-horizon controller and its
analytic gradient, the exp-map integrator, the heat-kernel score, anisotropic diffusion,
retrieval, phase / modulator logic, environments and the closed-loop maze behaviour."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from heatfields.errors import InputError, MissingDependencyError
from heatfields.imitation import (
    AdaptiveErgodicImitation,
    AnisotropicDiffusion,
    ControllerConfig,
    CoverageMemory,
    DemonstrationSet,
    DiffusionConfig,
    DiffusionModulator,
    ImitationConfig,
    KinematicPegInHole,
    Maze,
    MazeLayout,
    MMDErgodicController,
    MujocoPegInHole,
    PhaseEstimator,
    ReplayPolicy,
    RetrievalPolicy,
    SMCPolicy,
    heat_kernel_score,
    heat_kernel_score_reference,
    integrate_twists,
    maze_demonstrations,
    mismatched_hole,
    mmd2,
    mmd2_grad,
    run_maze_episode,
)
from heatfields.imitation import _kernels as nb
from heatfields.imitation.maze import PLANAR_AXES, PLANAR_MASK
from heatfields.lie import SE3HeatKernel, make_pose, se3_exp, so3_exp

RNG = np.random.default_rng


def random_poses(rng, n, scale=0.2, rot=0.5):
    xi = np.concatenate([scale * rng.normal(size=(n, 3)), rot * rng.normal(size=(n, 3))], axis=1)
    return se3_exp(xi)


# ---------------------------------------------------------------- MMD
def test_mmd_of_a_set_with_itself_is_zero_and_gradient_matches_fd():
    rng = RNG(0)
    k = SE3HeatKernel(0.05, d_rot=2.0)
    X, Y = random_poses(rng, 7), random_poses(rng, 9)
    assert abs(mmd2(X, X, k)) < 1e-13
    assert mmd2(X, Y, k) > 0
    w = rng.uniform(0.5, 1.5, 7)
    assert abs(mmd2(X, X, k, x_weights=w, y_weights=w)) < 1e-13
    # the gradient of MMD^2(X, X') at X' = X vanishes (a minimum)
    np.testing.assert_allclose(mmd2_grad(X, X.copy(), k), 0.0, atol=1e-12)
    g = mmd2_grad(X, Y, k, x_weights=w)
    eps = 1e-6
    for i in (0, 3, 6):
        for j in range(6):
            d = np.zeros(6)
            d[j] = eps
            Xp, Xm = X.copy(), X.copy()
            Xp[i] = X[i] @ se3_exp(d)
            Xm[i] = X[i] @ se3_exp(-d)
            fd = (mmd2(Xp, Y, k, x_weights=w) - mmd2(Xm, Y, k, x_weights=w)) / (2 * eps)
            assert g[i, j] == pytest.approx(fd, abs=1e-8)


# ---------------------------------------------------------------- controller
def _controller_problem(normalization="thesis", rot=True, seed=1, memory_weighting="uniform"):
    rng = RNG(seed)
    k = SE3HeatKernel(0.05, d_rot=2.0)
    mask = (True,) * 6 if rot else PLANAR_MASK
    ctl = MMDErgodicController(k, ControllerConfig(horizon=5, dt=0.2, w_ctrl=0.05, memory_length=8, dof_mask=mask,
                                                   normalization=normalization, memory_weighting=memory_weighting,
                                                   coverage_subsample=25))
    X0 = random_poses(rng, 1)[0]
    Q = X0 @ random_poses(rng, 25, 0.3, 0.4)
    for _ in range(11):  # overfills the ring buffer
        ctl.observe(X0 @ random_poses(rng, 1, 0.2, 0.3)[0])
    U = 0.5 * rng.normal(size=(5, 6))
    return ctl, X0, Q, U


@pytest.mark.parametrize("normalization,weighting", [("thesis", "uniform"), ("union", "uniform"), ("union", "target")])
def test_controller_objective_matches_numpy_reference(normalization, weighting):
    """The compiled objective (Eq. 5.11-5.12) equals the plain numpy version built from lie.*
    (the SO(3) factor is tabulated: relative error ~1e-9)."""
    ctl, X0, Q, U = _controller_problem(normalization, memory_weighting=weighting)
    J, g = ctl.objective(U, X0, Q)
    Jr, gr = ctl.objective_reference(U, X0, Q)
    assert J == pytest.approx(Jr, rel=1e-7, abs=1e-9)
    np.testing.assert_allclose(g, gr, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("normalization,rot", [("thesis", True), ("union", True), ("thesis", False)])
def test_controller_gradient_matches_finite_differences(normalization, rot):
    ctl, X0, Q, U = _controller_problem(normalization, rot)
    J, g = ctl.objective(U, X0, Q)
    eps = 1e-6
    for h in range(U.shape[0]):
        for j in range(6):
            d = np.zeros_like(U)
            d[h, j] = eps
            fd = (ctl.objective(U + d, X0, Q)[0] - ctl.objective(U - d, X0, Q)[0]) / (2 * eps)
            assert g[h, j] == pytest.approx(fd, abs=2e-8), (h, j)


def test_plan_decreases_cost_and_respects_speed_limits():
    ctl, X0, Q, _ = _controller_problem()
    J0, _ = ctl.objective(np.zeros((5, 6)), X0, Q)
    plan = ctl.plan(X0, Q)
    assert plan.cost < J0
    assert np.all(np.linalg.norm(plan.controls[:, :3], axis=1) <= ctl.config.v_max + 1e-12)
    assert np.all(np.linalg.norm(plan.controls[:, 3:], axis=1) <= ctl.config.w_max + 1e-12)
    np.testing.assert_allclose(plan.poses, integrate_twists(X0, plan.controls, ctl.config.dt), atol=1e-12)
    assert 0.0 < plan.coverage and 0.0 < plan.target_self <= 1.0
    # masked components stay zero
    ctl2, X0, Q, _ = _controller_problem(rot=False)
    p2 = ctl2.plan(make_pose(p=X0[:3, 3]), Q)
    np.testing.assert_array_equal(p2.controls[:, 2:], 0.0)


def test_integrator_stays_on_se3():
    """X_{h+1} = X_h Exp(u dt) keeps orthonormal rotations over long horizons of large twists,
    and the compiled rollout equals the numpy one."""
    rng = RNG(2)
    U = 3.0 * rng.normal(size=(500, 6))
    X = integrate_twists(np.eye(4), U, 0.05)
    R = X[:, :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(X[:, 3], np.broadcast_to([0, 0, 0, 1.0], (501, 4)))
    P, Rn = np.empty((501, 3)), np.empty((501, 3, 3))
    nb.rollout(np.zeros(3), np.eye(3), U, 0.05, P, Rn, np.empty((500, 3, 3)), np.empty((500, 3)))
    np.testing.assert_allclose(P, X[:, :3, 3], atol=1e-10)
    np.testing.assert_allclose(Rn, R, atol=1e-12)
    np.testing.assert_allclose(X[3], se3_exp(U[0] * 0.05) @ se3_exp(U[1] * 0.05) @ se3_exp(U[2] * 0.05), atol=1e-14)


def test_compiled_right_jacobian_matches_lie():
    from heatfields.lie import se3_right_jacobian

    rng = RNG(3)
    for xi in [rng.normal(size=6), 1e-8 * rng.normal(size=6), np.r_[rng.normal(size=3), 3.0 * np.array([0, 0, 1.0])]]:
        out = np.empty((6, 6))
        nb.se3_right_jacobian(xi, out)
        np.testing.assert_allclose(out, se3_right_jacobian(xi), atol=1e-13)


def test_coverage_memory_ring_buffer():
    mem = CoverageMemory(3)
    for i in range(5):
        mem.push(make_pose(p=[i, 0, 0]))
    assert mem.count == 3
    np.testing.assert_array_equal(mem.poses()[:, 0, 3], [2.0, 3.0, 4.0])  # oldest first
    mem.clear()
    assert mem.count == 0 and mem.poses().shape == (0, 4, 4)


# ---------------------------------------------------------------- target particles
def test_heat_kernel_score_single_point_closed_form_and_fd():
    """Score of one kernel = grad log k: -(p - x)/(2 tau) in translation; matches the numpy
    reference and central differences of log sum_c k(q, x_c) for a mixture."""
    rng = RNG(4)
    k = SE3HeatKernel(0.02, d_rot=3.0)
    x = random_poses(rng, 1)[0]
    q = x @ random_poses(rng, 6, 0.1, 0.3)
    s = heat_kernel_score(q, x[None], k)
    np.testing.assert_allclose(s[:, :3], -(q[:, :3, 3] - x[:3, 3]) / (2 * 0.02), rtol=1e-12)
    gp, gr = k.grad(q, x)
    np.testing.assert_allclose(s[:, 3:], gr / k(q, x)[:, None], rtol=1e-6, atol=1e-8)
    C = x @ random_poses(rng, 12, 0.1, 0.3)
    s = heat_kernel_score(q, C, k)
    np.testing.assert_allclose(s, heat_kernel_score_reference(q, C, k), rtol=1e-6, atol=1e-7)
    logp = lambda Q: np.log(k(Q[:, None], C[None]).sum(axis=1))  # noqa: E731
    eps = 1e-6
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        qp, qm = q.copy(), q.copy()
        qp[:, :3, 3] += d
        qm[:, :3, 3] -= d
        np.testing.assert_allclose(s[:, j], (logp(qp) - logp(qm)) / (2 * eps), rtol=1e-6, atol=1e-5)
        qp, qm = q.copy(), q.copy()
        qp[:, :3, :3] = q[:, :3, :3] @ so3_exp(d)
        qm[:, :3, :3] = q[:, :3, :3] @ so3_exp(-d)
        np.testing.assert_allclose(s[:, 3 + j], (logp(qp) - logp(qm)) / (2 * eps), rtol=1e-5, atol=1e-5)


def test_score_far_particles_do_not_divide_by_zero():
    k = SE3HeatKernel(1e-4)
    C = make_pose(p=np.zeros((3, 3)) + np.arange(3)[:, None] * [0.01, 0, 0])
    q = make_pose(p=[[50.0, 0.0, 0.0]])
    s = heat_kernel_score(q, C, k)
    assert np.all(np.isfinite(s)) and s[0, 0] < 0  # pulled back toward the chunk


def test_anisotropic_diffusion_covariance_matches_coefficients():
    """Pure diffusion (no drift, no floor) from a straight chunk: the particle covariance is
    2 K dtau (D_par t t^T + D_perp (I - t t^T)) = diag(parallel^2, perp^2, perp^2)."""
    k = SE3HeatKernel(0.01)
    cfg = DiffusionConfig(n_particles=40000, n_steps=4, temperature=0.0, perp_spread=0.2, parallel_spread=0.05,
                          end_ratio=1.0, rotation=False)
    diff = AnisotropicDiffusion(k, cfg)
    P = np.zeros((31, 3))
    P[:, 0] = np.linspace(-1.5, 1.5, 31)  # long straight chunk along x: tangent = e_x everywhere
    chunk = make_pose(p=P)
    Dpar, Dperp, _, _ = diff.coefficients(1.0, np.array([0.5]))
    tp = diff.generate(chunk[None], 1.0, rng=5, drift=False)
    # generate() first draws the start points with the same generator: replay that draw
    idx = np.random.default_rng(5).integers(0, 31, size=cfg.n_particles)
    disp = tp.poses[:, :3, 3] - P[idx]
    cov = np.cov(disp.T)
    K, dtau = cfg.n_steps, diff.dtau
    expected = np.diag([2 * K * dtau * Dpar[0], 2 * K * dtau * Dperp[0], 2 * K * dtau * Dperp[0]])
    np.testing.assert_allclose(np.diag(expected), [0.05**2, 0.2**2, 0.2**2], rtol=1e-12)
    # sampling error of a variance with n = 40000 is ~0.7%; 4% is > 5 sigma
    np.testing.assert_allclose(np.diag(cov), np.diag(expected), rtol=0.04)
    assert abs(cov[0, 1]) < 0.04 * 0.05 * 0.2 and abs(cov[1, 2]) < 0.04 * 0.2**2
    # planar axes: no motion along z; rotations untouched
    diff2 = AnisotropicDiffusion(k, DiffusionConfig(n_particles=500, translation_axes=PLANAR_AXES, rotation=False))
    tp2 = diff2.generate(chunk[None], 1.0, rng=6)
    np.testing.assert_array_equal(tp2.poses[:, 2, 3], 0.0)
    np.testing.assert_array_equal(tp2.poses[:, :3, :3], np.broadcast_to(np.eye(3), (500, 3, 3)))


def test_diffusion_modulation_widens_particles_and_time_decay():
    """Larger theta spreads particles more; with end_ratio < 1 chunk starts diffuse more than ends."""
    k = SE3HeatKernel(0.01)
    diff = AnisotropicDiffusion(k, DiffusionConfig(n_particles=4000, translation_axes=PLANAR_AXES, rotation=False,
                                                   end_ratio=0.1))
    P = np.zeros((31, 3))
    P[:, 0] = np.linspace(0.0, 0.6, 31)
    chunk = make_pose(p=P)[None]
    spreads = [np.std(diff.generate(chunk, th, rng=7).poses[:, 1, 3]) for th in (0.0, 0.5, 1.0)]
    assert spreads[0] < spreads[1] < spreads[2]
    tp = diff.generate(chunk, 1.0, rng=8)
    y, s = tp.poses[:, 1, 3], tp.s
    assert np.std(y[s < 0.3]) > 1.5 * np.std(y[s > 0.7])
    Dpar, Dperp, Drot, beta = diff.coefficients(0.0, np.array([0.0, 1.0]))
    np.testing.assert_allclose(Dperp, diff.config.temperature * diff.config.beta0)


# ---------------------------------------------------------------- retrieval, phase, modulator
def _line_demo(n, y=0.0):
    P = np.zeros((n, 3))
    P[:, 0] = np.linspace(0, 1, n)
    P[:, 1] = y
    return make_pose(p=P)


def test_retrieval_returns_nearest_chunks_with_padding():
    ds = DemonstrationSet([_line_demo(11, 0.0), _line_demo(21, 0.5)])
    r = ds.retrieve([0.92, 0.05, 0.0], n=2, horizon=3)
    assert r.chunks.shape == (2, 4, 4, 4)
    assert r.demo[0] == 0 and r.index[0] == 9
    np.testing.assert_allclose(r.chunks[0, :, 0, 3], [0.9, 1.0, 1.0, 1.0])  # padded with the last pose
    assert r.phase[0] == pytest.approx(0.9)
    assert np.all(np.diff(r.distance) >= 0)
    u = ds.retrieve([0.5, 0.1, 0.0], n=2, horizon=2, unique_demos=True)
    assert sorted(u.demo.tolist()) == [0, 1]
    pol = RetrievalPolicy(ds, n_neighbors=3, horizon=4)
    assert pol([0.0, 0.0, 0.0]).chunks.shape == (3, 5, 4, 4)


def test_phase_estimator_stagnation_and_resync():
    ph = PhaseEstimator(rate=0.1, tolerance=0.15)
    states = [ph.update(s) for s in (0.0, 0.1, 0.2, 0.2, 0.2, 0.2, 0.2)]
    assert [st.stagnating for st in states] == [False, False, False, False, True, True, True]
    assert [st.counter for st in states[-3:]] == [1, 2, 3]
    frozen = states[-1].s_target
    assert states[-2].s_target == frozen  # the target phase stops while stagnating
    st = ph.update(0.35)  # progress again: counter resets, target advances
    assert st.counter == 0 and ph.s_target > frozen
    st = ph.update(0.9)  # far ahead of the target: re-synchronised, not stagnating
    assert not st.stagnating and ph.s_target == pytest.approx(1.0)


def test_diffusion_modulator_properties():
    m = DiffusionModulator(k_up=1.0, k_down=2.0, c_sat=5, rho_on=0.5)
    assert m.theta == 0.0
    for _ in range(50):
        m.update(0, 1.0, 0.1)
    assert m.theta == 0.0  # progressing: no exploration
    for _ in range(10):
        m.update(20, 0.0, 0.1)
    assert m.theta == 0.0  # stuck but the target is not yet covered: the gate stays closed
    thetas = [m.update(c, 1.0, 0.1) for c in range(1, 200)]
    assert np.all(np.diff(thetas) >= 0) and 0.9 < thetas[-1] <= 1.0
    before = m.theta
    after = [m.update(0, 1.0, 0.1) for _ in range(20)]
    assert after[-1] < 0.1 * before and np.all(np.diff(after) <= 0)
    assert m.rate(0, 1.0) <= 0


# ---------------------------------------------------------------- bad input
def test_bad_inputs_raise_clear_errors():
    with pytest.raises(InputError, match="empty"):
        DemonstrationSet([])
    bad = _line_demo(5)
    bad[2, :3, :3] = np.diag([1.0, 2.0, 1.0])
    with pytest.raises(InputError, match="not rotations"):
        DemonstrationSet([bad])
    nan = _line_demo(5)
    nan[1, 0, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        DemonstrationSet([nan])
    with pytest.raises(InputError, match="T >= 2"):
        DemonstrationSet([_line_demo(1)])
    ds = DemonstrationSet([_line_demo(5)])
    for bad_h in (0, -3):
        with pytest.raises(InputError, match="horizon"):
            ControllerConfig(horizon=bad_h).validated()
        with pytest.raises(InputError, match="horizon"):
            ds.retrieve([0, 0, 0], horizon=bad_h)
        with pytest.raises(InputError, match="horizon"):
            RetrievalPolicy(ds, horizon=bad_h)
        with pytest.raises(InputError, match="chunk_horizon"):
            AdaptiveErgodicImitation(ds, SE3HeatKernel(0.01), config=ImitationConfig(chunk_horizon=bad_h))
    with pytest.raises(InputError, match="dof_mask"):
        MMDErgodicController(SE3HeatKernel(0.01), ControllerConfig(dof_mask=(False,) * 6))
    k = SE3HeatKernel(0.01)
    diff = AnisotropicDiffusion(k)
    chunk = _line_demo(4)
    chunk[1, :3, :3] *= 1.5
    with pytest.raises(InputError, match="not rotations"):
        diff.generate(chunk[None], 0.5, rng=0)
    with pytest.raises(InputError, match="theta"):
        diff.generate(_line_demo(4)[None], 1.5, rng=0)
    ctl = MMDErgodicController(k, ControllerConfig(horizon=3))
    with pytest.raises(InputError, match="particles"):
        ctl.plan(np.eye(4), np.zeros((0, 4, 4)))
    with pytest.raises(InputError, match="shape"):
        ctl.objective(np.zeros((4, 6)), np.eye(4), _line_demo(3))
    with pytest.raises(InputError):
        MazeLayout(gap_width=0.01, agent_radius=0.01)


# ---------------------------------------------------------------- environments
def test_maze_collisions_never_enter_walls_and_slide():
    maze = Maze(MazeLayout(), friction=0.0)
    rng = RNG(9)
    p = np.array(maze.layout.start)
    for _ in range(3000):
        p = maze.move(p, rng.normal(scale=0.03, size=2))
        assert not maze.collides(p)
    # pushing diagonally into the first wall below the gap: x stops at the face, y slides
    L = maze.layout
    face = L.walls_x[0] - 0.5 * L.wall_thickness - L.agent_radius
    q = maze.move([face - 0.001, 0.2], [0.05, 0.02])
    assert q[0] == pytest.approx(face, abs=1e-6) and q[1] == pytest.approx(0.22)
    # tunnelling through a thin wall in one large step is impossible
    q = maze.move([face - 0.001, 0.2], [0.5, 0.0])
    assert q[0] < face + 1e-6


def test_smc_baseline_reduces_its_ergodic_metric():
    rng = RNG(10)
    target = rng.normal([0.5, 0.5], 0.12, size=(2000, 2)).clip(0.01, 0.99)
    smc = SMCPolicy(target, n_basis=10, v_max=0.2, dt=0.1)
    maze = Maze(MazeLayout(walls_x=(0.99,), gap_centers=(0.5,), gap_width=0.5, start=(0.1, 0.1), goal=(0.5, 0.5)))
    X = make_pose(p=[0.1, 0.1, 0.0])
    early = None
    for t in range(1500):
        X = maze.step_pose(X, smc.act(X), 0.1)
        if t == 50:
            early = smc.ergodicity()
    assert smc.ergodicity() < 0.2 * early


def test_peg_kinematics_block_and_insert():
    env = KinematicPegInHole(mismatched_hole([0.004, 0.0], [0.0, 0.0]))
    X = env.reset()
    down = np.array([0, 0, -0.01, 0, 0, 0])
    for _ in range(100):
        X = env.step(X, down, 0.1)
    assert env.errors(X)["depth"] == pytest.approx(0.0, abs=1e-12) and not env.inserted(X)  # blocked on the surface
    X = make_pose(p=[0.0035, 0.0, 0.001])  # within the chamfer: guided in
    for _ in range(60):
        X = env.step(X, down, 0.1)
    assert env.inserted(X) and env.errors(X)["lateral"] <= env.config.clearance + 1e-12
    R = X[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    tilted = KinematicPegInHole(mismatched_hole([0.0, 0.0], [np.deg2rad(8.0), 0.0]))
    X = tilted.reset()
    for _ in range(100):
        X = tilted.step(X, down, 0.1)
    assert not tilted.inserted(X)  # 8 deg misaligned: jams at the entrance


def test_mujoco_is_an_optional_extra():
    try:
        import mujoco  # noqa: F401
    except ImportError:
        with pytest.raises(MissingDependencyError, match=r"heatfields\[sim\]"):
            MujocoPegInHole()
    else:  # simulated: aligned peg goes in, a peg far off the opening rests on the block
        down = np.array([0, 0, -0.01, 0, 0, 0])
        env = MujocoPegInHole()
        X = env.reset()
        for _ in range(60):
            X = env.step(X, down, 0.1)
        assert env.inserted(X)
        far = MujocoPegInHole(mismatched_hole([0.03, 0.0], [0.0, 0.0]))
        X = far.reset()
        for _ in range(60):
            X = far.step(X, down, 0.1)
        assert not far.inserted(X) and X[2, 3] > -0.002


# ---------------------------------------------------------------- closed loop (quick)
def _maze_policy(ds):
    return AdaptiveErgodicImitation(
        ds, SE3HeatKernel(0.01),
        controller=ControllerConfig(horizon=10, dt=0.1, v_max=0.15, w_ctrl=1e-2, memory_length=100, dof_mask=PLANAR_MASK),
        diffusion=DiffusionConfig(translation_axes=PLANAR_AXES, rotation=False),
        config=ImitationConfig(n_neighbors=5, chunk_horizon=15),
    )


@pytest.fixture(scope="module")
def maze_setup():
    layout = MazeLayout()
    return layout, maze_demonstrations(layout, 5, rng=0)


def test_nominal_maze_tracks_demonstration_to_goal_every_trial(maze_setup):
    layout, ds = maze_setup
    pol = _maze_policy(ds)
    free_play = 0.5 * layout.gap_width - layout.agent_radius
    for seed in range(3):  # with wall friction (mu = 0.5): a wall contact would stall it
        res = run_maze_episode(pol, Maze(layout, friction=0.5), max_steps=400, rng=seed, reference=ds)
        assert res.success, f"trial {seed} did not reach the goal"
        # it tracks: never touches a wall, and inside the apertures it stays within the free play
        # of the demonstrations (between the walls it may round the demonstrated corners)
        assert res.contacts == 0 and res.contact_steps == 0 and res.contact_time == 0.0
        assert res.aperture_deviation < free_play
        assert res.max_deviation < 0.05


def test_displaced_gaps_explore_and_beat_replay(maze_setup):
    """Gaps shifted beyond the free play of the aperture block pure replay by construction;
    adaptive ergodic imitation explores and gets through more often (Fig. 5.9) in the
    frictionless contact model (with wall friction it stalls against the wall: see docs)."""
    layout, ds = maze_setup
    pol, replay = _maze_policy(ds), ReplayPolicy(ds, dt=0.1, v_max=0.15)
    ours, base = 0, 0
    for i, off in enumerate(([0.06, -0.05], [-0.07, 0.06], [0.05, 0.07])):
        maze = Maze(layout.shifted(off), friction=0.0)
        base += run_maze_episode(replay, maze, max_steps=600, rng=i).success
        res = run_maze_episode(pol, maze, max_steps=600, rng=i)
        ours += res.success
        if res.success:
            assert res.theta.max() > 0.0  # it had to switch to exploration
    assert base == 0
    assert ours >= 2


def test_compiled_kernels_run_as_plain_python():
    """With HEATFIELDS_DISABLE_NUMBA=1 the same kernels run as Python and agree with the compiled ones."""
    code = textwrap.dedent(
        """
        import numpy as np
        from heatfields.lie import SE3HeatKernel, se3_exp
        from heatfields.imitation import MMDErgodicController, ControllerConfig
        rng = np.random.default_rng(0)
        ctl = MMDErgodicController(SE3HeatKernel(0.05), ControllerConfig(horizon=3, memory_length=4))
        X0 = np.eye(4)
        Q = se3_exp(0.3 * rng.normal(size=(6, 6)))
        ctl.observe(se3_exp(0.2 * rng.normal(size=6)))
        J, g = ctl.objective(0.3 * rng.normal(size=(3, 6)), X0, Q)
        print(repr(J), repr(g.ravel().tolist()))
        """
    )
    env = dict(os.environ, HEATFIELDS_DISABLE_NUMBA="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    J_py, g_py = out.strip().split(" ", 1)
    out2 = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    J_nb, g_nb = out2.strip().split(" ", 1)
    assert float(J_py) == pytest.approx(float(J_nb), rel=1e-12)
    np.testing.assert_allclose(eval(g_py), eval(g_nb), rtol=1e-10, atol=1e-14)


def test_library_maze_policy_is_the_documented_planar_pipeline(maze_setup):
    """heatfields.imitation.maze_policy (moved from the experiments) builds the pipeline of the
    closed-loop tests above: tau 0.01, H_p 10, T_m 100, dt 0.1, 0.15 m/s, planar mask, M 200."""
    from heatfields.imitation import maze_policy

    _, ds = maze_setup
    pol, ref = maze_policy(ds), _maze_policy(ds)
    assert pol.kernel.tau == ref.kernel.tau == 0.01
    assert pol.controller.config == ref.controller.config
    assert pol.diffusion.config == ref.diffusion.config and pol.diffusion.config.n_particles == 200
    assert pol.config == ref.config
    assert maze_policy(ds, fixed_theta=0.3, unique_demos=True).config.fixed_theta == 0.3
