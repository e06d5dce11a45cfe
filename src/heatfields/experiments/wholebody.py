"""Whole-body ergodic exploration experiments of thesis Ch. 3 (Fig. 3.3, 3.4, 3.5).

``heatfields reproduce fig3.3 [--quick]``: planar 3-link arm on a 75x75 grid, SMC vs passive vs
active/stationary vs active/non-stationary, one diffuse and one fine target.
``fig3.4``: Franka Panda, uniform 50^3 cube of 1 cm cells, agents on links 5-7, 1/2/3 active links.
``fig3.5``: time to first contact with a hidden sphere, whole-body ergodic exploration vs a planned
raster search from two start poses.

Unit conventions: the planar domain is the unit square [m] with 75 cells of 1/75 m; the HEDAC
smoothing coefficients are given in cell^2 and converted; lengths of Eq. 3.7-3.8 are measured in
units of the sensing links' size (see :mod:`heatfields.ergodic.wholebody`). The tuned values (coverage gain 0.2, alpha 16 and
400 cell^2) were chosen on four initial configurations that are not among the experiment's seeds.
"""

from __future__ import annotations

import functools
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from .._progress import progress
from ..ergodic.arm_command import motion_statistics
from ..ergodic.hedac import HEDAC
from ..ergodic.smc import SMC
from ..ergodic.wholebody import TipExplorer, WholeBodyExplorer, franka_explorer
from ..geometry.grid import Grid
from ..robots.chain import damped_pinv
from ..robots.robot import FRANKA_FLANGE, franka_panda, franka_sensing_agents, planar_arm, sample_franka_configurations
from . import RunContext

__all__ = [
    "PlanarConfig", "planar_setup", "planar_targets", "run_planar", "FrankaConfig", "franka_setup",
    "sample_franka_configurations", "franka_config_explorer", "run_franka", "first_contact", "raster_waypoints", "track_path",
    "EXPERIMENTS",
]

METHODS = ("smc", "passive", "active_stationary", "active_nonstationary", "active_stationary_equal_alpha")
LABELS = {"smc": "SMC", "passive": "passive", "active_stationary": "active / stationary",
          "active_nonstationary": "active / non-stationary",
          "active_stationary_equal_alpha": "active / stationary, equal α"}


# =============================================================================== planar (Fig. 3.3)
@dataclass
class PlanarConfig:
    """Settings of the planar experiment (Fig. 3.2-3.3)."""

    n_grid: int = 75
    lengths: tuple = (0.2, 0.16, 0.12)
    n_steps: int = 1000
    n_configs: int = 100
    n_basis: int = 20
    record_every: int = 25
    dt: float = 0.05
    speed: float = 0.5
    coverage_gain: float = 0.2
    alpha_nonstationary: float = 16.0  # [cell^2]
    alpha_stationary: float = 400.0  # [cell^2] (the thesis's tuned value)
    n_k: int = 1
    #: joint command of the active planar runs: the thesis's constant speed keeps Fig. 3.3 comparable
    command: str = "constant_speed"


def planar_setup(cfg: PlanarConfig):
    """``(grid, robot)``: the unit square with ``n_grid^2`` cells and the arm based at its centre."""
    grid = Grid((cfg.n_grid, cfg.n_grid), 1.0 / cfg.n_grid)
    robot = planar_arm(list(cfg.lengths), base=(0.5, 0.5))
    return grid, robot


def planar_targets(grid: Grid) -> dict[str, np.ndarray]:
    """The diffuse target (two wide Gaussians) and the fine target (a thin arc and a thin bar).

    Both lie within the arm's reach; the fine shapes are 3 cells wide and placed so that the last
    link can lie along them.
    """
    X = grid.centers()
    diffuse = np.exp(-((X - [0.3, 0.68]) ** 2).sum(-1) / (2 * 0.1**2)) + np.exp(-((X - [0.7, 0.35]) ** 2).sum(-1) / (2 * 0.12**2))
    d = X - 0.5
    r = np.linalg.norm(d, axis=-1)
    ang = np.arctan2(d[..., 1], d[..., 0])
    arc = (np.abs(r - 0.28) < 0.02) & (ang > np.deg2rad(15)) & (ang < np.deg2rad(165))
    p0, p1 = np.array([0.22, 0.33]), np.array([0.42, 0.17])
    v = p1 - p0
    t = np.clip(((X - p0) @ v) / (v @ v), 0.0, 1.0)
    bar = np.linalg.norm(X - (p0 + t[..., None] * v), axis=-1) < 0.02
    fine = (arc | bar).astype(float)
    return {"diffuse": diffuse, "fine": fine}


