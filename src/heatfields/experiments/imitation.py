"""Thesis Ch. 5 experiments: adaptive ergodic imitation (Fig. 5.3, 5.4, 5.5, 5.7, 5.9, 5.10).

Every experiment writes a table (``*.csv`` / ``*.txt``), a PNG figure and returns a summary.
``ctx.quick`` selects a CI-sized run; the full scale follows the thesis (e.g. 50 maze layouts,
1000-step budget). Settings shared by the 2-D experiments: unit workspace, SE(3) product
kernel with ``tau = 0.01`` (the thesis value), ``M = 200`` particles, ``H_p = 10``,
``T_m = 100``, ``dt = 0.1 s``, speed limit 0.15 m/s.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..errors import InputError
from ..imitation import (
    AdaptiveErgodicImitation,
    AnisotropicDiffusion,
    ControllerConfig,
    DemonstrationSet,
    DiffusionConfig,
    ImitationConfig,
    KinematicPegInHole,
    Maze,
    MazeLayout,
    MMDErgodicController,
    MujocoPegInHole,
    PegConfig,
    ReplayPolicy,
    SMCPolicy,
    maze_demonstrations,
    mismatched_hole,
    peg_demonstrations,
    run_maze_episode,
    sample_layouts,
)
from ..imitation.maze import MAZE_DT, MAZE_FRICTION, MAZE_TAU, MAZE_V_MAX, PLANAR_AXES, PLANAR_MASK, maze_policy
from ..lie import SE3HeatKernel, make_pose
from ..viz.figures import pyplot

__all__ = ["EXPERIMENTS", "maze_policy", "peg_policy", "PEG_KERNEL_TAU", "PEG_CONFIG"]

TAU = MAZE_TAU
DT = MAZE_DT
V_MAX = MAZE_V_MAX




#: Translational kernel diffusion time of the insertion task [m^2] (kernel std ~ 7.7 mm).
PEG_KERNEL_TAU = 3e-5


def peg_policy(ds: DemonstrationSet, *, thesis_weights: bool = False) -> AdaptiveErgodicImitation:
    """Full SE(3) pipeline for the insertion task: mm-scale kernel (``tau = 3e-5 m^2``,
    rotational ``tau = 0.003 rad^2``), speed limits 5 mm/s and 0.05 rad/s.

    ``thesis_weights=False`` (the library's options): union-normalised MMD with the memory
    weighted by the target density and ``w_memory = 0.6`` (with the thesis weights the robot's
    own trail pushes it off the target on the entrance plane). ``thesis_weights=True``: the
    weights of Eq. 5.12 (``1/H^2``, ``2/(H M)``, ``2/(H T)``, uniform memory, ``w_memory = 1``)."""
    kernel = SE3HeatKernel(PEG_KERNEL_TAU, d_rot=0.003 / PEG_KERNEL_TAU)
    weights: dict[str, Any] = ({"w_memory": 1.0, "normalization": "thesis", "memory_weighting": "uniform"}
                               if thesis_weights else
                               {"w_memory": 0.6, "normalization": "union", "memory_weighting": "target"})
    return AdaptiveErgodicImitation(
        ds, kernel,
        controller=ControllerConfig(horizon=10, dt=DT, v_max=0.005, w_max=0.05, w_ctrl=1e-2, memory_length=100,
                                    **weights),
        diffusion=DiffusionConfig(perp_spread=0.005, parallel_spread=0.001, rot_spread=0.08),
        config=ImitationConfig(n_neighbors=5, chunk_horizon=20),
    )


#: Insertion geometry of Fig. 5.10: 0.5 mm clearance, chamfer capturing 3 mm and 4 deg.
PEG_CONFIG = PegConfig(capture_radius=0.003, capture_tilt=np.deg2rad(4.0))


def _curve(n: int = 80) -> np.ndarray:
    """A smooth S-shaped reference trajectory in the unit square, as (n, 4, 4) poses."""
    t = np.linspace(0.0, 1.0, n)
    P = np.zeros((n, 3))
    P[:, 0] = 0.15 + 0.7 * t
    P[:, 1] = 0.5 + 0.22 * np.sin(2 * np.pi * t)
    return make_pose(p=P)


def _grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    g = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(g, g, indexing="xy")
    return X, Y


def _density(points: np.ndarray, tau: float, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Heat-kernel smoothed density (1/M) sum_j k_tau(x, q_j) on a grid (normalised kernel)."""
    P = points[:, :2]
    d2 = (X.ravel()[:, None] - P[:, 0]) ** 2 + (Y.ravel()[:, None] - P[:, 1]) ** 2
    return np.exp(-d2 / (4 * tau)).mean(axis=1).reshape(X.shape)


def _rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _tube_mass(rho: np.ndarray, X: np.ndarray, Y: np.ndarray, curve: np.ndarray, r: float) -> float:
    """Fraction of the density mass within distance r of the reference curve."""
    C = curve[:, :2, 3]
    d = np.min(np.hypot(X.ravel()[:, None] - C[:, 0], Y.ravel()[:, None] - C[:, 1]), axis=1).reshape(X.shape)
    return float(rho[d <= r].sum() / rho.sum())


def _table(rows: list[dict]) -> str:
    keys = list(rows[0])
    lines = [",".join(keys)] + [",".join(f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k]) for k in keys)
                                for r in rows]
    return "\n".join(lines) + "\n"


