"""Adaptive ergodic imitation: time per planning step (H_p = 10, M = 200, T_m = 100), goal <= 5 ms on one core."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import BenchRecord, timeit


def cpu_time(fn, repeat: int = 5, warmup: int = 1) -> float:
    """Median process CPU time [s] of ``fn`` (robust to other processes sharing the cores;
    the compiled kernels are single-threaded, so this is the one-core cost)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return float(np.median(out))

H_P, M, T_M = 10, 200, 100


def _problem(rotation: bool, seed: int = 0):
    from ..imitation import ControllerConfig, MMDErgodicController
    from ..imitation.maze import PLANAR_MASK
    from ..lie import SE3HeatKernel, se3_exp

    rng = np.random.default_rng(seed)
    kernel = SE3HeatKernel(0.01)
    mask = (True,) * 6 if rotation else PLANAR_MASK
    ctl = MMDErgodicController(kernel, ControllerConfig(horizon=H_P, dt=0.1, v_max=0.15, w_max=0.5, memory_length=T_M,
                                                        dof_mask=mask))
    xi = np.concatenate([0.15 * rng.normal(size=(M, 3)), (0.3 if rotation else 0.0) * rng.normal(size=(M, 3))], axis=1)
    if not rotation:
        xi[:, 2] = 0.0
    xi[:, 0] += 0.3  # target ahead of the robot
    Q = se3_exp(xi)
    for i in range(T_M):  # full memory behind the robot
        m = np.zeros(6)
        m[0] = -0.002 * i
        ctl.observe(se3_exp(m))
    return ctl, np.eye(4), Q


def _baseline_plan(ctl, X0, Q):
    """Straightforward implementation: scipy L-BFGS-B on the vectorised numpy objective
    (``objective_reference``: lie.* exp maps, kernel gradients and adjoints), same iteration cap."""
    from scipy.optimize import minimize

    c = ctl.config
    act = np.flatnonzero(np.array(c.dof_mask))
    H = c.horizon
    U = np.zeros((H, 6))
    mem = ctl.memory.poses()

    def fun(x):
        U[:, act] = x.reshape(H, len(act))
        J, g = ctl.objective_reference(U, X0, Q, mem)
        return J, g[:, act].ravel()

    lim = np.where(act < 3, c.v_max, c.w_max)
    bounds = [(-v, v) for _ in range(H) for v in lim]
    return minimize(fun, np.zeros(H * len(act)), jac=True, method="L-BFGS-B", bounds=bounds,
                    options={"maxiter": c.max_iter})


def run(quick: bool = False, data_dir: Path | None = None) -> list[BenchRecord]:
    from ..imitation import AnisotropicDiffusion, DiffusionConfig, heat_kernel_score, heat_kernel_score_reference
    from ..imitation.target import chunk_geometry
    from ..lie import SE3HeatKernel, make_pose

    repeat = 5 if quick else 30
    base_repeat = 2 if quick else 5
    records = []
    for rotation, label in ((True, "se3"), (False, "planar")):
        ctl, X0, Q = _problem(rotation)
        ctl.plan(X0, Q)  # compile + warm start
        t = timeit(lambda: ctl.plan(X0, Q), repeat=repeat)
        tb = timeit(lambda: _baseline_plan(ctl, X0, Q), repeat=base_repeat)
        name = f"plan_step_{label}_Hp{H_P}_M{M}_Tm{T_M}"
        records.append(BenchRecord("imitation", name, M, t * 1e3, "ms", baseline=tb * 1e3))
        tc = cpu_time(lambda: ctl.plan(X0, Q), repeat=repeat)
        tbc = cpu_time(lambda: _baseline_plan(ctl, X0, Q), repeat=base_repeat)
        records.append(BenchRecord("imitation", name + "_cpu", M, tc * 1e3, "ms cpu", baseline=tbc * 1e3))
    # target generation: K = 5 Langevin steps of M particles against 5 chunks of 31 poses
    k = SE3HeatKernel(0.01)
    t_ = np.linspace(0, 1, 31)
    chunks = np.stack([make_pose(p=np.c_[0.3 * t_, 0.05 * i + 0.1 * np.sin(3 * t_), 0 * t_]) for i in range(5)])
    diff = AnisotropicDiffusion(k, DiffusionConfig(n_particles=M, translation_axes=(True, True, False), rotation=False))
    diff.generate(chunks, 0.5, rng=0)
    t = timeit(lambda: diff.generate(chunks, 0.5, rng=0), repeat=repeat)
    pts = chunk_geometry(chunks)[0]
    Qp = diff.generate(chunks, 0.5, rng=0).poses
    heat_kernel_score(Qp, pts, k)
    ts = timeit(lambda: heat_kernel_score(Qp, pts, k), repeat=repeat)
    tsb = timeit(lambda: heat_kernel_score_reference(Qp, pts, k), repeat=base_repeat)
    records.append(BenchRecord("imitation", f"target_generation_M{M}_K5_C155", M, t * 1e3, "ms"))
    records.append(BenchRecord("imitation", f"score_eq5.5_M{M}_C155", M, ts * 1e3, "ms", baseline=tsb * 1e3))
    # full pipeline step in the maze (retrieval + phase + theta + particles + plan)
    from ..imitation import MazeLayout, maze_demonstrations, maze_policy

    ds = maze_demonstrations(MazeLayout(), 5, rng=0)
    pol = maze_policy(ds)
    X = make_pose(p=[0.2, 0.4, 0.0])
    gen = np.random.default_rng(0)
    pol.step(X, gen)
    t = timeit(lambda: pol.step(X, gen), repeat=repeat)
    records.append(BenchRecord("imitation", "pipeline_step_maze", M, t * 1e3, "ms"))
    tc = cpu_time(lambda: pol.step(X, gen), repeat=repeat)
    records.append(BenchRecord("imitation", "pipeline_step_maze_cpu", M, tc * 1e3, "ms cpu"))
    return records
