"""Adaptive ergodic imitation: time per planning step (H_p = 10, M = 200, T_m = 100), goal <= 5 ms on one core."""

# The plan baseline solves the same problem as the controller: Eq. 5.11 under the per-step norm
# limits |v_h| <= v_max, |omega_h| <= w_max, with scipy SLSQP (analytic gradients of the numpy
# twin objective, the norm limits as smooth inequality constraints), both from zero controls.
# It is timed at equal solution quality: its iteration budget is doubled until its solution is
# feasible and no worse than the controller's; the costs and the constraint violations are
# reported beside the times. (L-BFGS-B with box bounds, the earlier baseline, solves a different
# problem: a box |v_x|, |v_y| <= v_max admits |v| up to sqrt(2) v_max.)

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


def _norm_violation(ctl, U: np.ndarray) -> float:
    """Largest excess of ``|v_h|`` over ``v_max`` and of ``|omega_h|`` over ``w_max`` (0 when feasible)."""
    c = ctl.config
    v = np.linalg.norm(U[:, :3], axis=1) - c.v_max
    w = np.linalg.norm(U[:, 3:], axis=1) - c.w_max
    return float(max(0.0, v.max(), w.max()))


def _baseline_plan(ctl, X0, Q, maxiter: int | None = None):
    """Same constrained problem with scipy SLSQP on the numpy twin objective (``objective_reference``);
    returns ``(U, J, n_iter)``."""
    from scipy.optimize import minimize

    c = ctl.config
    act = np.flatnonzero(np.array(c.dof_mask))
    H, n = c.horizon, len(act)
    mem = ctl.memory.poses()
    lin, ang = act < 3, act >= 3

    def unpack(x):
        U = np.zeros((H, 6))
        U[:, act] = x.reshape(H, n)
        return U

    def fun(x):
        J, g = ctl.objective_reference(unpack(x), X0, Q, mem)
        return J, g[:, act].ravel()

    def cons(x):
        V = x.reshape(H, n)
        out = [c.v_max**2 - np.sum(V[:, lin] ** 2, axis=1)]
        if ang.any():
            out.append(c.w_max**2 - np.sum(V[:, ang] ** 2, axis=1))
        return np.concatenate(out)

    def cons_jac(x):
        V = x.reshape(H, n)
        rows = []
        for mask in (lin, ang):
            if not mask.any():
                continue
            Jm = np.zeros((H, H, n))
            Jm[np.arange(H), np.arange(H)] = np.where(mask, -2.0 * V, 0.0)
            rows.append(Jm.reshape(H, H * n))
        return np.concatenate(rows)

    r = minimize(fun, np.zeros(H * n), jac=True, method="SLSQP",
                 constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                 options={"maxiter": maxiter or 200, "ftol": 1e-12})
    U = unpack(r.x)
    return U, float(ctl.objective_reference(U, X0, Q, mem)[0]), int(r.nit)


def _with_max_iter(ctl, max_iter: int):
    """A copy of controller ``ctl`` (same kernel and memory) with iteration cap ``max_iter``."""
    import copy
    from dataclasses import replace

    out = copy.deepcopy(ctl)
    out.config = replace(ctl.config, max_iter=int(max_iter))
    return out


def _ours_at_equal_quality(ctl, X0, Q, J_target: float, rtol: float):
    """Smallest doubling iteration cap (from the configured one) with which the controller's plan from
    zero controls reaches ``J <= J_target + rtol |J_target|``; returns ``(max_iter, J)``."""
    it = ctl.config.max_iter
    while True:
        c = _with_max_iter(ctl, it)
        p = c.plan(X0, Q, warm_start=False)
        J = float(ctl.objective_reference(p.controls, X0, Q)[0])
        if J <= J_target + rtol * abs(J_target) or it >= 4096:
            return it, J
        it *= 2


