"""RL in local frames (Fig. 6.4D, App. B.1.2): the reach-and-track task, its shape-invariant
local observation, and (with the optional 'rl' extra) a tiny PPO run."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import InputError
from heatfields.fields import OrientationField
from heatfields.geometry import PointCloud, shapes
from heatfields.tasks.rl import Circle, CloudSurface, Polygon, ReachTask, evaluate_policy


def _local_expert(obs):
    d, g = obs
    return np.array([np.clip(g / 0.05, -1, 1) if abs(d) < 0.3 else 0.0, -np.clip(d / 0.05, -1, 1)])


@pytest.fixture(scope="module")
def cloud_surface():
    c = shapes.bent_capsule(800)
    return CloudSurface(OrientationField(PointCloud(10 * c.points, normals=c.normals), keypoints="auto"))


def test_circle_local_observation_closed_form():
    S = Circle(1.0)
    task = ReachTask(S, "local", rng=0)
    task.reset(x0=[1.5, 0.0], target=np.pi / 2)  # target at angle 90 degrees (arc length pi/2)
    np.testing.assert_allclose(task.observe(), [0.5, np.pi / 2], atol=2e-4)
    F = task.F
    np.testing.assert_allclose(F[:, 1], [1.0, 0.0], atol=1e-9)  # z outward
    np.testing.assert_allclose(F[:, 0], [0.0, 1.0], atol=1e-9)  # x counter-clockwise, the short way
    task.reset(x0=[1.5, 0.0], target=-np.pi / 4 + 2 * np.pi)
    np.testing.assert_allclose(task.F[:, 0], [0.0, -1.0], atol=1e-9)
    assert task.g == pytest.approx(np.pi / 4, abs=2e-4)
    # inside: negative distance and penetration penalty
    task.reset(x0=[0.8, 0.0], target=np.pi)
    assert task.d == pytest.approx(-0.2, abs=1e-4)
    _, r, _, _ = task.step([0.0, 0.0])
    assert r == pytest.approx(-0.1 - 5 * 0.2, abs=1e-3)


def test_reward_terms_and_reaching():
    task = ReachTask(Circle(1.0), "local", rng=0)
    task.reset(x0=[1.5, 0.0], target=0.02)
    _, r, term, _ = task.step([0.0, -1.0])  # 5 cm towards the circle: 10 x 0.05 - 0.1 - 0.01
    assert r == pytest.approx(10 * 0.05 - 0.1 - 0.01, abs=1e-6) and not term
    for _ in range(30):
        obs, r, term, trunc = task.step(_local_expert(task.observe()))
        if term:
            break
    assert term and task.reached and r > 10.0  # the one-time target reward
    with pytest.raises(InputError):
        ReachTask(Circle(), "world")
    with pytest.raises(InputError):
        task.step([1.0, 0.0, 0.0])


def test_local_policy_transfers_unchanged(cloud_surface):
    # one policy written on (d, g) and local actions reaches the target on every shape
    for S in (Circle(1.0), Polygon.rectangle(2.0, 1.2), cloud_surface):
        ev = evaluate_policy(_local_expert, S, "local", n_episodes=8, seed=1)
        assert ev["success_rate"] == 1.0 and ev["mean_abs_distance_on_surface"] < 0.03
    # the rectangle's frames at a corner region: z follows the outward direction from the corner
    R = Polygon.rectangle(2.0, 1.2)
    _, _, n, d = R.closest(np.array([1.3, 0.9]))
    np.testing.assert_allclose(n, np.array([0.3, 0.3]) / np.hypot(0.3, 0.3), atol=1e-9)
    assert d == pytest.approx(np.hypot(0.3, 0.3))
    with pytest.raises(InputError):
        ReachTask(cloud_surface, "body")


def test_ppo_smoke_trains_and_transfers():
    pytest.importorskip("gymnasium")
    pytest.importorskip("stable_baselines3")
    from heatfields.tasks.rl import make_env, train_ppo

    env = make_env(Circle(1.0), "local")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2,) and env.action_space.shape == (2,)
    model, rets = train_ppo(Circle(1.0), "local", total_timesteps=512, seed=0)
    assert len(rets) >= 1
    for S in (Circle(1.0), Polygon.rectangle(2.0, 1.2)):
        assert evaluate_policy(model, S, "local", n_episodes=5, seed=3)["success_rate"] >= 0.8


def test_fig6_4d_reports_skipped_without_the_extra(tmp_path, monkeypatch):
    import heatfields.tasks.rl as rl
    from heatfields.errors import MissingDependencyError
    from heatfields.experiments import RunContext
    from heatfields.experiments.tasks import fig6_4d

    def missing():
        raise MissingDependencyError("reinforcement learning needs the 'rl' extra (gymnasium is missing)")

    monkeypatch.setattr(rl, "require_rl", missing)
    out = fig6_4d(RunContext(tmp_path, quick=True))
    assert out["skipped"] is True and "rl" in out["reason"]
    assert "skipped" in (tmp_path / "fig6_4d_table.txt").read_text()