def _planar_explorer(method: str, cfg: PlanarConfig, grid, robot, target, q0):
    cells2 = grid.dx**2
    kw: dict[str, Any] = dict(dt=cfg.dt, speed=cfg.speed)
    if method == "smc":
        return TipExplorer(robot, SMC(grid, target, cfg.n_basis), q0, **kw)
    if method == "passive":
        h = HEDAC(grid, target, alpha=cfg.alpha_nonstationary * cells2, n_k=cfg.n_k, coverage_gain=cfg.coverage_gain)
        return TipExplorer(robot, h, q0, **kw)
    if method == "active_stationary":
        h = HEDAC(grid, target, stationary=True, alpha=cfg.alpha_stationary * cells2, coverage_gain=cfg.coverage_gain)
    elif method == "active_stationary_equal_alpha":  # the fair comparison: the non-stationary run's alpha
        h = HEDAC(grid, target, stationary=True, alpha=cfg.alpha_nonstationary * cells2, coverage_gain=cfg.coverage_gain)
    elif method == "active_nonstationary":
        h = HEDAC(grid, target, alpha=cfg.alpha_nonstationary * cells2, n_k=cfg.n_k, coverage_gain=cfg.coverage_gain)
    else:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
    last = robot.chain.link_names[-1]
    return WholeBodyExplorer(robot, h, q0, active_links=[last], command=cfg.command, **kw)


def run_planar(method: str, target, q0, cfg: PlanarConfig | None = None, *, keep_path: bool = False) -> dict:
    """One planar run: the metric (Eq. 3.14) of the last link's coverage every ``record_every`` steps.

    Returns ``{"steps", "ergodicity", "seconds"}`` (+ ``"q"`` ``(T + 1, 3)`` with ``keep_path``).
    """
    cfg = cfg or PlanarConfig()
    grid, robot = planar_setup(cfg)
    ex = _planar_explorer(method, cfg, grid, robot, target, np.asarray(q0, dtype=float))
    steps, vals, qs = [], [], [ex.q.copy()]
    t0 = time.perf_counter()
    for t in range(1, cfg.n_steps + 1):
        ex.step()
        if keep_path:
            qs.append(ex.q.copy())
        if t % cfg.record_every == 0 or t == cfg.n_steps:
            steps.append(t)
            vals.append(ex.ergodicity())
    out = {"steps": steps, "ergodicity": vals, "seconds": time.perf_counter() - t0}
    if keep_path:
        out["q"] = np.asarray(qs)
        out["coverage"] = ex.coverage.raw.copy() if hasattr(ex, "coverage") else ex.hedac.coverage.raw.copy()
    return out


def _mean_std_plot(ax, steps, curves: dict, title: str):
    for name, arr in curves.items():
        arr = np.asarray(arr)
        m, s = arr.mean(0), arr.std(0)
        ax.plot(steps, m, label=LABELS.get(name, name))
        ax.fill_between(steps, m - s, m + s, alpha=0.2)
    ax.set_xlabel("time step")
    ax.set_ylabel("normalised ergodicity (Eq. 3.14)")
    ax.set_title(title)
    ax.legend(fontsize=8)


def _table(rows: list[tuple], header: tuple) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _mean_ci(x) -> tuple[float, float, float]:
    """Mean and normal-approximation 95% interval ``mean +- 1.96 sd / sqrt(n)`` (NaN width for n < 2)."""
    a = np.asarray(x, dtype=np.float64)
    m = float(a.mean())
    h = 1.96 * float(a.std(ddof=1)) / np.sqrt(a.size) if a.size > 1 else float("nan")
    return m, m - h, m + h


def _fmt_ci(x, scale: float = 1.0, digits: int = 2) -> str:
    m, lo, hi = _mean_ci(np.asarray(x, dtype=np.float64) * scale)
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def fig3_4_motion_table(res: dict, motion: dict, t_final: int,
                        reference: str = "3 links, constant speed") -> tuple[str, dict]:
    """Markdown table and summary of Fig. 3.4's motion statistics, with 95% intervals over the
    configurations: final ε, its paired ratio to the constant-speed command on the same start
    (``reference``), flange reversals, joint-velocity sign flips, acceleration-limit exceedances,
    and the lowest link capsule above the floor (the mean of the per-run minima, and the minimum)."""
    ref = np.asarray(res[reference])[:, -1] if reference in res else None
    rows, out = [], {}
    for s in res:
        M = motion[s]
        fin = np.asarray(res[s])[:, -1]
        ratio = fin / ref[: len(fin)] if ref is not None else None
        floor = np.array([m["min_floor_clearance"] for m in M])
        rows.append((s, _fmt_ci(fin, digits=5), "—" if ratio is None else _fmt_ci(ratio, digits=3),
                     _fmt_ci([m["flange_reversal_fraction"] for m in M], 100, 1),
                     _fmt_ci([m["velocity_sign_flip_fraction"] for m in M], 100, 1),
                     _fmt_ci([m["acceleration_exceed_fraction"] for m in M], 100, 1),
                     f"{np.median([m['acceleration_exceed_median_factor'] for m in M]):.2f}",
                     _fmt_ci(floor, 100, 1), f"{floor.min() * 100:.1f}"))
        out[s] = {"eps_final": _mean_ci(fin), "eps_ratio_to_constant_speed": None if ratio is None else _mean_ci(ratio),
                  "flange_reversal_fraction": _mean_ci([m["flange_reversal_fraction"] for m in M]),
                  "velocity_sign_flip_fraction": _mean_ci([m["velocity_sign_flip_fraction"] for m in M]),
                  "acceleration_exceed_fraction": _mean_ci([m["acceleration_exceed_fraction"] for m in M]),
                  "min_floor_clearance_mean": _mean_ci(floor), "min_floor_clearance_min": float(floor.min()),
                  "n_configs": int(len(fin))}
    header = ("active links", f"ε at t={t_final}", "ε / ε(constant speed), paired", "flange reversals [%]",
              "joint-velocity sign flips [%]", "acceleration-limit exceedances [%]", "median exceedance factor",
              "lowest capsule above floor, per-run minimum [cm]", "lowest over all runs [cm]")
    return _table(rows, header), out


