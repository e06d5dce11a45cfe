"""Smooth whole-body commands: limits, reversals, floor / self-collision barrier; explore-arm on URDF + cloud."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from heatfields.ergodic.arm_command import SmoothJointCommand, motion_statistics
from heatfields.experiments.wholebody import FrankaConfig, franka_config_explorer, franka_setup, sample_franka_configurations
from heatfields.robots import franka_panda
from heatfields.robots.collision import clearances, collision_pairs


def _run(command, n_steps, seed=3):
    cfg = FrankaConfig(command=command)
    grid, robot, agents = franka_setup(cfg)
    q0 = sample_franka_configurations(robot, grid, 1, np.random.default_rng(seed))[0]
    ex = franka_config_explorer(cfg, grid, robot, agents, q0, ["link7", "link6", "link5"])
    qs = [ex.q.copy()]
    for _ in range(n_steps):
        ex.step()
        qs.append(ex.q.copy())
    return ex, robot, np.asarray(qs), cfg


def test_franka_smooth_run_respects_limits_no_reversals_no_floor_contact():
    ex, robot, qs, cfg = _run("smooth", 160)
    m = motion_statistics(qs, cfg.dt, robot, point=(0.0, 0.0, 0.107))
    assert m["acceleration_exceed_fraction"] == 0.0  # 100% of steps within the Franka acceleration limits
    assert m["jerk_exceed_fraction"] == 0.0
    assert m["flange_reversal_fraction"] < 0.05
    assert m["min_floor_clearance"] > 0.0  # no link capsule below the floor
    v = np.diff(qs, axis=0) / cfg.dt
    assert np.all(np.abs(v) <= robot.chain.velocity_limit * (1 + 1e-9))
    assert np.all(robot.chain.within_limits(qs))
    assert m["mean_joint_speed_fraction"] > 0.05  # it does explore
    # the thesis's constant-speed command on the same start violates the acceleration limits
    _, _, qc, _ = _run("constant_speed", 60)
    assert motion_statistics(qc, cfg.dt, robot)["acceleration_exceed_fraction"] > 0.2


def test_rate_limiter_brakes_before_joint_limits_and_follows_a_constant_demand():
    robot = franka_panda()
    cmd = SmoothJointCommand(robot, 0.05, floor=None, self_collision=False, time_constant=0.0, gain=1.0)
    q = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 2.5])
    want = np.array([0, 0, 0, 0, 0, 0, 2.0])  # joint 7 pushed towards its upper limit 2.8973
    dt, prev_v, prev_a = 0.05, np.zeros(7), np.zeros(7)
    for _ in range(60):
        v, _ = cmd(q, want, robot.chain.fk(q))
        a = (v - prev_v) / dt
        assert np.all(np.abs(a) <= robot.chain.acceleration_limit * (1 + 1e-12))
        assert np.all(np.abs(a - prev_a) / dt <= robot.chain.jerk_limit * (1 + 1e-12))
        prev_v, prev_a = v, a
        q = q + v * dt
        assert q[6] <= robot.chain.upper[6] + 1e-12  # stops at the limit without a clamp
    assert q[6] == pytest.approx(robot.chain.upper[6], abs=2e-3) and abs(prev_v[6]) < 0.1
    # far from limits a constant demand is reached after ramping at the acceleration limit
    cmd.reset()
    q = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
    for _ in range(10):
        v, _ = cmd(q, np.array([1.0, 0, 0, 0, 0, 0, 0]), robot.chain.fk(q))
    assert v[0] == pytest.approx(1.0)


def test_floor_barrier_keeps_a_link_above_the_floor():
    robot = franka_panda()
    cmd = SmoothJointCommand(robot, 0.05, gain=1.0, time_constant=0.0)
    q = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 1.8, 0.0])
    J = robot.chain.point_jacobian(robot.chain.fk(q), 7, robot.chain.fk(q)[7, :3, 3])[0]
    down = -np.linalg.pinv(J)[:, 2]  # joint direction that lowers the flange
    low = np.inf
    for _ in range(200):
        F = robot.chain.fk(q)
        v, _ = cmd(q, 2.0 * down / np.max(np.abs(down) / robot.chain.velocity_limit), F)
        q = robot.chain.clamp(q + v * 0.05)
        low = min(low, min(h for _, h, _ in clearances(robot, robot.chain.fk(q), floor=0.0, pairs=())))
    assert low > 0.0


def test_self_collision_pairs_skip_adjacent_links_and_gradients_match_finite_differences():
    robot = franka_panda()
    pairs = collision_pairs(robot)
    idx = robot.chain.link_index
    assert pairs and all(idx(b) - idx(a) >= 2 for a, b in pairs)
    q = np.array([0.3, 0.4, -0.2, -2.0, 0.5, 1.2, 0.3])
    cons = clearances(robot, robot.chain.fk(q), floor=0.0, pairs=pairs)
    eps = 1e-6
    for k in range(0, len(cons), 4):
        lab, h, g = cons[k]
        fd = []
        for e in np.eye(7):
            hp = [c[1] for c in clearances(robot, robot.chain.fk(q + eps * e), floor=0.0, pairs=pairs) if c[0] == lab][0]
            hm = [c[1] for c in clearances(robot, robot.chain.fk(q - eps * e), floor=0.0, pairs=pairs) if c[0] == lab][0]
            fd.append((hp - hm) / (2 * eps))
        np.testing.assert_allclose(g, fd, atol=1e-5)


def _sphere_cloud(path, center, r=0.08, n=600):
    rng = np.random.default_rng(0)
    P = rng.normal(size=(n, 3))
    P = center + r * P / np.linalg.norm(P, axis=1, keepdims=True)
    path.write_text("\n".join(" ".join(f"{v:.6f}" for v in p) for p in P) + "\n")


def test_explore_arm_urdf_cloud_end_to_end_and_unreachable_exits_fast(tmp_path):
    from heatfields.cli import main
    from heatfields.robots import bundled_urdf

    cloud = tmp_path / "ball.xyz"
    _sphere_cloud(cloud, np.zeros(3))
    out = tmp_path / "run"
    rc = main(["explore-arm", "--urdf", str(bundled_urdf("panda")), "--cloud", str(cloud), "--steps", "40", "--dx", "0.02",
               "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "ball" / "summary.json").read_text())
    assert s["robot"] == "franka_panda" and s["command"] == "smooth"
    assert s["active_links"] == ["panda_link5", "panda_link6", "panda_link7"]
    assert s["motion"]["acceleration_exceed_fraction"] == 0.0 and s["motion"]["min_floor_clearance"] > 0
    t0 = time.perf_counter()
    rc = main(["explore-arm", "--robot", "ur5", "--cloud", str(cloud), "--place", "3", "0", "0.3", "--out", str(tmp_path / "far")])
    assert rc == 2 and time.perf_counter() - t0 < 5.0
    assert main(["explore-arm", "--out", str(tmp_path / "none")]) == 2  # no target at all


def test_explore_arm_on_a_real_scan(tmp_path, shared_data):
    from heatfields.cli import main

    out = tmp_path / "bunny"
    rc = main(["explore-arm", "--robot", "panda", "--cloud", str(shared_data / "bun270_X.ply"), "--steps", "30", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "bun270_X" / "summary.json").read_text())
    assert s["motion"]["acceleration_exceed_fraction"] == 0.0
    # the meshed Panda with agents on its link meshes runs the same scan
    out = tmp_path / "bunny_meshes"
    rc = main(["explore-arm", "--robot", "panda_meshes", "--agent-surface", "mesh", "--cloud",
               str(shared_data / "bun270_X.ply"), "--steps", "30", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "bun270_X" / "summary.json").read_text())
    assert s["motion"]["acceleration_exceed_fraction"] == 0.0 and s["motion"]["min_floor_clearance"] > 0
    tc = s["target_coverage_final"]
    assert 0 < tc["target_mass_touched"] <= 1 and 0 <= tc["coverage_mass_on_target"] < 1


def test_target_coverage_ignores_off_target_coverage_and_matches_eq_3_14_on_the_support():
    from heatfields.ergodic import HEDAC
    from heatfields.ergodic.metrics import normalized_ergodicity
    from heatfields.ergodic.wholebody import WholeBodyExplorer
    from heatfields.geometry.grid import Grid
    from heatfields.robots import load_bundled

    robot = load_bundled("panda")
    grid = Grid((20, 20, 20), 0.03, origin=(0.2, -0.3, 0.0))
    target = np.zeros(grid.shape)
    target[5:8, 5:8, 5:8] = np.arange(1, 28).reshape(3, 3, 3)  # a small marked block
    h = HEDAC(grid, target, alpha=4 * grid.dx**2, n_k=1)
    ex = WholeBodyExplorer(robot, h, np.array([0, 0, 0, -1.5, 0, 1.5, 0]), active_links=["panda_link7"], reach="allow")
    p = target / target.sum()
    h.coverage.raw[...] = 0.0
    tc = ex.target_coverage()  # nothing covered: |p|_2, nothing touched
    assert tc["ergodicity_on_target"] == pytest.approx(np.linalg.norm(p)) and tc["target_mass_touched"] == 0.0
    # coverage proportional to the target on its cells, plus 99 times as much elsewhere
    h.coverage.raw[...] = 3.0 * target
    h.coverage.raw[0:4] += 99 * 3.0 * target.sum() / h.coverage.raw[0:4].size
    tc = ex.target_coverage()
    assert tc["ergodicity_on_target"] == pytest.approx(0.0, abs=1e-15)
    assert tc["target_mass_touched"] == 1.0 and tc["coverage_mass_on_target"] == pytest.approx(0.01)
    # Eq. 3.14 over the whole grid stays near |p|_2 (the dilution the on-target numbers avoid)
    assert normalized_ergodicity(target, h.coverage.raw) == pytest.approx(0.99 * np.linalg.norm(p), rel=1e-9)