def _baseline_at_equal_quality(ctl, X0, Q, J_target: float, tol: float = 1e-9):
    """Smallest doubling iteration budget (1, 2, 4, ...) with which SLSQP is feasible and reaches
    ``J <= J_target + tol |J_target|``; returns ``(maxiter, U, J)`` (the largest budget tried when
    it never does)."""
    it = 1
    while True:
        U, J, _ = _baseline_plan(ctl, X0, Q, maxiter=it)
        if (_norm_violation(ctl, U) <= 1e-9 and J <= J_target + tol * abs(J_target)) or it >= 256:
            return it, U, J
        it *= 2


def run(quick: bool = False, data_dir: Path | None = None) -> list[BenchRecord]:
    from ..imitation import AnisotropicDiffusion, DiffusionConfig, heat_kernel_score, heat_kernel_score_reference
    from ..imitation.target import chunk_geometry
    from ..lie import SE3HeatKernel, make_pose

    repeat = 5 if quick else 30
    base_repeat = 2 if quick else 5
    records = []
    for rotation, label in ((True, "se3"), (False, "planar")):
        ctl, X0, Q = _problem(rotation)
        ctl.plan(X0, Q, warm_start=False)  # compile
        plan = ctl.plan(X0, Q, warm_start=False)  # both solvers start from zero controls
        J_ours, viol_ours = float(ctl.objective_reference(plan.controls, X0, Q)[0]), _norm_violation(ctl, plan.controls)
        maxiter, U_b, J_b = _baseline_at_equal_quality(ctl, X0, Q, J_ours)
        t = timeit(lambda: ctl.plan(X0, Q, warm_start=False), repeat=repeat)
        tb = timeit(lambda: _baseline_plan(ctl, X0, Q, maxiter=maxiter), repeat=base_repeat)
        name = f"plan_step_{label}_Hp{H_P}_M{M}_Tm{T_M}"
        records.append(BenchRecord("imitation", name, M, t * 1e3, "ms", baseline=tb * 1e3))
        tc = cpu_time(lambda: ctl.plan(X0, Q, warm_start=False), repeat=repeat)
        tbc = cpu_time(lambda: _baseline_plan(ctl, X0, Q, maxiter=maxiter), repeat=base_repeat)
        records.append(BenchRecord("imitation", name + "_cpu", M, tc * 1e3, "ms cpu", baseline=tbc * 1e3))
        # solution quality beside the times: cost (Eq. 5.11) and norm-constraint violation
        records.append(BenchRecord("imitation", f"plan_cost_{label}", M, J_ours, "J", baseline=J_b,
                                   ratio=float(J_b - J_ours)))
        records.append(BenchRecord("imitation", f"plan_norm_violation_{label}_ours", M, viol_ours, "m/s or rad/s"))
        records.append(BenchRecord("imitation", f"plan_norm_violation_{label}_slsqp", M, _norm_violation(ctl, U_b),
                                   "m/s or rad/s"))
        records.append(BenchRecord("imitation", f"plan_baseline_slsqp_iterations_{label}", M, float(maxiter), "iter"))
        # converged: SLSQP to its tolerance vs the controller's solver with the iteration cap raised
        # until it is within 1e-3 (relative) of SLSQP's optimum
        U_c, J_c, _ = _baseline_plan(ctl, X0, Q)
        it_ours, J_o = _ours_at_equal_quality(ctl, X0, Q, J_c, 1e-3)
        fast = _with_max_iter(ctl, it_ours)
        t = timeit(lambda: fast.plan(X0, Q, warm_start=False), repeat=repeat)
        tb = timeit(lambda: _baseline_plan(ctl, X0, Q), repeat=base_repeat)
        records.append(BenchRecord("imitation", f"plan_converged_{label}", M, t * 1e3, "ms", baseline=tb * 1e3))
        records.append(BenchRecord("imitation", f"plan_converged_cost_{label}", M, J_o, "J", baseline=J_c,
                                   ratio=float(J_c - J_o)))
        records.append(BenchRecord("imitation", f"plan_converged_iterations_{label}", M, float(it_ours), "iter"))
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