def _capsule_traces(robot, F, links, color, name, showlegend=True):
    """Plotly line traces approximating link capsules at frames ``F`` (n+1, 4, 4)."""
    import plotly.graph_objects as go

    xs, ys, zs = [], [], []
    for l in links:
        T = F[robot.chain.link_index(l)]
        for c in robot.geometry(l).capsules:
            a = T[:3, :3] @ c.p0 + T[:3, 3]
            b = T[:3, :3] @ c.p1 + T[:3, 3]
            xs += [a[0], b[0], None]
            ys += [a[1], b[1], None]
            zs += [a[2], b[2], None]
    return go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", line=dict(color=color, width=10), name=name, showlegend=showlegend)


def fig3_3(ctx: RunContext) -> dict:
    """Planar 3-link arm: SMC vs passive vs active/stationary vs active/non-stationary (Fig. 3.2-3.3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = PlanarConfig()
    if ctx.quick:
        cfg.n_configs = 6
    grid, robot = planar_setup(cfg)
    targets = planar_targets(grid)
    q0s = [ctx.rng(i).uniform(-np.pi, np.pi, 3) for i in range(cfg.n_configs)]
    results: dict[str, dict[str, list]] = {t: {m: [] for m in METHODS} for t in targets}
    steps: Any = None  # the record steps, set by every job (there is at least one)
    jobs = [(t, m, i) for t in targets for i in range(cfg.n_configs) for m in METHODS]
    for tname, method, i in progress(jobs, desc="fig3.3", enabled=ctx.progress):
        key = f"{tname}_{method}_{i:03d}"
        r = ctx.cached(key, lambda: run_planar(method, targets[tname], q0s[i], cfg))
        results[tname][method].append(r["ergodicity"])
        steps = r["steps"]

    summary: dict[str, Any] = {"config": asdict(cfg)}
    rows = []
    for tname in targets:
        for m in METHODS:
            arr = np.asarray(results[tname][m])
            mid = len(steps) // 2 - 1
            ci = 1.96 * arr[:, -1].std(ddof=1) / np.sqrt(len(arr)) if len(arr) > 1 else float("nan")
            alpha_m = {"active_stationary": cfg.alpha_stationary, "smc": "-"}.get(m, cfg.alpha_nonstationary)
            rows.append((tname, LABELS[m], alpha_m, f"{arr[:, mid].mean():.4f} ± {arr[:, mid].std():.4f}",
                         f"{arr[:, -1].mean():.4f} ± {arr[:, -1].std():.4f}",
                         f"[{arr[:, -1].mean() - ci:.4f}, {arr[:, -1].mean() + ci:.4f}]"))
            summary[f"{tname}_{m}_final_mean"] = float(arr[:, -1].mean())
            summary[f"{tname}_{m}_final_std"] = float(arr[:, -1].std())
        fin = {m: np.asarray(results[tname][m])[:, -1] for m in METHODS}
        summary[f"{tname}_best"] = min(fin, key=lambda m: fin[m].mean())
        summary[f"{tname}_nonstationary_beats_smc_and_passive_fraction"] = float(
            np.mean((fin["active_nonstationary"] < fin["smc"]) & (fin["active_nonstationary"] < fin["passive"])))
        # paired differences stationary - non-stationary (positive: non-stationary better), 95% CI
        for st in ("active_stationary", "active_stationary_equal_alpha"):
            dlt = fin[st] - fin["active_nonstationary"]
            half = 1.96 * dlt.std(ddof=1) / np.sqrt(len(dlt)) if len(dlt) > 1 else float("nan")
            summary[f"{tname}_{st}_minus_nonstationary_mean"] = float(dlt.mean())
            summary[f"{tname}_{st}_minus_nonstationary_ci95"] = [float(dlt.mean() - half), float(dlt.mean() + half)]
    table = _table(rows, ("target", "method", "α [cell²]", f"ε at t={steps[len(steps) // 2 - 1]}", f"ε at t={steps[-1]}",
                          f"95% CI of mean ε at t={steps[-1]}"))
    ctx.save_text("table_fig3_3.md", f"# Fig. 3.3: normalised ergodicity, mean ± std over {cfg.n_configs} initial configurations\n\n" + table)
    ctx.save_json("results_fig3_3.json", {"steps": steps, "results": results})

    fig, axs = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, tname in zip(axs, targets):
        _mean_std_plot(ax, steps, results[tname], f"{tname} target ({cfg.n_configs} configurations)")
        inset = ax.inset_axes([0.68, 0.5, 0.3, 0.3])
        inset.imshow(targets[tname].T, origin="lower", cmap="Greys", extent=[0, 1, 0, 1])
        inset.set_xticks([])
        inset.set_yticks([])
    ctx.save_figure("fig3_3.png", fig)

    # Fig. 3.2-style trajectories for the first configuration on the fine target
    paths = {m: run_planar(m, targets["fine"], q0s[0], cfg, keep_path=True) for m in METHODS}
    fig, axs = plt.subplots(1, len(METHODS), figsize=(4 * len(METHODS), 4.2))
    for ax, m in zip(axs, METHODS):
        ax.imshow(targets["fine"].T, origin="lower", cmap="Greys", extent=[0, 1, 0, 1], alpha=0.6)
        Fs = robot.chain.fk(paths[m]["q"])
        for k in range(0, len(Fs), 50):
            pts = Fs[k, :, :2, 3]
            ax.plot(pts[:, 0], pts[:, 1], "-", color=plt.cm.autumn(k / len(Fs)), lw=1.0, alpha=0.35 + 0.65 * (1 - k / len(Fs)))
        ax.plot(Fs[:, -1, 0, 3], Fs[:, -1, 1, 3], "b--", lw=0.6)
        ax.set_title(f"{LABELS[m]}: ε={paths[m]['ergodicity'][-1]:.4f}")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
    ctx.save_figure("fig3_2_trajectories.png", fig)
    ctx.save_npz("fig3_2_paths.npz", **{f"q_{m}": paths[m]["q"] for m in METHODS}, **{f"coverage_{m}": paths[m]["coverage"] for m in METHODS})

    import plotly.graph_objects as go

    figh = go.Figure()
    x, y = grid.axes()
    figh.add_trace(go.Surface(x=x, y=y, z=np.zeros_like(targets["fine"]).T - 0.01, surfacecolor=targets["fine"].T,
                              colorscale="Greys", showscale=False, opacity=0.6, name="fine target"))
    colors = {"smc": "orange", "passive": "green", "active_stationary": "purple", "active_nonstationary": "blue",
              "active_stationary_equal_alpha": "red"}
    for m in METHODS:
        Fs = robot.chain.fk(paths[m]["q"])
        t = np.arange(len(Fs)) / len(Fs)
        figh.add_trace(go.Scatter3d(x=Fs[:, -1, 0, 3], y=Fs[:, -1, 1, 3], z=t, mode="lines",
                                    line=dict(color=colors[m], width=3), name=f"{LABELS[m]} tip (z = time)"))
        figh.add_trace(_capsule_traces(robot, Fs[-1], robot.chain.link_names[1:], colors[m], f"{LABELS[m]} final arm"))
    figh.update_layout(title="Fig. 3.2/3.3: planar arm on the fine target (z axis = normalised time)",
                       scene=dict(aspectmode="manual", aspectratio=dict(x=1, y=1, z=0.6)))
    ctx.save_page("fig3_3_view.html", figh)
    summary["n_configs"] = cfg.n_configs
    return summary


# =============================================================================== Franka (Fig. 3.4, 3.5)
@dataclass
class FrankaConfig:
    """Settings of the Franka experiments (Fig. 3.4-3.5)."""

    n_cells: int = 50
    dx: float = 0.01
    origin: tuple = (0.25, -0.25, 0.05)
    agent_spacing: float = 0.02
    n_steps: int = 1000
    n_configs: int = 30
    record_every: int = 25
    dt: float = 0.05
    speed: float | None = None  # None: 0.5 (constant speed) / 1 (smooth: saturation at the limits)
    n_k: int = 3
    alpha: float = 4.0  # [cell^2]
    command: str = "smooth"  # or "constant_speed" (the thesis)
    coverage_gain: float = 0.2
    sphere_radius: float = 0.033
    n_spheres: int = 30
    contact_steps: int = 3000


def franka_setup(cfg: FrankaConfig):
    """``(grid, robot, agents)``: the cube grid, the Panda and the agents on links 5-7."""
    grid = Grid((cfg.n_cells,) * 3, cfg.dx, origin=cfg.origin)
    robot = franka_panda()
    agents = franka_sensing_agents(robot, cfg.agent_spacing, rng=0)
    return grid, robot, agents


def franka_config_explorer(cfg: FrankaConfig, grid, robot, agents, q0, active, manip="task", command=None):
    """:func:`heatfields.ergodic.wholebody.franka_explorer` with the settings of ``cfg``."""
    return franka_explorer(grid, robot, agents, q0, active, alpha_cells=cfg.alpha, n_k=cfg.n_k,
                           coverage_gain=cfg.coverage_gain, dt=cfg.dt, speed=cfg.speed, manipulability=manip,
                           command=cfg.command if command is None else command)


SETTINGS: dict[str, tuple[list[str], str] | tuple[list[str], str, str]] = {
    "1 link (7)": (["link7"], "task"),
    "2 links (6, 7)": (["link7", "link6"], "task"),
    "3 links (5, 6, 7)": (["link7", "link6", "link5"], "task"),
    "3 links, translational mu": (["link7", "link6", "link5"], "translational"),
    # the thesis's constant-speed command, for the before/after comparison of the smooth command
    "3 links, constant speed": (["link7", "link6", "link5"], "task", "constant_speed"),
}


def run_franka(setting: str, q0, cfg: FrankaConfig | None = None, *, keep_path: bool = False) -> dict:
    """One Franka exploration run; ergodicity of the coverage of links 5-7 over time and the rate [Hz]."""
    cfg = cfg or FrankaConfig()
    grid, robot, agents = franka_setup(cfg)
    active, manip, *command = SETTINGS[setting]
    if command:
        cfg = replace(cfg, command=command[0])
    ex = franka_config_explorer(cfg, grid, robot, agents, np.asarray(q0, dtype=float), active, manip)
    steps, vals, qs, weights = [], [], [ex.q.copy()], []
    t_ctrl = 0.0
    for t in range(1, cfg.n_steps + 1):
        t0 = time.perf_counter()
        ex.step()
        t_ctrl += time.perf_counter() - t0
        qs.append(ex.q.copy())
        if t % cfg.record_every == 0 or t == cfg.n_steps:
            steps.append(t)
            vals.append(ex.ergodicity())
            weights.append(ex.last["link_weights"].tolist())
    out = {"steps": steps, "ergodicity": vals, "rate_hz": cfg.n_steps / t_ctrl, "link_weights": weights,
           "motion": motion_statistics(np.asarray(qs), cfg.dt, robot, point=(0.0, 0.0, FRANKA_FLANGE))}
    if keep_path:
        out["q"] = np.asarray(qs)
        out["coverage"] = ex.hedac.coverage.raw.copy()
    return out


def fig3_4(ctx: RunContext) -> dict:
    """Franka Panda, 50^3 cube: 1/2/3 active links (agents on links 5-7), N_k = 3 (Fig. 3.4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = FrankaConfig()
    if ctx.quick:
        cfg.n_configs, cfg.n_steps = 3, 200
    grid, robot, _ = franka_setup(cfg)
    q0s = sample_franka_configurations(robot, grid, cfg.n_configs, ctx.rng(1000))
    res: dict[str, list] = {s: [] for s in SETTINGS}
    rates: dict[str, list[float]] = {s: [] for s in SETTINGS}
    motion: dict[str, list[dict]] = {s: [] for s in SETTINGS}
    jobs = [(s, i) for i in range(cfg.n_configs) for s in SETTINGS]
    steps: Any = None  # the record steps, set by every job (there is at least one)
    for s, i in progress(jobs, desc="fig3.4", enabled=ctx.progress):
        key = f"{s.replace(' ', '_').replace(',', '').replace('(', '').replace(')', '')}_{i:03d}"
        r = ctx.cached(key, lambda: run_franka(s, q0s[i], cfg))
        res[s].append(r["ergodicity"])
        rates[s].append(r["rate_hz"])
        motion[s].append(r["motion"])
        steps = r["steps"]
    i500 = min(range(len(steps)), key=lambda k: abs(steps[k] - 500))
    rows = []
    summary: dict[str, Any] = {"config": asdict(cfg)}
    for s in SETTINGS:
        arr = np.asarray(res[s])
        rows.append((s, f"{arr[:, i500].mean():.5f} ± {arr[:, i500].std():.5f}", f"{arr[:, -1].mean():.5f} ± {arr[:, -1].std():.5f}",
                     f"{np.median(rates[s]):.0f}"))
        key = s.split(" (")[0].replace(" ", "_").replace(",", "")
        summary[f"{key}_final_mean"] = float(arr[:, -1].mean())
        summary[f"{key}_rate_hz"] = float(np.median(rates[s]))
    motion_table, motion_summary = fig3_4_motion_table(res, motion, steps[-1])
    summary["motion"] = motion_summary
    for s in SETTINGS:
        key = s.split(" (")[0].replace(" ", "_").replace(",", "")
        summary[f"{key}_motion"] = {k: float(np.mean([m[k] for m in motion[s]])) for k in motion[s][0]}
    ctx.save_text("table_fig3_4.md", f"# Fig. 3.4: Franka, normalised ergodicity (mean ± std, {cfg.n_configs} configurations)\n\n"
                  + _table(rows, ("active links", f"ε at t={steps[i500]}", f"ε at t={steps[-1]}", "control rate [Hz]"))
                  + f"\n## Smoothness of the joint paths (mean [95% CI] over {cfg.n_configs} configurations)\n\n"
                  + motion_table)
    ctx.save_json("results_fig3_4.json", {"steps": steps, "results": res, "rates_hz": rates})
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw=dict(width_ratios=[2, 1]))
    _mean_std_plot(axs[0], steps, res, f"Franka, uniform cube ({cfg.n_configs} configurations)")
    axs[1].boxplot([np.asarray(res[s])[:, i500] for s in SETTINGS], tick_labels=[s.replace(", ", ",\n") for s in SETTINGS])
    axs[1].set_title(f"t = {steps[i500]}")
    axs[1].tick_params(axis="x", labelsize=7)
    ctx.save_figure("fig3_4.png", fig)

    # 3D view of one run with three active links
    r = run_franka("3 links (5, 6, 7)", q0s[0], cfg, keep_path=True)
    ctx.save_npz("fig3_4_path.npz", q=r["q"], coverage=r["coverage"])
    _franka_html(ctx, "fig3_4_view.html", robot, grid, r["q"], r["coverage"], "Fig. 3.4: whole-body exploration of the cube (3 active links)")
    summary["n_configs"] = cfg.n_configs
    return summary