def _particles(theta: float, M: int, rng, curve=None) -> np.ndarray:
    curve = _curve() if curve is None else curve
    diff = AnisotropicDiffusion(SE3HeatKernel(TAU), DiffusionConfig(n_particles=M, translation_axes=PLANAR_AXES,
                                                                   rotation=False))
    return diff.generate(curve[None], theta, rng).poses[:, :3, 3]


# ------------------------------------------------------------------ Fig. 5.3
def fig5_3(ctx) -> dict:
    """Fig. 5.3: effect of the heat-kernel diffusion time tau on the smoothed target distribution."""
    taus = [0.001, 0.01, 0.1] if ctx.quick else [0.0003, 0.001, 0.003, 0.01, 0.03, 0.1]
    n_grid = 60 if ctx.quick else 120
    seeds = 3 if ctx.quick else 10
    X, Y = _grid(n_grid)
    curve = _curve()
    rows = []
    dens = {}
    for tau in taus:
        ref = _density(_particles(0.5, 5000, ctx.rng(0, 99)), tau, X, Y)
        noise = [_rel_l2(_density(_particles(0.5, 200, ctx.rng(0, s)), tau, X, Y), ref) for s in range(seeds)]
        dens[tau] = _density(_particles(0.5, 200, ctx.rng(0, 0)), tau, X, Y)
        rows.append({"tau": tau, "sampling_error_M200": float(np.mean(noise)),
                     "mass_within_0.05_of_reference": _tube_mass(ref, X, Y, curve, 0.05)})
    ctx.save_text("fig5_3_tau.csv", _table(rows))
    plt = pyplot()
    show = taus if len(taus) <= 4 else [taus[0], taus[2], taus[3], taus[-1]]
    fig, ax = plt.subplots(1, len(show) + 1, figsize=(3.2 * (len(show) + 1), 3.2))
    P = _particles(0.5, 200, ctx.rng(0, 0))
    ax[0].plot(curve[:, 0, 3], curve[:, 1, 3], "b-", lw=1)
    ax[0].plot(P[:, 0], P[:, 1], ".", color="tab:orange", ms=3)
    ax[0].set_title("(a) particles (M = 200)")
    for a, tau in zip(ax[1:], show):
        a.imshow(dens[tau], origin="lower", extent=(0, 1, 0, 1), cmap="viridis")
        a.set_title(f"tau = {tau:g}")
    for a in ax:
        a.set_xticks([]), a.set_yticks([])
    ctx.save_figure("fig5_3.png", fig)
    return {"taus": taus, "table": rows}


