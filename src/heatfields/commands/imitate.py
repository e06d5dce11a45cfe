"""``heatfields imitate maze [--shift DY1 DY2] [--method ours|replay|smc] [--steps N] [--out DIR]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._args import finite_float, int_range, nonneg_int, pos_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("imitate", help="run adaptive ergodic imitation (thesis Ch. 5) in the 2-D maze")
    p.add_argument("task", choices=["maze"], help="environment")
    p.add_argument("--shift", type=finite_float, nargs=2, default=[0.0, 0.0], metavar=("DY1", "DY2"),
                   help="test-time offsets of the two gap centres [m] (default: nominal layout)")
    p.add_argument("--method", choices=["ours", "replay", "smc"], default="ours", help="controller")
    p.add_argument("--steps", type=pos_int, default=1000, help="step budget (default 1000)")
    p.add_argument("--demos", type=int_range(1, MAX_DEMOS), default=5,
                   help=f"number of demonstrations, 1..{MAX_DEMOS} (default 5)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="random seed")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/imitate"),
                   help="parent folder of the run folder, named by the task")
    p.set_defaults(func=_run, run_folder=lambda a: a.task)


# the demonstrations are drawn and stored whole; beyond this the policy's setup takes minutes
MAX_DEMOS = 200


def _run(args) -> int:
    import numpy as np

    from .._io import save_figure, write_json
    from .._validation import check_int
    from ..imitation import (
        AdaptiveErgodicImitation,
        Maze,
        MazeLayout,
        ReplayPolicy,
        SMCPolicy,
        maze_demonstrations,
        maze_policy,
        run_maze_episode,
    )
    from ..imitation.maze import MAZE_DT as DT
    from ..imitation.maze import MAZE_V_MAX as V_MAX

    steps = check_int(args.steps, "--steps", minimum=1)
    pol: AdaptiveErgodicImitation | ReplayPolicy | SMCPolicy
    from ..errors import TaskFailedError
    from ._inputs import check_maze_shift

    nominal = MazeLayout()
    layout = nominal.shifted(check_maze_shift(nominal, args.shift))  # refused, never clipped, outside the wall
    ds = maze_demonstrations(nominal, check_int(args.demos, "--demos", minimum=1), rng=args.seed)
    if args.method == "ours":
        pol = maze_policy(ds)
    elif args.method == "replay":
        pol = ReplayPolicy(ds, dt=DT, v_max=V_MAX)
    else:
        pol = SMCPolicy(ds.all_poses()[:, :2, 3], v_max=V_MAX, dt=DT)
    res = run_maze_episode(pol, Maze(layout), max_steps=steps, dt=DT, rng=args.seed)
    out = Path(args.out)
    summary = {"task": "maze", "method": args.method, "gap_centers": layout.gap_centers,
               "displacement": layout.displacement(nominal), "success": res.success, "steps": res.steps,
               "max_theta": float(res.theta.max()) if len(res.theta) else None}
    write_json(out / "summary.json", summary)

    from ..viz.figures import pyplot

    plt = pyplot()

    fig, ax = plt.subplots(figsize=(5, 5))
    for x0, x1, y0, y1 in layout.rectangles():
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="k"))
    for D in ds.demos:
        ax.plot(D[:, 0, 3], D[:, 1, 3], "b-", alpha=0.3)
    ax.plot(res.path[:, 0], res.path[:, 1], "r-")
    ax.plot(*layout.goal, "g*", ms=12)
    ax.set_xlim(0, layout.width), ax.set_ylim(0, layout.height), ax.set_aspect("equal")
    ax.set_title(f"{args.method}: {'success' if res.success else 'failure'} in {res.steps} steps")
    save_figure(fig, out / "maze.png")
    print(f"{args.method}: {'success' if res.success else 'failure'} after {res.steps} steps "
          f"(gap displacement {summary['displacement']:.2f})")
    if len(res.theta):
        print(f"  max theta {np.max(res.theta):.2f}")
    if not res.success:  # the outputs stay: the run folder records the failure
        raise TaskFailedError(f"{args.method} did not reach the goal within {res.steps} steps")
    return 0
