"""Demo section "wholebody": whole-body ergodic exploration, planar arm and Franka Panda (Ch. 3).

Both robots are driven by :class:`heatfields.ergodic.wholebody.WholeBodyExplorer` (Algorithm 1:
agents on the links sample the HEDAC field, Eq. 3.1-3.3; their pulls are weighted per link by
the manipulability, Eq. 3.6-3.9, and mapped to joint velocities through the damped
pseudoinverse, Eq. 3.13) with the smooth joint command
(:class:`heatfields.ergodic.arm_command.SmoothJointCommand`: gain, saturation at the velocity
limits, acceleration and jerk rate limits, floor / self-collision barrier), as ``explore-arm``
runs them:

* a planar 3-link arm (links 0.2, 0.16, 0.12 m, base at the centre of the unit square; joint
  limits 1 rad/s, 2 rad/s^2, 20 rad/s^3) explores the diffuse two-Gaussian target of Fig. 3.3
  with its last link (non-stationary HEDAC, alpha 16 cell^2, half the speed limit);
* the Franka Panda (its datasheet limits) explores a uniform 0.5 m cube in front of it with the
  agents on links 5-7 (Fig. 3.4 setting "3 links", alpha 4 cell^2, N_k = 3).

Expected: each robot's normalised ergodic metric (Eq. 3.14) falls by at least ``METRIC_FALL``;
the executed joint path (finite differences every ``dt``) stays within the velocity,
acceleration and jerk limits; the Panda's links stay above the floor and no barrier row was
left unmet.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .common import Check, SectionResult

__all__ = ["WholeBodyConfig", "run_wholebody", "planar_demo_arm", "limit_ratios"]

#: least relative fall of the ergodic metric over the run
METRIC_FALL = 0.2
_TOL = 1e-9


@dataclass
class WholeBodyConfig:
    """Sizes of the whole-body section (``quick()`` for tests)."""

    planar_grid: int = 75
    planar_steps: int = 600
    planar_dt: float = 0.05
    panda_cells: int = 30
    panda_steps: int = 400

    @classmethod
    def quick(cls) -> WholeBodyConfig:
        return cls(planar_grid=40, planar_steps=300, panda_cells=20, panda_steps=200)


def planar_demo_arm():
    """The planar 3-link arm of Fig. 3.3 (0.2, 0.16, 0.12 m, base at (0.5, 0.5)) with finite
    joint rate limits: 1 rad/s, 2 rad/s^2, 20 rad/s^3 (``planar_arm`` leaves the acceleration
    and jerk unlimited, which the smooth command then does not bound)."""
    from ...robots import Capsule, LinkGeometry, Robot, SerialChain

    L = np.array([0.2, 0.16, 0.12])
    T = np.eye(4)
    T[:2, 3] = 0.5
    chain = SerialChain(L, np.zeros(3), np.zeros(3), convention="standard", velocity_limit=np.ones(3),
                        acceleration_limit=np.full(3, 2.0), jerk_limit=np.full(3, 20.0), base=T)
    links = {f"link{i + 1}": LinkGeometry([Capsule([-L[i], 0.0, 0.0], [0.0, 0.0, 0.0], 0.0)]) for i in range(3)}
    return Robot(chain, links, name="planar3", planar=True)


def limit_ratios(qs: np.ndarray, dt: float, chain) -> dict:
    """Largest ``|v| / v_max``, ``|a| / a_max``, ``|j| / j_max`` over joints and steps of the
    joint path ``qs`` ``(T + 1, n)`` (finite differences every ``dt`` [s])."""
    v = np.diff(qs, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    return {"velocity": float(np.max(np.abs(v) / chain.velocity_limit)),
            "acceleration": float(np.max(np.abs(a) / chain.acceleration_limit)),
            "jerk": float(np.max(np.abs(j) / chain.jerk_limit))}


def _run(ex, n_steps: int, record_every: int):
    qs, steps, metric = [ex.q.copy()], [0], [ex.ergodicity()]
    t0 = time.perf_counter()
    for t in range(1, n_steps + 1):
        ex.step()
        qs.append(ex.q.copy())
        if t % record_every == 0 or t == n_steps:
            steps.append(t)
            metric.append(ex.ergodicity())
    return np.asarray(qs), np.asarray(steps), np.asarray(metric), time.perf_counter() - t0


def _unmet(ex) -> int:
    """Steps where the smooth command could not meet a barrier row."""
    if ex.command is None:  # pragma: no cover - the demo always runs the smooth command
        raise RuntimeError("the demo's explorers run the smooth command")
    return int(ex.command.n_barrier_unmet)


def _robot_checks(label: str, r: dict) -> list[Check]:
    lim = r["limit_ratios"]
    return [
        Check(f"{label}: metric fall 1 - m_end / m_start", r["metric_fall"], f">= {METRIC_FALL}",
              r["metric_fall"] >= METRIC_FALL),
        Check(f"{label}: max |joint velocity| / limit", lim["velocity"], "<= 1", lim["velocity"] <= 1 + _TOL),
        Check(f"{label}: max |joint acceleration| / limit", lim["acceleration"], "<= 1",
              lim["acceleration"] <= 1 + _TOL),
        Check(f"{label}: max |joint jerk| / limit", lim["jerk"], "<= 1", lim["jerk"] <= 1 + _TOL),
    ]


def run_wholebody(out_dir, *, seed: int = 0, config: WholeBodyConfig | None = None, say=None) -> SectionResult:
    """Run the whole-body section into ``out_dir`` (created); see the module docstring."""
    from ..._io import save_figure, save_npz, write_json
    from ...ergodic.arm_command import motion_statistics
    from ...ergodic.hedac import HEDAC
    from ...ergodic.wholebody import WholeBodyExplorer
    from ...experiments.wholebody import FrankaConfig, franka_config_explorer, franka_setup, planar_targets
    from ...geometry.grid import Grid
    from ...robots.robot import FRANKA_FLANGE, sample_franka_configurations
    from ...viz.figures import pyplot
    from ...viz.html import SceneView
    from ...viz.page import PlotView, line_trace, rounded

    cfg = config or WholeBodyConfig()
    say = say or (lambda msg: None)
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)

    # ---------------------------------------------------------------- planar arm
    say(f"wholebody: planar 3-link arm, {cfg.planar_grid}^2 grid, {cfg.planar_steps} steps")
    grid = Grid((cfg.planar_grid, cfg.planar_grid), 1.0 / cfg.planar_grid)
    arm = planar_demo_arm()
    target = planar_targets(grid)["diffuse"]
    h = HEDAC(grid, target, alpha=16.0 * grid.dx**2, n_k=1, coverage_gain=0.2)
    q0 = rng.uniform(-np.pi, np.pi, 3)
    ex = WholeBodyExplorer(arm, h, q0, active_links=["link3"], dt=cfg.planar_dt, speed=0.5, command="smooth")
    qs, steps, metric, wall = _run(ex, cfg.planar_steps, max(cfg.planar_steps // 40, 1))
    planar = {"robot": arm.name, "grid": [cfg.planar_grid] * 2, "dx_m": grid.dx, "steps": cfg.planar_steps,
              "dt_s": cfg.planar_dt, "q0_rad": q0.tolist(), "metric_initial": float(metric[0]),
              "metric_final": float(metric[-1]), "metric_fall": 1.0 - float(metric[-1] / metric[0]),
              "control_rate_hz": cfg.planar_steps / wall, "limit_ratios": limit_ratios(qs, cfg.planar_dt, arm.chain),
              "motion": motion_statistics(qs, cfg.planar_dt, arm), "barrier_unmet_steps": _unmet(ex),
              "metric_steps": steps.tolist(), "metric": metric.tolist()}
    checks = _robot_checks("planar arm", planar)
    planar_cov = h.coverage.raw.copy()
    Fp = arm.chain.fk(qs)

    # ---------------------------------------------------------------- Franka Panda
    say(f"wholebody: Franka Panda, {cfg.panda_cells}^3 grid, agents on links 5-7, {cfg.panda_steps} steps")
    fc = FrankaConfig(n_cells=cfg.panda_cells, dx=0.5 / cfg.panda_cells, n_steps=cfg.panda_steps)
    fgrid, panda, agents = franka_setup(fc)
    fq0 = sample_franka_configurations(panda, fgrid, 1, rng)[0]
    fex = franka_config_explorer(fc, fgrid, panda, agents, fq0, ["link7", "link6", "link5"])
    fqs, fsteps, fmetric, fwall = _run(fex, cfg.panda_steps, max(cfg.panda_steps // 40, 1))
    fmotion = motion_statistics(fqs, fc.dt, panda, point=(0.0, 0.0, FRANKA_FLANGE))
    franka = {"robot": panda.name, "grid": [cfg.panda_cells] * 3, "dx_m": fgrid.dx, "origin_m": list(fc.origin),
              "steps": cfg.panda_steps, "dt_s": fc.dt, "q0_rad": fq0.tolist(), "active_links": fex.active_links,
              "n_agents": int(sum(len(v) for v in fex.agents.values())), "metric_initial": float(fmetric[0]),
              "metric_final": float(fmetric[-1]), "metric_fall": 1.0 - float(fmetric[-1] / fmetric[0]),
              "control_rate_hz": cfg.panda_steps / fwall, "limit_ratios": limit_ratios(fqs, fc.dt, panda.chain),
              "motion": fmotion, "barrier_unmet_steps": _unmet(fex),
              "metric_steps": fsteps.tolist(), "metric": fmetric.tolist()}
    checks += _robot_checks("Panda", franka)
    checks += [
        Check("Panda: lowest link point above the floor [m]", fmotion["min_floor_clearance"], ">= 0",
              fmotion["min_floor_clearance"] >= 0.0),
        Check("Panda: steps with an unmet barrier row", franka["barrier_unmet_steps"], "= 0",
              franka["barrier_unmet_steps"] == 0),
    ]
    fcov = fex.hedac.coverage.raw.copy()
    Ff = panda.chain.fk(fqs)

    # ---------------------------------------------------------------- figures
    plt = pyplot()
    figures = []
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.6))
    ext = [grid.origin[0], grid.upper[0], grid.origin[1], grid.upper[1]]
    axs[0].imshow(target.T, origin="lower", extent=ext, cmap="Greys")
    axs[0].imshow(planar_cov.T, origin="lower", extent=ext, alpha=0.55)
    for k in np.linspace(0, len(Fp) - 1, 6).astype(int):
        axs[0].plot(Fp[k, :, 0, 3], Fp[k, :, 1, 3], "r-", lw=1.2, alpha=0.7)
    axs[0].plot(Fp[:, -1, 0, 3], Fp[:, -1, 1, 3], "k-", lw=0.5, alpha=0.6)
    axs[0].set_title("planar arm: target (grey), coverage (colour), poses")
    axs[0].set_aspect("equal")
    axs[1].imshow(fcov.max(axis=2).T, origin="lower",
                  extent=[fgrid.origin[0], fgrid.upper[0], fgrid.origin[1], fgrid.upper[1]])
    axs[1].plot(Ff[:, -1, 0, 3], Ff[:, -1, 1, 3], "r-", lw=0.6)
    axs[1].set_title("Panda: coverage (top view, max over z), link-7 path")
    axs[2].plot(steps * cfg.planar_dt, metric / metric[0], label="planar arm")
    axs[2].plot(fsteps * fc.dt, fmetric / fmetric[0], label="Panda (links 5-7)")
    axs[2].set_xlabel("time [s]")
    axs[2].set_ylabel("ergodic metric / start (Eq. 3.14)")
    axs[2].grid(alpha=0.3)
    axs[2].legend()
    save_figure(fig, out / "exploration.png")
    figures.append("exploration.png")

    # ---------------------------------------------------------------- views
    X = grid.centers()
    poses = []
    for k in np.linspace(0, len(Fp) - 1, 5).astype(int):
        poses.append(line_trace(Fp[k, :, 0, 3], Fp[k, :, 1, 3], f"arm at t = {k * cfg.planar_dt:.1f} s",
                                mode="lines+markers", width=4))
    planar_view = PlotView(
        "planar arm: coverage (colour), target (contours), poses and tip path",
        [dict(type="heatmap", x=rounded(X[:, 0, 0]), y=rounded(X[0, :, 1]), z=rounded(planar_cov.T, 4),
              colorscale="Viridis", colorbar=dict(title=dict(text="coverage")), name="coverage"),
         dict(type="contour", x=rounded(X[:, 0, 0]), y=rounded(X[0, :, 1]), z=rounded(target.T, 4),
              contours=dict(coloring="none"), line=dict(color="white", width=1), showscale=False, name="target"),
         line_trace(Fp[:, -1, 0, 3], Fp[:, -1, 1, 3], "tip path", color="#ff7f0e", width=1), *poses],
        layout={"xaxis": {"title": {"text": "x [m]"}}, "yaxis": {"title": {"text": "y [m]"}, "scaleanchor": "x"}},
        height=620, info={"metric start": round(planar["metric_initial"], 5),
                          "metric end": round(planar["metric_final"], 5)})
    C = fgrid.centers()
    c = fcov / max(float(fcov.max()), 1e-300)
    sel = c > 0.05
    pts = C[sel]
    keep = np.linspace(0, len(pts) - 1, min(len(pts), 5000)).astype(int) if len(pts) else np.zeros(0, dtype=int)
    trajs = [("link 7 path", Ff[:, -1, :3, 3])]
    for k in np.linspace(0, len(Ff) - 1, 4).astype(int):
        trajs.append((f"Panda at t = {k * fc.dt:.1f} s (joint origins)", Ff[k, :, :3, 3]))
    panda_view = SceneView(
        name="Panda: covered cells (colour = coverage, cells above 5% of the maximum), poses and link-7 path",
        points=pts[keep] if len(pts) else C.reshape(-1, 3)[:1], color=c[sel][keep] if len(pts) else None,
        color_label="coverage / max", trajectories=trajs,
        info={"metric start": round(franka["metric_initial"], 5), "metric end": round(franka["metric_final"], 5),
              "agents": franka["n_agents"]})
    curves = PlotView("ergodic metric over time (relative to the start)", [
        line_trace(steps * cfg.planar_dt, metric / metric[0], "planar arm"),
        line_trace(fsteps * fc.dt, fmetric / fmetric[0], "Panda (links 5-7)")],
        layout={"xaxis": {"title": {"text": "time [s]"}},
                "yaxis": {"title": {"text": "metric / metric at t = 0"}, "rangemode": "tozero"}})
    save_npz(out / "paths.npz", planar_q=qs, planar_dt=np.asarray(cfg.planar_dt), panda_q=fqs,
             panda_dt=np.asarray(fc.dt), planar_coverage=planar_cov, panda_coverage=fcov)
    summary: dict = {"config": asdict(cfg), "seed": seed, "planar": planar, "panda": franka, "arrays": "paths.npz",
               "checks": [ch.as_dict() for ch in checks], "figures": figures,
               "wall_time_s": time.perf_counter() - t_start}
    write_json(out / "summary.json", summary)
    return SectionResult("wholebody", "Whole-body exploration: planar arm and Franka Panda (Ch. 3)", checks, summary,
                         views=[planar_view, panda_view, curves], figures=figures, text=_text(planar, franka),
                         wall_time_s=summary["wall_time_s"])


def _text(p: dict, f: dict) -> str:
    def robot(r: dict, name: str) -> str:
        lim = r["limit_ratios"]
        return (f"<li><b>{name}</b>: metric {r['metric_initial']:.4f} &rarr; {r['metric_final']:.4f} "
                f"({100 * r['metric_fall']:.0f}% lower after {r['steps']} steps of {r['dt_s']:g} s, "
                f"{r['control_rate_hz']:.0f} Hz); peak joint velocity / acceleration / jerk at "
                f"{100 * lim['velocity']:.0f}% / {100 * lim['acceleration']:.0f}% / {100 * lim['jerk']:.0f}% of the "
                f"limits; velocity sign flips on {100 * r['motion']['velocity_sign_flip_fraction']:.0f}% of the steps"
                "</li>")

    return (
        "<p><b>What is shown.</b> Whole-body ergodic exploration (thesis Ch. 3, Algorithm 1): agents sampled on "
        "the robot's links read the HEDAC potential (Eq. 3.1-3.3); each link's pull is weighted by its "
        "manipulability (Eq. 3.6-3.9) and the joint velocity comes from the damped pseudoinverse (Eq. 3.13), "
        "passed through the smooth command (gain, saturation at the velocity limits, acceleration and jerk rate "
        "limits, floor and self-collision barrier) instead of the thesis's constant-speed rescaling. Left: a "
        "planar 3-link arm covering the diffuse target of Fig. 3.3 with its last link; right: the Franka Panda "
        f"covering a 0.5 m cube with {f['n_agents']} agents on links 5-7 (Fig. 3.4). The metric is the normalised "
        "ergodicity of Eq. 3.14 (0 = coverage distributed like the target).</p><ul>"
        + robot(p, "planar arm") + robot(f, "Panda")
        + f"</ul><p>The Panda's lowest link point stayed {1e3 * f['motion']['min_floor_clearance']:.0f} mm above the "
        f"floor; barrier rows left unmet on {f['barrier_unmet_steps']} steps.</p>")