# ------------------------------------------------------------------ Fig. 5.4
def fig5_4(ctx) -> dict:
    """Fig. 5.4: effect of the number of particles M on the smoothed target (tau = 0.01)."""
    Ms = [25, 100, 200, 400] if ctx.quick else [25, 50, 100, 200, 400, 800]
    seeds = 3 if ctx.quick else 10
    X, Y = _grid(60 if ctx.quick else 120)
    ref = _density(_particles(0.5, 5000, ctx.rng(1, 99)), TAU, X, Y)
    rows = []
    ctl_k = SE3HeatKernel(TAU)
    for M in Ms:
        err = [_rel_l2(_density(_particles(0.5, M, ctx.rng(1, s)), TAU, X, Y), ref) for s in range(seeds)]
        # online cost of M particles: one controller objective + gradient evaluation
        ctl = MMDErgodicController(ctl_k, ControllerConfig(horizon=10, memory_length=100, dof_mask=PLANAR_MASK))
        Q = make_pose(p=np.c_[_particles(0.5, M, ctx.rng(1, 0))[:, :2], np.zeros(M)])
        U = np.zeros((10, 6))
        ctl.objective(U, np.eye(4), Q)
        t0 = time.perf_counter()
        for _ in range(50):
            ctl.objective(U, np.eye(4), Q)
        rows.append({"M": M, "relative_L2_error": float(np.mean(err)), "error_std": float(np.std(err)),
                     "objective_eval_ms": (time.perf_counter() - t0) / 50 * 1e3})
    ctx.save_text("fig5_4_particles.csv", _table(rows))
    plt = pyplot()
    fig, ax = plt.subplots(1, len(Ms) + 1, figsize=(3.0 * (len(Ms) + 1), 3.0))
    for a, M in zip(ax[:-1], Ms):
        a.imshow(_density(_particles(0.5, M, ctx.rng(1, 0)), TAU, X, Y), origin="lower", extent=(0, 1, 0, 1))
        a.set_title(f"M = {M}")
        a.set_xticks([]), a.set_yticks([])
    ax[-1].errorbar([r["M"] for r in rows], [r["relative_L2_error"] for r in rows], [r["error_std"] for r in rows],
                    marker="o")
    ax[-1].set_xscale("log")
    ax[-1].set_xlabel("M")
    ax[-1].set_ylabel("rel. L2 error vs M = 5000")
    ctx.save_figure("fig5_4.png", fig)
    e200 = next(r["relative_L2_error"] for r in rows if r["M"] == 200)
    return {"Ms": Ms, "table": rows, "error_at_M200": e200}


# ------------------------------------------------------------------ Fig. 5.5
def _explore(theta: float, steps: int, rng) -> dict:
    """Run the pipeline with a fixed theta along the reference curve (single demonstration)."""
    curve = _curve()
    ds = DemonstrationSet([curve])
    pol = maze_policy(ds, fixed_theta=theta)
    pol.reset()
    X = make_pose(p=curve[0, :3, 3])
    path = [X[:2, 3].copy()]
    last: Any = None
    for _ in range(steps):
        last = pol.step(X, rng)
        X = X.copy()
        X[:2, 3] += last.command[:2] * DT
        path.append(X[:2, 3].copy())
    return {"path": np.array(path), "particles": last.target.poses[:, :2, 3], "step": last, "policy": pol}


def fig5_5(ctx) -> dict:
    """Fig. 5.5: exploration plans with increasing anisotropic diffusion (theta sweep)."""
    thetas = [0.0, 0.5, 1.0] if ctx.quick else [0.0, 0.25, 0.5, 0.75, 1.0]
    steps = 40 if ctx.quick else 80
    curve = _curve()
    C = curve[:, :2, 3]
    X, Y = _grid(50 if ctx.quick else 100)
    rows, runs = [], {}
    for i, th in enumerate(thetas):
        r = _explore(th, steps, ctx.rng(2, i))
        runs[th] = r
        dev = np.min(np.linalg.norm(r["path"][:, None] - C[None], axis=2), axis=1)
        pdev = np.min(np.linalg.norm(r["particles"][:, None] - C[None], axis=2), axis=1)
        rows.append({"theta": th, "particle_distance_to_reference_mean": float(pdev.mean()),
                     "path_deviation_mean": float(dev.mean()), "path_deviation_max": float(dev.max())})
    ctx.save_text("fig5_5_theta.csv", _table(rows))
    plt = pyplot()
    fig, ax = plt.subplots(len(thetas), 3, figsize=(9, 3 * len(thetas)))
    for row, th in zip(ax, thetas):
        r = runs[th]
        row[0].plot(C[:, 0], C[:, 1], "b-")
        row[0].plot(r["particles"][:, 0], r["particles"][:, 1], ".", color="tab:orange", ms=3)
        row[0].set_ylabel(f"theta = {th:g}")
        tgt = _density(np.c_[r["particles"], np.zeros(len(r["particles"]))], TAU, X, Y)
        row[1].imshow(tgt, origin="lower", extent=(0, 1, 0, 1))
        row[1].plot(r["path"][:, 0], r["path"][:, 1], "w-", lw=1)
        cov = _density(np.c_[r["path"], np.zeros(len(r["path"]))], TAU, X, Y)
        row[2].imshow(tgt / tgt.max() - cov / cov.max(), origin="lower", extent=(0, 1, 0, 1), cmap="coolwarm",
                      vmin=-1, vmax=1)
        for a in row:
            a.set_xticks([]), a.set_yticks([])
    ax[0, 0].set_title("(a) particles")
    ax[0, 1].set_title("(b) kernelised target + path")
    ax[0, 2].set_title("(c) coverage residual")
    ctx.save_figure("fig5_5.png", fig)
    spread = [r["particle_distance_to_reference_mean"] for r in rows]
    return {"thetas": thetas, "table": rows, "spread_increases_with_theta": bool(np.all(np.diff(spread) > 0))}


