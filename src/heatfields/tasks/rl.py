"""Reinforcement learning in local frames (thesis Sec. 6.3.3, Fig. 6.4D, App. B.1.2).

Task: reach a closed surface and track it (surface distance 0) to a target point on it. The
policy sees and acts either

* in **local frames** (the orientation field with its keypoint at the target): observation
  ``(d, g)`` = signed surface distance and geodesic distance along the surface to the target,
  action ``(a_x, a_z)`` along local x (tangent, towards the target) and local z (normal); or
* in a **body frame** fixed to the object: observation = tool position and target position
  relative to the object's centre, action = a world-axis velocity.

The local observation and action are intrinsic, so a local policy trained on a circle applies
unchanged to a rectangle or to a 3-D point cloud; the body-frame policy has learned the
circle's geometry and does not transfer (Fig. 6.4D iii-iv).

Dynamics ``x_{t+1} = x_t + delta F a_t`` (``|a_i| <= 1``), reward of Eq. B.1-B.2::

    r = -0.1 - 0.01 |a|^2 + { 10 (d_{t-1} - d_t)             off the surface (|d| > on_tol)
                            { 0.5 + 10 (g_{t-1} - g_t)        on it
        - 5 max(-d_t, 0)   (penetration)     + 10 once when the target is reached.

(Distances here are the unsigned ``|d|``.) The geometry (:class:`Circle`, :class:`Polygon`,
:class:`CloudSurface`) is plain numpy; the gymnasium environment and the PPO training need
the optional ``rl`` extra (gymnasium, stable-baselines3 and a CPU build of torch).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_rng, check_int, check_positive
from ..errors import InputError, MissingDependencyError

__all__ = ["Circle", "Polygon", "CloudSurface", "ReachTask", "make_env", "train_ppo", "pretrain_from_demos",
           "evaluate_policy", "require_rl"]


def require_rl():
    """Import and return ``(gymnasium, stable_baselines3)`` or raise :class:`MissingDependencyError`."""
    try:
        import gymnasium
        import stable_baselines3
    except ImportError as e:
        raise MissingDependencyError(
            f"reinforcement learning needs the 'rl' extra ({e.name} is missing): "
            "pip install torch==2.13.0 && pip install -e '.[rl]'  (a CPU build of torch first)"
        ) from None
    return gymnasium, stable_baselines3


# ---------------------------------------------------------------------------- surfaces
class _Curve2D:
    """A closed 2-D curve given by a dense polygon (counter-clockwise)."""

    dim = 2

    def __init__(self, vertices: np.ndarray):
        V = np.asarray(vertices, dtype=np.float64)
        if V.ndim != 2 or V.shape[1] != 2 or V.shape[0] < 3:
            raise InputError(f"a closed curve needs (M >= 3, 2) vertices, got {V.shape}")
        area = 0.5 * np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1])
        if area < 0:
            V = V[::-1]
        self.V = V
        self.E = np.roll(V, -1, axis=0) - V
        self.seg_len = np.linalg.norm(self.E, axis=1)
        self.s0 = np.concatenate([[0.0], np.cumsum(self.seg_len)[:-1]])
        self.length = float(self.seg_len.sum())
        self.center = V.mean(axis=0)

    def closest(self, x):
        """``(closest point (2,), arc length s, outward normal (2,), signed distance)``."""
        r = x[None, :] - self.V
        t = np.clip(np.einsum("ij,ij->i", r, self.E) / self.seg_len**2, 0.0, 1.0)
        cp = self.V + t[:, None] * self.E
        d2 = np.sum((x[None, :] - cp) ** 2, axis=1)
        i = int(np.argmin(d2))
        p = cp[i]
        s = float(self.s0[i] + t[i] * self.seg_len[i])
        inside = self._inside(x)
        off = x - p
        dist = float(np.sqrt(d2[i]))
        if dist > 1e-12:
            n = off / dist * (-1.0 if inside else 1.0)
        else:
            e = self.E[i] / self.seg_len[i]
            n = np.array([e[1], -e[0]])
        return p, s, n, (-dist if inside else dist)

    def _inside(self, x) -> bool:
        a = self.V - x
        b = np.roll(a, -1, axis=0)
        ang = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.einsum("ij,ij->i", a, b)).sum()
        return bool(abs(ang) > np.pi)

    def point_at(self, s: float) -> np.ndarray:
        s = float(s) % self.length
        i = int(np.searchsorted(self.s0, s, side="right") - 1)
        return self.V[i] + (s - self.s0[i]) / self.seg_len[i] * self.E[i]

    def local(self, x, target_s: float):
        """``(frame (2, 2) columns x, z; d; g)`` at ``x`` for the target at arc length ``target_s``."""
        _, s, n, d = self.closest(x)
        ds = (target_s - s) % self.length
        forward = ds <= self.length / 2  # the shorter way round is counter-clockwise
        g = ds if forward else self.length - ds
        tan = np.array([-n[1], n[0]])  # counter-clockwise tangent
        ex = tan if forward else -tan
        return np.stack([ex, n], axis=1), d, float(g)


class Circle(_Curve2D):
    """Circle of ``radius`` [m] about ``center`` (a 512-gon)."""

    def __init__(self, radius: float = 1.0, center=(0.0, 0.0), n: int = 512):
        r = check_positive(radius, "radius")
        a = np.linspace(0.0, 2 * np.pi, check_int(n, "n", minimum=8), endpoint=False)
        super().__init__(np.asarray(center, dtype=np.float64) + r * np.stack([np.cos(a), np.sin(a)], axis=1))


class Polygon(_Curve2D):
    """A closed polygon (e.g. a rectangle: :meth:`rectangle`)."""

    @classmethod
    def rectangle(cls, width: float = 2.0, height: float = 1.2, center=(0.0, 0.0)) -> Polygon:
        w, h = check_positive(width, "width") / 2, check_positive(height, "height") / 2
        c = np.asarray(center, dtype=np.float64)
        return cls(c + np.array([[-w, -h], [w, -h], [w, h], [-w, h]]))


class CloudSurface:
    """A 3-D surface from an :class:`~heatfields.fields.OrientationField` whose goal keypoint
    is the target: local frames are the field's (nearest surface frame: x towards the goal,
    z the normal), ``d`` the signed point-to-plane distance of the nearest sample and ``g`` the
    graph-geodesic distance from the nearest sample to the goal."""

    dim = 3

    def __init__(self, field):
        import scipy.sparse as sp

        self.field = field
        kp = field.keypoints
        if kp is None or kp.goal.size == 0:
            raise InputError("CloudSurface needs a field with a goal keypoint (the target)")
        self.goal = int(kp.goal[0])
        self.target = field.points[self.goal]
        self.geo = sp.csgraph.dijkstra(field._graph, directed=False, indices=kp.goal, min_only=True)
        self.center = field.points.mean(axis=0)
        self.length = float(np.nanmax(self.geo[np.isfinite(self.geo)]))

    def local(self, x):
        i = int(self.field.nearest_index(x[None, :])[0])
        F = self.field.surface_frames[i]
        n = F[:, 2]
        d = float((x - self.field.points[i]) @ n)
        return F[:, [0, 2]], d, float(self.geo[i])


# ---------------------------------------------------------------------------- task
class ReachTask:
    """The reach-and-track task of the module doc on one surface (no gymnasium needed).

    Args:
        surface: :class:`Circle`, :class:`Polygon` or :class:`CloudSurface`.
        frame: "local" or "body".
        step: ``delta`` [m] per step; on_tol: ``|d|`` below which the tool is on the surface;
        reach_tol: geodesic distance [m] counting as reached; max_steps: episode length;
        start_distance: range [m] of the start's distance from the surface.
    """

    def __init__(self, surface, frame: str = "local", *, step: float = 0.05, on_tol: float = 0.05,
                 reach_tol: float = 0.08, max_steps: int = 200, start_distance=(0.3, 1.0), rng=None):
        if frame not in ("local", "body"):
            raise InputError(f"frame must be 'local' or 'body', got {frame!r}")
        if frame == "body" and surface.dim != 2:
            raise InputError("the body-frame observation is defined for the 2-D training shapes only")
        self.surface, self.frame = surface, frame
        self.step_len = check_positive(step, "step")
        self.on_tol = check_positive(on_tol, "on_tol")
        self.reach_tol = check_positive(reach_tol, "reach_tol")
        self.max_steps = check_int(max_steps, "max_steps", minimum=1)
        self.start_distance = tuple(float(v) for v in start_distance)
        self.rng = as_rng(rng)
        self.obs_dim = 2 if frame == "local" else 4

    # geometry
    def _state(self, x):
        if self.surface.dim == 2:
            F, d, g = self.surface.local(x, self.target_s)
        else:
            F, d, g = self.surface.local(x)
        return F, d, g

    def observe(self) -> np.ndarray:
        if self.frame == "local":
            return np.array([self.d, self.g], dtype=np.float32)
        c = self.surface.center
        return np.concatenate([self.x - c, self.target - c]).astype(np.float32)

    def reset(self, x0=None, target=None):
        S = self.surface
        if S.dim == 2:
            self.target_s = float(self.rng.uniform(0, S.length)) if target is None else float(target)
            self.target = S.point_at(self.target_s)
        else:
            self.target = S.target
        if x0 is None:
            if S.dim == 2:
                s = self.rng.uniform(0, S.length)
                p = S.point_at(s)
                _, _, n, _ = S.closest(p + 1e-9 * (p - S.center))
                x0 = p + self.rng.uniform(*self.start_distance) * n
            else:
                i = int(self.rng.integers(S.field.n_points))
                x0 = S.field.points[i] + self.rng.uniform(*self.start_distance) * S.field.cloud.normals[i]
        self.x = as_finite_array(x0, "x0", shape=(S.dim,)).copy()
        self.F, self.d, self.g = self._state(self.x)
        self.t = 0
        self.reached = False
        return self.observe()

    def expert_action(self) -> np.ndarray:
        """The scripted demonstrator (App. B.1.2 pretrains on 10 demonstrations): approach along
        local z, then slide along local x at the surface, written in this task's frame."""
        a = np.array([np.clip(self.g / self.step_len, -1.0, 1.0) if abs(self.d) < 0.3 else 0.0,
                      -np.clip(self.d / self.step_len, -1.0, 1.0)])
        return a if self.frame == "local" else np.clip(self.F @ a, -1.0, 1.0)

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        if a.size != 2:
            raise InputError(f"actions have 2 components, got {a.size}")
        if self.frame == "local":
            v = self.F @ a
        else:
            v = a
        d0, g0 = abs(self.d), self.g
        self.x = self.x + self.step_len * v
        self.F, self.d, self.g = self._state(self.x)
        self.t += 1
        r = -0.1 - 0.01 * float(a @ a)
        on = abs(self.d) <= self.on_tol
        r += (0.5 + 10.0 * (g0 - self.g)) if on else 10.0 * (d0 - abs(self.d))
        r -= 5.0 * max(-self.d, 0.0)
        terminated = bool(on and self.g <= self.reach_tol)
        if terminated:
            r += 10.0
            self.reached = True
        truncated = self.t >= self.max_steps
        return self.observe(), float(r), terminated, truncated