def _franka_html(ctx, name, robot, grid, qs, coverage, title, extra=()):
    import plotly.graph_objects as go

    F = robot.chain.fk(qs)
    fig = go.Figure()
    lo, hi = grid.origin, grid.upper
    cx = [lo[0], hi[0], hi[0], lo[0], lo[0], None, lo[0], hi[0], hi[0], lo[0], lo[0], None, lo[0], lo[0], None, hi[0], hi[0], None, hi[0], hi[0], None, lo[0], lo[0]]
    cy = [lo[1], lo[1], hi[1], hi[1], lo[1], None, lo[1], lo[1], hi[1], hi[1], lo[1], None, lo[1], lo[1], None, lo[1], lo[1], None, hi[1], hi[1], None, hi[1], hi[1]]
    cz = [lo[2]] * 5 + [None] + [hi[2]] * 5 + [None, lo[2], hi[2], None, lo[2], hi[2], None, lo[2], hi[2], None, lo[2], hi[2]]
    fig.add_trace(go.Scatter3d(x=cx, y=cy, z=cz, mode="lines", line=dict(color="black", width=2), name="target cube"))
    if coverage is not None:
        c = coverage / max(coverage.max(), 1e-300)
        sel = c > 0.05
        pts = grid.centers()[sel]
        if len(pts) > 20000:
            pts, cv = pts[:: len(pts) // 20000 + 1], c[sel][:: len(pts) // 20000 + 1]
        else:
            cv = c[sel]
        fig.add_trace(go.Scatter3d(x=pts[:, 0], y=pts[:, 1], z=pts[:, 2], mode="markers",
                                   marker=dict(size=2, color=cv, colorscale="Viridis", opacity=0.25), name="coverage"))
    flange = F[:, 7, :3, 3] + FRANKA_FLANGE * F[:, 7, :3, 2]
    fig.add_trace(go.Scatter3d(x=flange[:, 0], y=flange[:, 1], z=flange[:, 2], mode="lines", line=dict(color="red", width=3), name="flange path"))
    links = [f"link{i}" for i in range(8)]
    n = len(F)
    for k, idx in enumerate(np.linspace(0, n - 1, 4).astype(int)):
        fig.add_trace(_capsule_traces(robot, F[idx], links, f"rgba(40,90,200,{0.25 + 0.75 * k / 3:.2f})", f"robot at step {idx}"))
    for tr in extra:
        fig.add_trace(tr)
    fig.update_layout(title=title, scene=dict(aspectmode="data"))
    ctx.save_page(name, fig)


# ------------------------------------------------------------------------------- Fig. 3.5
def first_contact(robot, qs: np.ndarray, centers: np.ndarray, radius: float, links=("link5", "link6", "link7")) -> np.ndarray:
    """First step index at which any capsule of ``links`` touches each sphere; ``len(qs)`` if never.

    Args:
        qs: ``(T, 7)`` joint path. centers: ``(S, 3)`` sphere centres [m]. radius: [m].
    """
    F = robot.chain.fk(qs)
    T, S = len(qs), len(centers)
    hit = np.zeros((T, S), dtype=bool)
    for l in links:
        Fl = F[:, robot.chain.link_index(l)]
        R, p = Fl[:, :3, :3], Fl[:, :3, 3]
        local = np.einsum("tji,tsj->tsi", R, centers[None, :, :] - p[:, None, :])  # R^T (c - p)
        d = robot.geometry(l).distance(local.reshape(-1, 3)).reshape(T, S)
        hit |= d <= radius
    first = np.where(hit.any(0), hit.argmax(0), T)
    return first


def raster_waypoints(grid: Grid, spacing: float = 0.1, margin: float = 0.05) -> np.ndarray:
    """Boustrophedon search pattern through the grid box: layers from bottom to top, rows along x."""
    lo, hi = grid.origin + margin, grid.upper - margin
    zs = np.arange(lo[2], hi[2] + 1e-9, spacing)
    ys = np.arange(lo[1], hi[1] + 1e-9, spacing)
    pts = []
    for k, z in enumerate(zs):
        rows = ys if k % 2 == 0 else ys[::-1]
        for j, y in enumerate(rows):
            xs = (lo[0], hi[0]) if (j + k) % 2 == 0 else (hi[0], lo[0])
            pts += [(xs[0], y, z), (xs[1], y, z)]
    return np.asarray(pts)


_R_DOWN = np.diag([1.0, -1.0, -1.0])  # flange z pointing down


def _ik(robot, p_target, q_init, R_target=_R_DOWN, iters=300):
    from scipy.spatial.transform import Rotation

    q = q_init.copy()
    for _ in range(iters):
        F = robot.chain.fk(q)
        T = F[7]
        p = T[:3, 3] + FRANKA_FLANGE * T[:3, 2]
        e = np.concatenate([p_target - p, Rotation.from_matrix(R_target @ T[:3, :3].T).as_rotvec()])
        if np.linalg.norm(e) < 1e-6:
            break
        J = robot.chain.jacobian(q, 7, np.array([[0.0, 0.0, FRANKA_FLANGE]]), frames=F)[0]
        dq, _ = damped_pinv(J, e)
        q = robot.chain.clamp(q + np.clip(dq, -0.2, 0.2))
    return q


def track_path(robot, waypoints: np.ndarray, q0: np.ndarray, ee_speed: float, dt: float, speed: float, n_steps: int) -> np.ndarray:
    """Resolved-rate tracking of a waypoint path at constant flange speed (flange pointing down).

    Returns the ``(n_steps + 1, 7)`` joint path (the pattern repeats back and forth if it ends
    before ``n_steps``); joint speeds are limited to ``speed`` times the velocity limits.
    """
    from scipy.spatial.transform import Rotation

    seg = np.diff(waypoints, axis=0)
    L = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    R_des = np.diag([1.0, -1.0, -1.0])
    q = q0.copy()
    out = [q.copy()]
    vmax = speed * robot.chain.velocity_limit
    for t in range(1, n_steps + 1):
        s = (t * ee_speed * dt) % (2 * L[-1])
        s = s if s <= L[-1] else 2 * L[-1] - s
        k = min(np.searchsorted(L, s, side="right") - 1, len(seg) - 1)
        p_des = waypoints[k] + (s - L[k]) / max(L[k + 1] - L[k], 1e-12) * seg[k]
        F = robot.chain.fk(q)
        T = F[7]
        p = T[:3, 3] + FRANKA_FLANGE * T[:3, 2]
        e = np.concatenate([(p_des - p) / dt, 0.5 * Rotation.from_matrix(R_des @ T[:3, :3].T).as_rotvec() / dt])
        J = robot.chain.jacobian(q, 7, np.array([[0.0, 0.0, FRANKA_FLANGE]]), frames=F)[0]
        qd, _ = damped_pinv(J, e)
        sc = np.max(np.abs(qd) / vmax)
        if sc > 1:
            qd = qd / sc
        q = robot.chain.clamp(q + qd * dt)
        out.append(q.copy())
    return np.asarray(out)


def fig3_5(ctx: RunContext) -> dict:
    """Time to first contact with a hidden sphere: whole-body ergodic vs planned search (Fig. 3.5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = FrankaConfig()
    if ctx.quick:
        cfg.n_spheres, cfg.contact_steps = 10, 800
    grid, robot, agents = franka_setup(cfg)
    rng = ctx.rng(2000)
    r = cfg.sphere_radius
    centers = grid.origin + r + rng.random((cfg.n_spheres, 3)) * (grid.extent - 2 * r)
    wps = raster_waypoints(grid)
    q_home = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
    pose1 = _ik(robot, wps[0], q_home)  # bottom layer: links 5-7 inside the cube
    pose2 = _ik(robot, wps[-1], q_home)  # top layer: links above the cube
    results, paths = {}, {}
    for pname, q0 in (("pose 1", pose1), ("pose 2", pose2)):
        def _erg(q0=q0):
            ex = franka_config_explorer(cfg, grid, robot, agents, q0, ["link7", "link6", "link5"])
            qs = [ex.q.copy()]
            for _ in range(cfg.contact_steps):
                ex.step()
                qs.append(ex.q.copy())
            return {"q": np.asarray(qs).tolist()}

        qs = np.asarray(ctx.cached(f"ergodic_{pname.replace(' ', '')}", _erg)["q"])
        paths[f"ergodic from {pname}"] = qs
        results[f"ergodic from {pname}"] = first_contact(robot, qs, centers, r)
    # planned search at the ergodic runs' mean flange speed (same joint speed limits)
    Fe = robot.chain.fk(paths["ergodic from pose 1"])
    fl = Fe[:, 7, :3, 3] + FRANKA_FLANGE * Fe[:, 7, :3, 2]
    ee_speed = float(np.mean(np.linalg.norm(np.diff(fl, axis=0), axis=1)) / cfg.dt)
    for pname, w, q0 in (("path 1-2", wps, pose1), ("path 2-1", wps[::-1], pose2)):
        def _plan(w=w, q0=q0):
            speed = 0.5 if cfg.speed is None else cfg.speed
            return {"q": track_path(robot, w, q0, ee_speed, cfg.dt, speed, cfg.contact_steps).tolist()}

        qs = np.asarray(ctx.cached(f"planned_{pname.replace(' ', '')}", _plan)["q"])
        paths[f"planned {pname}"] = qs
        results[f"planned {pname}"] = first_contact(robot, qs, centers, r)
    rows, summary = [], {"config": asdict(cfg), "ee_speed_m_per_s": ee_speed}
    for k, v in results.items():
        found = v < cfg.contact_steps + 1
        rows.append((k, f"{np.median(v):.0f}", f"{v.mean():.0f} ± {v.std():.0f}", f"{found.sum()}/{len(v)}"))
        key = k.replace(" ", "_").replace("-", "")
        summary[f"{key}_median_steps"] = float(np.median(v))
        summary[f"{key}_found"] = int(found.sum())
    ctx.save_text("table_fig3_5.md", f"# Fig. 3.5: steps until first contact ({cfg.n_spheres} hidden spheres, radius {r} m, "
                  f"cap {cfg.contact_steps} steps, dt {cfg.dt} s)\n\n" + _table(rows, ("method", "median", "mean ± std", "found")))
    ctx.save_json("results_fig3_5.json", {"centers": centers, "first_contact": {k: v for k, v in results.items()}})
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.boxplot([results[k] for k in results], tick_labels=[k.replace(" from", "\nfrom") for k in results])
    ax.set_ylabel("steps until first contact")
    ax.set_title("Fig. 3.5: hidden sphere search")
    ctx.save_figure("fig3_5.png", fig)
    import plotly.graph_objects as go

    sph = go.Scatter3d(x=centers[:, 0], y=centers[:, 1], z=centers[:, 2], mode="markers", marker=dict(size=6, color="green"), name="hidden spheres")
    Fp = robot.chain.fk(paths["planned path 1-2"])
    fp = Fp[:, 7, :3, 3] + FRANKA_FLANGE * Fp[:, 7, :3, 2]
    plan = go.Scatter3d(x=fp[:, 0], y=fp[:, 1], z=fp[:, 2], mode="lines", line=dict(color="orange", width=3), name="planned path 1-2")
    _franka_html(ctx, "fig3_5_view.html", robot, grid, paths["ergodic from pose 1"], None,
                 "Fig. 3.5: ergodic exploration from pose 1 (red) vs planned raster (orange)", extra=(sph, plan))
    return summary


EXPERIMENTS = {"fig3.3": fig3_3, "fig3.4": fig3_4, "fig3.5": fig3_5}


# =============================================================================== sweep (Fig. 3.3)
from . import SweepDef  # noqa: E402


@functools.lru_cache(maxsize=2)
def _planar_fixture(n_steps: int):
    cfg = PlanarConfig(n_steps=n_steps)
    grid, _ = planar_setup(cfg)
    return cfg, planar_targets(grid)


def sweep_fig3_3(params: dict, seed: int) -> dict:
    """One Fig. 3.3 unit: ``params["method"]`` on ``params["target"]`` from initial configuration
    ``seed`` (the same ``q0`` as ``reproduce fig3.3`` draws for configuration ``seed``).

    Returns the normalised ergodicity (Eq. 3.14) at mid-run and at the end, and its curve.
    """
    if params["method"] not in METHODS:
        raise ValueError(f"unknown method {params['method']!r}; choose one of {METHODS}")
    cfg, targets = _planar_fixture(int(params.get("n_steps", PlanarConfig.n_steps)))
    if params["target"] not in targets:
        raise ValueError(f"unknown target {params['target']!r}; choose one of {sorted(targets)}")
    q0 = np.random.default_rng(np.random.SeedSequence([0, int(seed)])).uniform(-np.pi, np.pi, 3)
    r = run_planar(params["method"], targets[params["target"]], q0, cfg)
    mid = len(r["steps"]) // 2 - 1
    return {"eps_mid": r["ergodicity"][mid], "eps_final": r["ergodicity"][-1], "steps": r["steps"],
            "ergodicity": r["ergodicity"]}


def _sweep_fig3_3_figure(rows, records, out_dir):
    """Mean normalised ergodicity over time with its t-based 95% band, per method and target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import t as student_t

    from .._io import save_figure

    tnames = [tn for tn in ("diffuse", "fine") if any(r["cell"]["target"] == tn for r in records)]
    fig, axs = plt.subplots(1, len(tnames), figsize=(6 * len(tnames), 4.5), squeeze=False)
    for ax, tname in zip(axs[0], tnames):
        for m in METHODS:
            curves = [r["metrics"]["ergodicity"] for r in records if r["cell"] == {"method": m, "target": tname}]
            if not curves:
                continue
            steps = next(r["metrics"]["steps"] for r in records if r["cell"]["target"] == tname)
            arr = np.asarray(curves, dtype=float)
            mean = arr.mean(0)
            half = (student_t.ppf(0.975, len(arr) - 1) * arr.std(0, ddof=1) / np.sqrt(len(arr))
                    if len(arr) > 1 else np.zeros_like(mean))
            ax.plot(steps, mean, label=f"{LABELS[m]} (n={len(arr)})")
            ax.fill_between(steps, mean - half, mean + half, alpha=0.2)
        ax.set_xlabel("time step")
        ax.set_ylabel("normalised ergodicity (Eq. 3.14)")
        ax.set_title(f"{tname} target: mean and 95% CI")
        ax.legend(fontsize=8)
    return [save_figure(fig, out_dir / "fig3_3_sweep.png")]


SWEEPS = {
    "fig3.3": SweepDef(
        task=sweep_fig3_3,
        grid={"target": ["diffuse", "fine"], "method": list(METHODS)},
        seeds=tuple(range(PlanarConfig.n_configs)),
        metrics=("eps_mid", "eps_final"),
        quick={"seeds": tuple(range(6))},
        figure=_sweep_fig3_3_figure,
        doc="planar 3-link arm, 100 initial configurations x 4 methods x 2 targets (Fig. 3.3)",
    ),
}