# ------------------------------------------------------------------ Fig. 5.6 / 5.7
def _two_modes() -> tuple[DemonstrationSet, DemonstrationSet, np.ndarray]:
    t = np.linspace(0.0, 1.0, 80)
    up, down = np.zeros((80, 3)), np.zeros((80, 3))
    up[:, 0] = down[:, 0] = 0.1 + 0.8 * t
    bump = np.sin(np.pi * np.clip((t - 0.15) / 0.7, 0, 1))
    up[:, 1] = 0.5 + 0.25 * bump
    down[:, 1] = 0.5 - 0.25 * bump
    return (DemonstrationSet([make_pose(p=up)]), DemonstrationSet([make_pose(p=up), make_pose(p=down)]),
            np.array([0.45, 0.5]))


def fig5_7(ctx) -> dict:
    """Fig. 5.6-5.7: unimodal vs multimodal demonstrations: target particles and repeated plans."""
    uni, multi, start = _two_modes()
    n_plans = 8 if ctx.quick else 30
    out, plans_all, parts = [], {}, {}
    for name, ds in (("unimodal", uni), ("multimodal", multi)):
        pol = maze_policy(ds, fixed_theta=0.3, n_neighbors=2, unique_demos=True)
        X0 = make_pose(p=[start[0], start[1], 0.0])
        plan_list = []
        for i in range(n_plans):  # independent planning steps from the same state, same target
            pol.reset()
            step = pol.step(X0, ctx.rng(3, i))
            plan_list.append(step.plan.poses[:, :2, 3])
        plans = np.array(plan_list)
        parts[name] = step.target.poses[:, :2, 3]
        plans_all[name] = plans
        ends = plans[:, -1]
        out.append({"demos": name, "plan_end_y_std": float(ends[:, 1].std()),
                    "fraction_plans_upper": float(np.mean(ends[:, 1] > start[1])),
                    "fraction_plans_lower": float(np.mean(ends[:, 1] < start[1])),
                    "particles_upper": float(np.mean(parts[name][:, 1] > start[1]))})
    ctx.save_text("fig5_7_modes.csv", _table(out))
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(8, 4))
    for a, (name, ds) in zip(ax, (("unimodal", uni), ("multimodal", multi))):
        for D in ds.demos:
            a.plot(D[:, 0, 3], D[:, 1, 3], "b-", alpha=0.5)
        a.plot(parts[name][:, 0], parts[name][:, 1], ".", color="tab:orange", ms=2, alpha=0.5)
        for p in plans_all[name]:
            a.plot(p[:, 0], p[:, 1], "k-", lw=1)
        a.plot(*start, "ro")
        a.set_title(name)
        a.set_xlim(0, 1), a.set_ylim(0, 1), a.set_aspect("equal")
    ctx.save_figure("fig5_7.png", fig)
    return {"table": out, "n_plans": n_plans}


