"""Demo section "imitation": adaptive ergodic imitation in the 2-D maze (Ch. 5, Sec. 5.4.2).

Five demonstrations are collected in the nominal maze (two walls, one 6 cm aperture each).
The method (:func:`heatfields.imitation.maze_policy`: retrieval of demonstration chunks,
anisotropic particle diffusion of the target with the online modulation theta, Eq. 5.4, and
the receding-horizon MMD controller of Eq. 5.10-5.11 with an SE(3) heat kernel) then runs

1. on the **nominal layout** under the default wall friction (``MAZE_FRICTION`` = 0.5):
   expected to reach the goal without touching a wall (required);
2. on a **displaced layout** (the gaps moved by ``SHIFT`` = (+6, -5) cm, beyond the 2 cm free
   play of the apertures, so replaying a demonstration hits the wall) under the same friction:
   reported only. docs/imitation.md documents that with mu = 0.5 the robot is pushed against
   the wall with a tangential component below mu times the normal one and stays pinned (5/50
   layouts succeed, only those within about the free play);
3. on the same displaced layout with **frictionless** walls (the thesis's setting), where
   sliding turns the tangential push into motion along the wall: expected to reach the goal
   (required);
4. replay of the nearest demonstration on the displaced layout with friction, the baseline:
   reported only (it fails by construction).

Each run reports success, steps, wall-contact events and steps in contact.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .common import Check, SectionResult

__all__ = ["ImitationConfig", "run_imitation", "SHIFT"]

#: test-time offsets of the two gap centres [m] of the displaced layout
SHIFT = (0.06, -0.05)


@dataclass
class ImitationConfig:
    """Settings of the imitation section."""

    n_demos: int = 5
    max_steps: int = 600
    shift: tuple = field(default_factory=lambda: SHIFT)

    @classmethod
    def quick(cls) -> ImitationConfig:
        return cls(max_steps=400)  # the frictionless displaced run needs about 200-350 steps


def run_imitation(out_dir, *, seed: int = 0, config: ImitationConfig | None = None, say=None) -> SectionResult:
    """Run the imitation section into ``out_dir`` (created); see the module docstring."""
    from ..._io import save_figure, write_json
    from ...imitation import Maze, MazeLayout, ReplayPolicy, maze_demonstrations, maze_policy, run_maze_episode
    from ...imitation.maze import MAZE_DT, MAZE_FRICTION, MAZE_V_MAX
    from ...viz.figures import pyplot
    from ...viz.page import PlotView, line_trace

    cfg = config or ImitationConfig()
    say = say or (lambda msg: None)
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nominal = MazeLayout()
    displaced = nominal.shifted(list(cfg.shift))
    ds = maze_demonstrations(nominal, cfg.n_demos, rng=seed)
    policy = maze_policy(ds)
    replay = ReplayPolicy(ds, dt=MAZE_DT, v_max=MAZE_V_MAX)
    runs_spec = [
        ("nominal", "ours", nominal, MAZE_FRICTION, True),
        ("displaced", "ours", displaced, MAZE_FRICTION, False),
        ("displaced, frictionless", "ours", displaced, 0.0, True),
        ("displaced, replay baseline", "replay", displaced, MAZE_FRICTION, False),
    ]
    runs: dict = {}
    paths = {}
    checks = []
    for i, (label, method, layout, mu, required) in enumerate(runs_spec):
        say(f"imitation: {label} (mu = {mu:g}, {method}, up to {cfg.max_steps} steps)")
        t0 = time.perf_counter()
        pol = policy if method == "ours" else replay
        res = run_maze_episode(pol, Maze(layout, friction=mu), max_steps=cfg.max_steps, dt=MAZE_DT,
                               rng=seed + 1 + i, reference=ds)
        runs[label] = {
            "method": method, "friction": mu, "gap_centers_m": list(layout.gap_centers),
            "displacement_m": layout.displacement(nominal), "success": bool(res.success), "steps": int(res.steps),
            "time_s": res.steps * MAZE_DT, "wall_contacts": int(res.contacts), "contact_steps": int(res.contact_steps),
            "max_theta": float(res.theta.max()) if len(res.theta) else None,
            "max_deviation_m": res.max_deviation, "wall_time_s": time.perf_counter() - t0,
        }
        paths[label] = res.path
        if label == "nominal":
            checks += [Check("nominal (mu = 0.5): reached the goal", res.success, "yes", bool(res.success)),
                       Check("nominal (mu = 0.5): wall contacts", int(res.contacts), "= 0", res.contacts == 0)]
        else:
            checks.append(Check(f"{label} (mu = {mu:g}, {method}): reached the goal", res.success,
                                "yes" if required else "reported only (documented limitation)" if method == "ours"
                                else "reported only (baseline)", bool(res.success), required=required))

    # ---------------------------------------------------------------- figures and views
    plt = pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(10, 5))
    colors = {"nominal": "#d62728", "displaced": "#9467bd", "displaced, frictionless": "#2ca02c",
              "displaced, replay baseline": "#ff7f0e"}
    for ax, layout, labels, title in ((axs[0], nominal, ["nominal"], "nominal layout"),
                                      (axs[1], displaced, [lab for lab in runs if lab != "nominal"],
                                       f"gaps shifted by {cfg.shift[0]:+.2f}, {cfg.shift[1]:+.2f} m")):
        for x0, x1, y0, y1 in layout.rectangles():
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="k"))
        for D in ds.demos:
            ax.plot(D[:, 0, 3], D[:, 1, 3], "b-", alpha=0.25, lw=0.8)
        for lab in labels:
            r = runs[lab]
            ax.plot(paths[lab][:, 0], paths[lab][:, 1], "--" if "replay" in lab else "-", color=colors[lab],
                    lw=1.2 if "replay" in lab else 2.0,
                    label=f"{lab}: {'success' if r['success'] else 'FAILURE'}, {r['wall_contacts']} contacts")
        ax.plot(*layout.goal, "g*", ms=12)
        ax.set_xlim(0, layout.width)
        ax.set_ylim(0, layout.height)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.legend(fontsize=7, loc="lower right")
    save_figure(fig, out / "maze.png")
    figures = ["maze.png"]

    def maze_view(layout, labels, name):
        shapes = [dict(type="rect", x0=x0, x1=x1, y0=y0, y1=y1, fillcolor="#222222", line=dict(width=0))
                  for x0, x1, y0, y1 in layout.rectangles()]
        data = [line_trace(D[:, 0, 3], D[:, 1, 3], f"demonstration {k + 1}", color="rgba(31,119,180,0.35)", width=1)
                for k, D in enumerate(ds.demos)]
        for lab in labels:
            r = runs[lab]
            data.append(line_trace(paths[lab][:, 0], paths[lab][:, 1],
                                   f"{lab}: {'success' if r['success'] else 'FAILURE'} in {r['steps']} steps, "
                                   f"{r['wall_contacts']} contacts", color=colors[lab], width=3))
        data.append(dict(type="scatter", x=[layout.goal[0]], y=[layout.goal[1]], mode="markers", name="goal",
                         marker=dict(symbol="star", size=14, color="green")))
        return PlotView(name, data, height=560, layout={
            "shapes": shapes, "xaxis": {"range": [0, layout.width], "title": {"text": "x [m]"}},
            "yaxis": {"range": [0, layout.height], "scaleanchor": "x", "title": {"text": "y [m]"}}},
            info={lab: ("success" if runs[lab]["success"] else "failure") + f", {runs[lab]['wall_contacts']} contacts"
                  for lab in labels})

    views = [maze_view(nominal, ["nominal"], "nominal layout, wall friction mu = 0.5"),
             maze_view(displaced, [lab for lab in runs if lab != "nominal"],
                       f"displaced layout (gaps {cfg.shift[0]:+.2f}, {cfg.shift[1]:+.2f} m)")]
    summary: dict = {"config": asdict(cfg), "seed": seed, "default_friction": MAZE_FRICTION, "runs": runs,
               "free_play_m": 0.5 * nominal.gap_width - nominal.agent_radius,
               "checks": [c.as_dict() for c in checks], "figures": figures,
               "wall_time_s": time.perf_counter() - t_start}
    write_json(out / "summary.json", summary)
    return SectionResult("imitation", "Adaptive ergodic imitation in the maze (Ch. 5)", checks, summary, views=views,
                         figures=figures, text=_text(runs, summary), wall_time_s=summary["wall_time_s"])


def _text(runs: dict, s: dict) -> str:
    def row(lab: str) -> str:
        r = runs[lab]
        outcome = "<b>reached the goal</b>" if r["success"] else "<b style='color:#cf222e'>did not reach the goal</b>"
        theta = "" if r["max_theta"] is None else f", max theta {r['max_theta']:.2f}"
        return (f"<li>{lab} ({r['method']}, mu = {r['friction']:g}): {outcome} after {r['steps']} steps "
                f"({r['time_s']:.0f} s), {r['wall_contacts']} wall contact(s), {r['contact_steps']} steps in contact"
                f"{theta}</li>")

    d = runs["displaced"]
    pinned = "" if d["success"] else (
        "<p>Under the default friction the displaced run is pinned against the wall: every plan pushes into it "
        "with a tangential component below mu times the normal one, so it does not slide to the moved gap "
        "(documented in docs/imitation.md: 5/50 displaced layouts under mu = 0.5, 48/50 frictionless). "
        "This is reported, not counted as a demo failure; the frictionless run is the thesis's claim and is "
        "required.</p>")
    return (
        "<p><b>What is shown.</b> Adaptive ergodic imitation (thesis Ch. 5): demonstrations collected in the nominal "
        "maze (blue) are retrieved in chunks, their poses diffused anisotropically into target particles whose "
        "spread theta (Eq. 5.4) grows when the robot stagnates, and a receding-horizon controller minimises the MMD "
        "between its planned poses and the target under an SE(3) heat kernel (Eq. 5.10-5.11). The gaps of the "
        f"displaced layout move beyond the apertures' free play ({100 * s['free_play_m']:.0f} cm), so replay fails "
        "by construction.</p><ul>" + "".join(row(lab) for lab in runs) + "</ul>" + pinned)