def make_env(surface, frame: str = "local", **kwargs):
    """A ``gymnasium.Env`` wrapping :class:`ReachTask` (needs the ``rl`` extra)."""
    gym, _ = require_rl()
    from gymnasium import spaces

    class _ReachEnv(gym.Env):  # type: ignore[name-defined]
        metadata: dict = {"render_modes": []}

        def __init__(self):
            self.task = ReachTask(surface, frame, **kwargs)
            hi = np.full(self.task.obs_dim, np.inf, dtype=np.float32)
            self.observation_space = spaces.Box(-hi, hi, dtype=np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                self.task.rng = np.random.default_rng(seed)
            return self.task.reset(), {}

        def step(self, action):
            obs, r, term, trunc = self.task.step(action)
            return obs, r, term, trunc, {"reached": self.task.reached}

    return _ReachEnv()


def train_ppo(surface, frame: str = "local", *, total_timesteps: int = 20000, seed: int = 0, ent_coef: float = 0.01,
              n_epochs: int = 5, threads: int | None = 1, n_demos: int = 10, **task_kwargs):
    """Train a small PPO policy (stable-baselines3, MLP 2 x 64) on ``surface``; returns
    ``(model, episode_returns (list of floats, in training order))``. ``threads``: torch
    threads (default 1: the networks are tiny, more threads only contend on a busy machine).
    ``n_demos`` expert episodes pretrain the policy by behaviour cloning first (App. B.1.2;
    0 = none)."""
    _, sb3 = require_rl()
    import torch
    from stable_baselines3.common.monitor import Monitor

    if threads is not None:
        torch.set_num_threads(check_int(threads, "threads", minimum=1))
    env = Monitor(make_env(surface, frame, rng=seed, **task_kwargs))
    model = sb3.PPO("MlpPolicy", env, n_steps=512, batch_size=128, n_epochs=n_epochs, learning_rate=3e-4, gamma=0.98,
                    ent_coef=ent_coef, seed=seed, verbose=0, device="cpu",
                    policy_kwargs={"net_arch": [64, 64]})
    if n_demos:
        pretrain_from_demos(model, ReachTask(surface, frame, rng=seed + 1000, **task_kwargs), n_demos)
    model.learn(total_timesteps=check_int(total_timesteps, "total_timesteps", minimum=1))
    return model, [float(r) for r in env.get_episode_rewards()]


def pretrain_from_demos(model, task: ReachTask, n_demos: int = 10, epochs: int = 200, lr: float = 1e-3) -> float:
    """Behaviour cloning of a stable-baselines3 policy on ``n_demos`` episodes of
    :meth:`ReachTask.expert_action` (maximum likelihood of the demonstrated actions under the
    policy's Gaussian); returns the final loss."""
    import torch

    O, A = [], []
    for _ in range(check_int(n_demos, "n_demos", minimum=1)):
        obs, done = task.reset(), False
        while not done:
            a = task.expert_action()
            O.append(obs)
            A.append(a)
            obs, _, term, trunc = task.step(a)
            done = term or trunc
    obs_t = torch.as_tensor(np.asarray(O), dtype=torch.float32)
    act_t = torch.as_tensor(np.clip(np.asarray(A), -0.999, 0.999), dtype=torch.float32)
    opt = torch.optim.Adam(model.policy.parameters(), lr=lr)
    loss = torch.zeros(())
    for _ in range(check_int(epochs, "epochs", minimum=1)):
        dist = model.policy.get_distribution(obs_t)
        loss = -dist.log_prob(act_t).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(loss.detach())


def evaluate_policy(policy, surface, frame: str = "local", *, n_episodes: int = 20, seed: int = 0,
                    **task_kwargs) -> dict:
    """Success rate, mean return and mean steps of ``policy`` (a model with
    ``predict(obs, deterministic=True)`` or a callable ``obs -> action``) on ``surface``;
    also the mean ``|d|`` while on the surface (distance tracking)."""
    task = ReachTask(surface, frame, rng=seed, **task_kwargs)
    ok, rets, steps, track = 0, [], [], []
    for _ in range(check_int(n_episodes, "n_episodes", minimum=1)):
        obs = task.reset()
        ret, done = 0.0, False
        while not done:
            a = policy.predict(obs, deterministic=True)[0] if hasattr(policy, "predict") else policy(obs)
            obs, r, term, trunc = task.step(a)
            ret += r
            if abs(task.d) <= task.on_tol:
                track.append(abs(task.d))
            done = term or trunc
        ok += int(task.reached)
        rets.append(ret)
        steps.append(task.t)
    return {"success_rate": ok / n_episodes, "mean_return": float(np.mean(rets)), "mean_steps": float(np.mean(steps)),
            "mean_abs_distance_on_surface": float(np.mean(track)) if track else float("nan")}