# ------------------------------------------------------------------ Fig. 5.8 / 5.9
#: wall friction coefficients Fig. 5.9 is reported under (0: the frictionless sliding model)
MAZE_FRICTIONS = (0.0, MAZE_FRICTION)


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (95 % for ``z = 1.96``)."""
    if n <= 0:
        return (float("nan"), float("nan"))
    p = k / n
    den = 1.0 + z**2 / n
    mid = (p + z**2 / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / den
    return (float(max(0.0, mid - half)), float(min(1.0, mid + half)))


def _maze_run(method: str, layout: MazeLayout, ds: DemonstrationSet, max_steps: int, rng, *,
              friction: float = MAZE_FRICTION) -> dict:
    if method == "ours":
        pol: Any = maze_policy(ds)
    elif method == "replay":
        pol = ReplayPolicy(ds, dt=DT, v_max=V_MAX)
    else:
        pol = SMCPolicy(ds.all_poses()[:, :2, 3], size=(layout.width, layout.height), n_basis=20, v_max=V_MAX, dt=DT)
    t0 = time.perf_counter()
    res = run_maze_episode(pol, Maze(layout, friction=friction), max_steps=max_steps, dt=DT, rng=rng, reference=ds)
    return {"success": bool(res.success), "steps": int(res.steps), "wall_s": time.perf_counter() - t0,
            "contacts": int(res.contacts), "contact_steps": int(res.contact_steps),
            "contact_time_s": float(res.contact_time), "max_deviation": res.max_deviation,
            "aperture_deviation": res.aperture_deviation,
            "path": res.path[:: max(1, len(res.path) // 400)].tolist()}


def _mu_key(mu: float) -> str:
    return f"mu{mu:g}"


def fig5_9(ctx) -> dict:
    """Fig. 5.8-5.9: maze with shifted gaps: success rate and completion time vs gap displacement,
    under frictionless (mu = 0) and Coulomb (mu = 0.5) wall contact, with wall contacts and
    deviation from the demonstrations."""
    nominal = MazeLayout()
    n_layouts = 6 if ctx.quick else 50
    max_steps = 1000
    ds = maze_demonstrations(nominal, 5, rng=ctx.rng(4, 0))
    layouts = sample_layouts(nominal, n_layouts, sigma=0.05, rng=ctx.rng(4, 1))
    methods = ("ours", "replay", "smc")
    disp = np.array([lay.displacement(nominal) for lay in layouts])
    edges = np.array([0.0, 0.05, 0.1, 0.15, 0.2, 0.3, np.inf])
    free_play = 0.5 * nominal.gap_width - nominal.agent_radius
    summary: dict[str, Any] = {"n_layouts": n_layouts, "max_steps": max_steps, "sigma": 0.05,
                               "frictions": list(MAZE_FRICTIONS), "free_play_m": free_play}
    all_results: dict[float, dict[str, list]] = {}
    rows = []
    for mu in MAZE_FRICTIONS:
        mk = _mu_key(mu)
        results: dict[str, list] = {m: [] for m in methods}
        for i, lay in enumerate(layouts):
            for m in methods:
                r = ctx.cached(f"maze_{mk}_{m}_{i}",
                               lambda m=m, lay=lay, i=i, mu=mu: _maze_run(m, lay, ds, max_steps, ctx.rng(4, 2, i),
                                                                           friction=mu))
                results[m].append(r)
        all_results[mu] = results
        nominal_runs = {m: [ctx.cached(f"maze_{mk}_{m}_nominal_{s}",
                                       lambda s=s, m=m, mu=mu: _maze_run(m, nominal, ds, max_steps, ctx.rng(4, 3, s),
                                                                         friction=mu))
                            for s in range(2 if ctx.quick else 5)] for m in ("ours", "replay")}
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = (disp >= lo) & (disp < hi)
            if not np.any(sel):
                continue
            row = {"mu": mu, "displacement_bin": f"[{lo:.2f},{hi:.2f})", "n": int(sel.sum())}
            for m in methods:
                s = np.array([results[m][i]["success"] for i in np.flatnonzero(sel)])
                t = np.array([results[m][i]["steps"] for i in np.flatnonzero(sel) if results[m][i]["success"]])
                row[f"{m}_success"] = float(s.mean())
                row[f"{m}_steps"] = float(t.mean()) if len(t) else float("nan")
            rows.append(row)
        for m in methods:
            succ = [r["success"] for r in results[m]]
            steps = [r["steps"] for r in results[m] if r["success"]]
            k = int(np.sum(succ))
            lo_, hi_ = wilson_interval(k, n_layouts)
            summary[f"{mk}_{m}_successes"] = k
            summary[f"{mk}_{m}_success_rate"] = k / n_layouts
            summary[f"{mk}_{m}_success_wilson95"] = [lo_, hi_]
            summary[f"{mk}_{m}_mean_steps"] = float(np.mean(steps)) if steps else None
            summary[f"{mk}_{m}_mean_contacts"] = float(np.mean([r["contacts"] for r in results[m]]))
            summary[f"{mk}_{m}_mean_contact_time_s"] = float(np.mean([r["contact_time_s"] for r in results[m]]))
        for m, runs in nominal_runs.items():
            summary[f"{mk}_{m}_nominal_successes"] = int(sum(r["success"] for r in runs))
            summary[f"{mk}_{m}_nominal_runs"] = len(runs)
            summary[f"{mk}_{m}_nominal_max_contacts"] = int(max(r["contacts"] for r in runs))
            summary[f"{mk}_{m}_nominal_max_deviation_m"] = float(max(r["max_deviation"] for r in runs))
            summary[f"{mk}_{m}_nominal_max_aperture_deviation_m"] = float(max(r["aperture_deviation"] for r in runs))
        ours_ms = [r["wall_s"] / r["steps"] * 1e3 for r in results["ours"]]
        summary[f"{mk}_ours_ms_per_step"] = float(np.median(ours_ms))
    ctx.save_text("fig5_9_maze.csv", _table(rows))
    per_layout = [{"mu": mu, "layout": i, "displacement": float(disp[i]),
                   **{f"{m}_success": all_results[mu][m][i]["success"] for m in methods},
                   **{f"{m}_steps": all_results[mu][m][i]["steps"] for m in methods},
                   **{f"{m}_contacts": all_results[mu][m][i]["contacts"] for m in methods},
                   **{f"{m}_contact_time_s": all_results[mu][m][i]["contact_time_s"] for m in methods}}
                  for mu in MAZE_FRICTIONS for i in range(n_layouts)]
    ctx.save_text("fig5_9_layouts.csv", _table(per_layout))
    ctx.save_npz("fig5_9_layouts.npz", gap_centers=np.array([lay.gap_centers for lay in layouts]), displacement=disp)
    plt = pyplot()
    fig, ax = plt.subplots(len(MAZE_FRICTIONS), 3, figsize=(15, 4.2 * len(MAZE_FRICTIONS)), squeeze=False)
    mids = [0.5 * (lo + min(hi, 0.4)) for lo, hi in zip(edges[:-1], edges[1:])]
    used = [mids[k] for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])) if np.any((disp >= lo) & (disp < hi))]
    k = int(np.argmax(disp))
    lay = layouts[k]
    for axr, mu in zip(ax, MAZE_FRICTIONS):
        mrows = [r for r in rows if r["mu"] == mu]
        for m, c, z in zip(methods, ("tab:green", "tab:red", "tab:blue"), (3, 2, 1)):
            axr[0].plot(used, [r[f"{m}_success"] for r in mrows], "o-", color=c, label=m, zorder=z,
                        lw=3 if z == 3 else 1.5, alpha=0.8)
            axr[1].plot(used, [r[f"{m}_steps"] for r in mrows], "o-", color=c, label=m, zorder=z)
        axr[0].set_xlabel("gap displacement")
        axr[0].set_ylabel(f"success rate (mu = {mu:g})")
        axr[0].legend()
        axr[1].set_xlabel("gap displacement")
        axr[1].set_ylabel("completion time [steps]")
        # Fig. 5.8-like trajectories on the most displaced layout
        for x0, x1, y0, y1 in lay.rectangles():
            axr[2].add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="k"))
        for D in ds.demos:
            axr[2].plot(D[:, 0, 3], D[:, 1, 3], "b-", alpha=0.3)
        for m, c in zip(methods, ("tab:green", "tab:red", "tab:blue")):
            p = np.array(all_results[mu][m][k]["path"])
            ok = "ok" if all_results[mu][m][k]["success"] else "fail"
            axr[2].plot(p[:, 0], p[:, 1], "-", color=c, label=f"{m} ({ok})")
        axr[2].set_xlim(0, 1), axr[2].set_ylim(0, 1), axr[2].set_aspect("equal")
        axr[2].legend(fontsize=8)
        axr[2].set_title(f"layout {k}, displacement {disp[k]:.2f}, mu = {mu:g}")
    ctx.save_figure("fig5_9.png", fig)
    summary["table"] = rows
    return summary


# ------------------------------------------------------------------ Fig. 5.10
#: contact models of Fig. 5.10 (``reproduce fig5.10 --sim NAME``)
PEG_SIMS = ("kinematic", "mujoco")
#: methods of Fig. 5.10: the library's weights, the thesis's weights (Eq. 5.12), pure replay
PEG_METHODS = ("ours", "ours_thesis", "replay")


def _peg_env(sim: str, hole: np.ndarray, cfg: PegConfig):
    if sim == "mujoco":
        return MujocoPegInHole(hole, cfg)
    return KinematicPegInHole(hole, cfg)


def _peg_run(offset, tilt, method: str, ds, cfg: PegConfig, max_steps: int, rng, *, sim: str = "kinematic") -> dict:
    env = _peg_env(sim, mismatched_hole(offset, tilt), cfg)
    if method == "replay":
        pol: Any = ReplayPolicy(ds, dt=DT, v_max=0.005, planar=False)
    else:
        pol = peg_policy(ds, thesis_weights=method == "ours_thesis")
    pol.reset()
    X = env.reset()
    trace = []
    max_depth = -np.inf
    for s in range(max_steps):  # noqa: B007 (s is the step count after the loop)
        X = env.step(X, pol.act(X, rng), DT)
        e = env.errors(X)
        max_depth = max(max_depth, e["depth"])
        trace.append([e["lateral"], e["depth"], e["tilt"], *X[:3, 3]])
        if env.inserted(X):
            break
    e = env.errors(X)
    return {"success": bool(env.inserted(X)), "steps": s + 1, "final_depth": e["depth"], "max_depth": float(max_depth),
            "final_lateral": e["lateral"], "final_tilt": e["tilt"], "trace": trace[:: max(1, len(trace) // 300)]}


def fig5_10(ctx) -> dict:
    """Fig. 5.10: SE(3) peg-in-hole insertion with position and orientation mismatch
    (``--sim kinematic``: the kinematic contact model; ``--sim mujoco``: MuJoCo)."""
    sim = ctx.option("sim", "kinematic")
    if sim not in PEG_SIMS:
        raise InputError(f"fig5.10: --sim must be one of {PEG_SIMS}, got {sim!r}")
    cfg = PEG_CONFIG
    ds = peg_demonstrations(5, cfg, rng=ctx.rng(5, 0))
    n = 3 if ctx.quick else 20
    max_steps = 1000
    rng = ctx.rng(5, 1)
    trials = []
    for _ in range(n):
        a, b = rng.uniform(0, 2 * np.pi, size=2)
        # beyond the chamfer's capture in position (> 3 mm) and orientation (> 4 deg)
        off = rng.uniform(0.0032, 0.0042) * np.array([np.cos(a), np.sin(a)])
        tilt = np.deg2rad(rng.uniform(4.5, 6.0)) * np.array([np.cos(b), np.sin(b)])
        trials.append((off, tilt))
    res: dict[str, list] = {m: [] for m in PEG_METHODS}
    for i, (o, t) in enumerate(trials):  # trial-major, so that an interrupted run holds paired trials
        for m in PEG_METHODS:
            res[m].append(ctx.cached(f"peg_{sim}_{m}_{i}", lambda m=m, o=o, t=t, i=i: _peg_run(
                o, t, m, ds, cfg, max_steps, ctx.rng(5, 2, i), sim=sim)))
    rows = [{"trial": i, "offset_mm": float(np.linalg.norm(o) * 1e3), "tilt_deg": float(np.rad2deg(np.linalg.norm(t))),
             **{f"{m}_success": res[m][i]["success"] for m in PEG_METHODS},
             **{f"{m}_steps": res[m][i]["steps"] for m in PEG_METHODS},
             **{f"{m}_max_depth_mm": res[m][i]["max_depth"] * 1e3 for m in PEG_METHODS}}
            for i, (o, t) in enumerate(trials)]
    ctx.save_text("fig5_10_insertion.csv", _table(rows))
    plt = pyplot()
    fig = plt.figure(figsize=(11, 4))
    k = next((i for i, r in enumerate(res["ours"]) if r["success"]), 0)
    tr = np.array(res["ours"][k]["trace"])
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(tr[:, 3] * 1e3, tr[:, 4] * 1e3, tr[:, 5] * 1e3, "g-")
    o = trials[k][0]
    ax.scatter([o[0] * 1e3], [o[1] * 1e3], [0.0], c="k", marker="x")
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(f"{sim}, trial {k}: tip path ({'inserted' if res['ours'][k]['success'] else 'not inserted'})")
    ax2 = fig.add_subplot(1, 2, 2)
    t = np.arange(len(tr))
    ax2.plot(t, tr[:, 0] * 1e3, label="lateral error [mm]")
    ax2.plot(t, tr[:, 1] * 1e3, label="depth [mm]")
    ax2.plot(t, np.rad2deg(tr[:, 2]), label="tilt error [deg]")
    ax2.axhline(cfg.success_depth * 1e3, color="k", ls=":")
    ax2.set_xlabel("sample")
    ax2.legend(fontsize=8)
    ctx.save_figure("fig5_10.png", fig)
    out: dict[str, Any] = {"n_trials": n, "max_steps": max_steps, "simulator": sim,
                           "success_depth_mm": cfg.success_depth * 1e3, "table": rows}
    for m in PEG_METHODS:
        succ = [r["success"] for r in res[m]]
        kk = int(np.sum(succ))
        out[f"{m}_successes"] = kk
        out[f"{m}_success_rate"] = kk / n
        out[f"{m}_success_wilson95"] = list(wilson_interval(kk, n))
        out[f"{m}_mean_max_depth_mm"] = float(np.mean([r["max_depth"] for r in res[m]]) * 1e3)
        out[f"{m}_mean_steps"] = float(np.mean([r["steps"] for r in res[m] if r["success"]] or [np.nan]))
    return out


EXPERIMENTS = {
    "fig5.3": fig5_3,
    "fig5.4": fig5_4,
    "fig5.5": fig5_5,
    "fig5.7": fig5_7,
    "fig5.9": fig5_9,
    "fig5.10": fig5_10,
}


# ------------------------------------------------------------------ sweep (Fig. 5.9)
from . import SweepDef  # noqa: E402

_MAZE_FIXTURE: dict = {}
_MAZE_BINS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3, np.inf)


def _seed_rng(*keys: int) -> np.random.Generator:
    """The generator ``RunContext(seed=0).rng(*keys)`` gives, without a context."""
    return np.random.default_rng(np.random.SeedSequence([0, *[int(k) for k in keys]]))


def sweep_fig5_9(params: dict, seed: int) -> dict:
    """One Fig. 5.9 unit: ``params["method"]`` ("ours", "replay", "smc") on maze layout ``seed``
    with wall friction ``params["friction"]`` (Coulomb mu; 0 = frictionless sliding).

    Layout ``seed`` and the episode's generator are those of ``reproduce fig5.9`` (layouts are
    drawn one after the other from one generator, so layout ``i`` does not depend on how many
    are drawn). Returns ``success``, the completion ``steps`` (None when not successful) and
    the layout's gap ``displacement``.
    """
    if params["method"] not in ("ours", "replay", "smc"):
        raise ValueError(f"unknown method {params['method']!r}; choose ours, replay or smc")
    if "v" not in _MAZE_FIXTURE:  # the demonstrations, once per worker process
        nominal = MazeLayout()
        _MAZE_FIXTURE["v"] = (nominal, maze_demonstrations(nominal, 5, rng=_seed_rng(4, 0)))
    nominal, ds = _MAZE_FIXTURE["v"]
    layout = sample_layouts(nominal, int(seed) + 1, sigma=params["sigma"], rng=_seed_rng(4, 1))[int(seed)]
    r = _maze_run(params["method"], layout, ds, int(params["max_steps"]), _seed_rng(4, 2, seed),
                  friction=float(params.get("friction", MAZE_FRICTION)))
    return {"success": r["success"], "steps": r["steps"] if r["success"] else None,
            "displacement": float(layout.displacement(nominal))}


def _sweep_fig5_9_figure(rows, records, out_dir):
    """Success rate and completion time against the gap displacement, per method."""
    from .._io import save_figure

    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    edges = np.asarray(_MAZE_BINS)
    for m, c in zip(("ours", "replay", "smc"), ("tab:green", "tab:red", "tab:blue")):
        recs = [r for r in records if r["cell"]["method"] == m]
        if not recs:
            continue
        d = np.array([r["metrics"]["displacement"] for r in recs])
        s = np.array([r["metrics"]["success"] for r in recs], dtype=float)
        st = np.array([np.nan if r["metrics"]["steps"] is None else r["metrics"]["steps"] for r in recs], dtype=float)
        mids, rate, steps = [], [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = (d >= lo) & (d < hi)
            if sel.any():
                mids.append(0.5 * (lo + min(hi, 0.4)))
                rate.append(s[sel].mean())
                ok = st[sel][np.isfinite(st[sel])]
                steps.append(ok.mean() if ok.size else np.nan)
        ax[0].plot(mids, rate, "o-", color=c, label=f"{m} (n={len(recs)})")
        ax[1].plot(mids, steps, "o-", color=c, label=m)
    ax[0].set_xlabel("gap displacement")
    ax[0].set_ylabel("success rate")
    ax[0].legend()
    ax[1].set_xlabel("gap displacement")
    ax[1].set_ylabel("completion time [steps]")
    return [save_figure(fig, out_dir / "fig5_9_sweep.png")]


SWEEPS = {
    "fig5.9": SweepDef(
        task=sweep_fig5_9,
        grid={"friction": [0.0, MAZE_FRICTION], "method": ["ours", "replay", "smc"]},
        seeds=tuple(range(50)),
        metrics=("success", "steps", "displacement"),
        fixed={"max_steps": 1000, "sigma": 0.05},
        quick={"seeds": tuple(range(6))},
        figure=_sweep_fig5_9_figure,
        doc="maze with shifted gaps, 50 layouts x 3 methods x 2 wall-friction models (Fig. 5.9)",
    ),
}
