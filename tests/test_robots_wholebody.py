"""Whole-body ergodic exploration (Algorithm 1): wrench, weights, pseudoinverse, limits, bad input, Fig. 3.3."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.ergodic.hedac import HEDAC
from heatfields.ergodic.smc import SMC
from heatfields.errors import GeometryError, InputError
from heatfields.experiments.wholebody import PlanarConfig, planar_setup, planar_targets, run_planar
from heatfields.geometry.grid import Grid
from heatfields.robots.robot import franka_panda, planar_arm
from heatfields.ergodic.wholebody import TipExplorer, WholeBodyExplorer


def _planar(q0=(0.4, 0.8, -0.6), **kw):
    grid = Grid((60, 60), 1.0 / 60)
    X = grid.centers()
    target = np.exp(-((X - [0.7, 0.6]) ** 2).sum(-1) / 0.01)
    robot = planar_arm([0.2, 0.15, 0.1], base=(0.5, 0.5))
    h = HEDAC(grid, target, alpha=(4 * grid.dx) ** 2)
    return WholeBodyExplorer(robot, h, np.array(q0), **{"active_links": ["link3"], **kw})


def test_link_wrench_matches_eq_3_5_to_3_8_on_a_linear_field():
    ex = _planar()
    g = ex.grid
    a = np.array([0.3, -0.7])
    ex.hedac.field[...] = g.centers() @ a + 2.0  # positive linear potential: gradient a everywhere
    F = ex.frames()
    T = F[3]
    x = ex.agents["link3"] @ T[:3, :3].T + T[:3, 3]
    u = x[:, :2] @ a + 2.0
    w = u / u.sum()  # local weighting (Eq. 3.6)
    com = T[:3, :3] @ ex.robot.geometry("link3").com + T[:3, 3]
    f = w[:, None] * np.r_[a, 0.0]
    m = np.cross((x - com) / ex.length_scale, f).sum(0)
    np.testing.assert_allclose(ex.link_wrench("link3", F), np.r_[f.sum(0), m], atol=1e-12)
    # uniform weighting variant
    ex.local_weighting = False
    f = np.full(len(x), 1 / len(x))[:, None] * np.r_[a, 0.0]
    np.testing.assert_allclose(ex.link_wrench("link3", F)[:3], f.sum(0), atol=1e-12)


def test_controller_solves_the_weighted_least_squares_of_eq_3_13():
    """Two active links on a 3-joint planar arm: 6 task rows, (J^T W J)^-1 J^T W v is defined."""
    ex = _planar(active_links=["link3", "link2"], coverage_links=["link3", "link2"], command="constant_speed")
    for _ in range(5):
        ex.step()
    q_before = ex.q.copy()
    info = ex.step()
    J = np.concatenate(info["jacobians"])
    v = np.concatenate(info["twists"])
    W = np.diag(np.repeat(info["link_weights"], 3))
    want = np.linalg.solve(J.T @ W @ J, J.T @ W @ v)
    qdot = info["qdot"]
    assert info["damping"] == 0.0
    # same direction (the controller rescales to the speed limit, Sec. "speed" of the module)
    np.testing.assert_allclose(qdot / np.linalg.norm(qdot), want / np.linalg.norm(want), atol=1e-9)
    assert np.max(np.abs(qdot) / ex.chain.velocity_limit) == pytest.approx(ex.speed)
    np.testing.assert_allclose(ex.q, ex.chain.clamp(q_before + qdot * ex.dt), atol=1e-14)
    # the CoM Jacobians used are the chain's geometric Jacobians (linear rows in cells)
    for name, Jl in zip(ex.active_links, info["jacobians"]):
        Jc = ex.chain.jacobian(q_before, name, ex.robot.geometry(name).com[None])[0]
        Jc[:3] /= ex.length_scale
        np.testing.assert_allclose(Jl, Jc[list(ex.robot.task_rows)], atol=1e-12)
    # link weights are volume x manipulability (Eq. 3.9-3.10), normalised to max 1
    mus = info["manipulability"]
    vols = np.array([ex.robot.geometry(n).volume for n in ex.active_links])
    np.testing.assert_allclose(info["link_weights"], vols * mus / np.max(vols * mus), rtol=1e-12)


def test_singular_configuration_is_damped_not_an_error():
    ex = _planar(q0=(0.3, 0.0, 0.0))  # stretched: the last link's CoM Jacobian is singular
    info = ex.step()
    assert info["manipulability"][0] < 1e-6  # sqrt(det(J J^T)) of a rank-2 3x3: 0 up to sqrt(rounding)
    assert info["damping"] > 0
    assert np.all(np.isfinite(ex.q)) and np.all(np.isfinite(info["qdot"]))


def test_joint_limits_are_respected():
    grid = Grid((60, 60), 1.0 / 60)
    target = np.ones(grid.shape)
    robot = planar_arm([0.2, 0.15, 0.1], base=(0.5, 0.5), lower=[-1.0, -0.5, -0.5], upper=[1.0, 0.5, 0.5])
    ex = WholeBodyExplorer(robot, HEDAC(grid, target), np.array([0.9, 0.4, -0.4]), active_links=[3], speed=1.0)
    for _ in range(150):
        ex.step()
        assert robot.chain.within_limits(ex.q)


def test_bad_input_is_refused_with_clear_errors():
    grid = Grid((20, 20), 0.02)  # 0.4 m square
    robot = planar_arm([0.2, 0.15, 0.1], base=(0.2, 0.2))
    h = HEDAC(grid, np.ones(grid.shape))
    with pytest.raises(GeometryError, match="does not contain the robot's reach"):
        WholeBodyExplorer(robot, h, np.zeros(3), active_links=["link3"])
    ex = WholeBodyExplorer(robot, h, np.zeros(3), active_links=["link3"], reach="allow")  # documented mode
    ex.step()
    assert np.all(np.isfinite(ex.q))
    with pytest.raises(InputError, match="valid links are"):
        WholeBodyExplorer(robot, h, np.zeros(3), active_links=["forearm"], reach="allow")
    with pytest.raises(InputError, match="planar robot"):
        WholeBodyExplorer(robot, HEDAC(Grid((5, 5, 5), 0.2), np.ones((5, 5, 5))), np.zeros(3), active_links=[3], reach="allow")
    with pytest.raises(InputError, match="2D grid needs a planar robot"):
        WholeBodyExplorer(franka_panda(), h, np.zeros(7), active_links=["link7"], reach="allow")
    with pytest.raises(InputError):
        WholeBodyExplorer(robot, h, np.full(3, np.nan), active_links=["link3"], reach="allow")


def test_field_continuation_outside_the_grid():
    grid = Grid((20, 20), 0.02)
    robot = planar_arm([0.2, 0.15, 0.1], base=(0.2, 0.2))
    h = HEDAC(grid, np.ones(grid.shape), alpha=(3 * grid.dx) ** 2)
    ex = WholeBodyExplorer(robot, h, np.zeros(3), active_links=["link3"], reach="allow")
    h.field[...] = 1.0 + grid.centers()[..., 1]  # varies along y only
    p = np.array([[0.5, 0.2], [0.2, 0.45]])  # right of and above the domain
    val, grad = ex._field_at(h.field, p)
    ell = np.sqrt(h.alpha)
    np.testing.assert_allclose(val[0], (1.0 + 0.2) * np.exp(-0.1 / ell), rtol=1e-12)
    # finite-difference check of the continued gradient
    eps = 1e-7
    for i in range(2):
        for ax in range(2):
            e = np.zeros(2)
            e[ax] = eps
            fd = (ex._field_at(h.field, p[i:i + 1] + e)[0] - ex._field_at(h.field, p[i:i + 1] - e)[0]) / (2 * eps)
            assert grad[i, ax] == pytest.approx(fd[0], rel=1e-5, abs=1e-9)
    assert grad[0, 0] < 0 and grad[1, 1] < 0  # pulls back towards the domain


def test_franka_whole_body_link_weights_and_exploration():
    grid = Grid((24, 24, 24), 0.02, origin=(0.25, -0.24, 0.1))
    robot = franka_panda()
    q0 = np.array([0.0, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785])
    kw = dict(active_links=["link7", "link6", "link5"], agent_spacing=0.03, reach="allow", dt=0.02, rng=0)
    ex = WholeBodyExplorer(robot, HEDAC(grid, np.ones(grid.shape), alpha=(2 * grid.dx) ** 2, n_k=3), q0, **kw)
    e0 = None
    for t in range(40):
        info = ex.step()
        if t == 0:
            e0 = ex.ergodicity()
        assert robot.chain.within_limits(ex.q)
    # link 5 is moved by 5 joints: its 6x5 Jacobian has rank 5, so sqrt(det(J J^T)) is 0 up to
    # rounding (~1e-9 here): the thesis's "negligible weight" of link 5
    assert info["link_weights"][2] < 1e-6 and np.all(info["link_weights"][:2] > 1e-3)
    assert ex.ergodicity() < e0
    ex_t = WholeBodyExplorer(robot, HEDAC(grid, np.ones(grid.shape)), q0, manipulability="translational", **kw)
    assert ex_t.step()["link_weights"][2] > 0


def test_tip_explorers_run_with_smc_and_hedac():
    grid = Grid((40, 40), 1.0 / 40)
    X = grid.centers()
    target = np.exp(-((X - [0.3, 0.3]) ** 2).sum(-1) / 0.01)
    robot = planar_arm([0.2, 0.15, 0.1], base=(0.5, 0.5))
    for driver in (SMC(grid, target, 8), HEDAC(grid, target)):
        ex = TipExplorer(robot, driver, np.array([0.1, 0.5, 0.5]))
        e = [ex.ergodicity()]
        for _ in range(200):
            ex.step()
        e.append(ex.ergodicity())
        assert np.all(np.isfinite(ex.q)) and e[1] < e[0]


# ----------------------------------------------------------------------------- Fig. 3.3
def _fine_runs(seeds, methods, n_steps=1000):
    cfg = PlanarConfig(n_steps=n_steps, record_every=n_steps)
    grid, _ = planar_setup(cfg)
    target = planar_targets(grid)["fine"]
    out = {m: [] for m in methods}
    for s in seeds:
        q0 = np.random.default_rng(1000 + s).uniform(-np.pi, np.pi, 3)
        for m in methods:
            out[m].append(run_planar(m, target, q0, cfg)["ergodicity"][-1])
    return {m: np.asarray(v) for m, v in out.items()}


def test_fig3_3_fine_target_nonstationary_beats_smc_and_passive_fast():
    """Fast variant of Fig. 3.3 (3 seeds, t = 1000): active/non-stationary has the lowest metric."""
    r = _fine_runs(range(3), ("smc", "passive", "active_nonstationary"))
    assert r["active_nonstationary"].mean() < r["smc"].mean()
    assert r["active_nonstationary"].mean() < r["passive"].mean()
    assert np.all(r["active_nonstationary"] < np.minimum(r["smc"], r["passive"]))


@pytest.mark.slow
def test_fig3_3_fine_target_quick_scale_ten_seeds():
    r = _fine_runs(range(10), ("smc", "passive", "active_stationary", "active_nonstationary"))
    assert r["active_nonstationary"].mean() < min(r["smc"].mean(), r["passive"].mean())
    assert np.mean(r["active_nonstationary"] < np.minimum(r["smc"], r["passive"])) >= 0.8


# ----------------------------------------------------------------------------- experiments / CLI
def test_experiments_registered_and_first_contact():
    from heatfields.experiments import registry
    from heatfields.experiments.wholebody import first_contact, raster_waypoints

    assert {"fig3.3", "fig3.4", "fig3.5"} <= set(registry())
    robot = franka_panda()
    qs = np.repeat(np.array([[0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]]), 5, axis=0)
    qs[3:, 0] = 0.5  # base joint turns at step 3
    F = robot.chain.fk(qs)
    on_link7_late = F[3, 7, :3, 3]  # link-7 origin at step 3 (inside its capsule)
    far = np.array([2.0, 2.0, 2.0])
    first = first_contact(robot, qs, np.array([on_link7_late, far]), radius=0.01)
    assert first[0] == 3 and first[1] == 5
    w = raster_waypoints(Grid((50, 50, 50), 0.01, origin=(0.25, -0.25, 0.05)))
    assert np.all(np.diff(w[:, 2]) >= 0)  # layers from bottom to top


def test_explore_arm_command(tmp_path):
    from heatfields.cli import main

    grid = Grid((30, 30), 1.0 / 30)
    X = grid.centers()
    target = (np.abs(np.linalg.norm(X - 0.5, axis=-1) - 0.25) < 0.04).astype(float)
    np.save(tmp_path / "ring.npy", target)
    out = tmp_path / "run"
    rc = main(["explore-arm", str(tmp_path / "ring.npy"), "--dx", str(grid.dx), "--steps", "60", "--out", str(out)])
    assert rc == 0
    out = out / "ring"
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot"] == "planar3" and summary["ergodicity_final"] < summary["ergodicity_start"]
    html = (out / "view.html").read_text()
    assert "<script src=\"http" not in html  # plotly.js embedded, no external script
    assert (out / "run.npz").is_file() and (out / "exploration.png").is_file()
    bad = target.copy()
    bad[0, 0] = np.nan
    np.save(tmp_path / "bad.npy", bad)
    assert main(["explore-arm", str(tmp_path / "bad.npy"), "--dx", "0.1", "--out", str(tmp_path / "b")]) == 2
