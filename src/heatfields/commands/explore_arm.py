"""``heatfields explore-arm``: whole-body ergodic exploration of your own target.

- ``explore-arm TARGET.npy --dx DX``: a 2D target (``(nx, ny)`` array) is explored by a planar
  arm, a 3D target (``(nx, ny, nz)``) by the Franka Panda with agents on links 5-7. The target is
  any non-negative array; cell ``[i, j(, k)]`` is centred at ``origin + (index + 0.5) * dx``.
- ``explore-arm --cloud SCAN.ply [--urdf ROBOT.urdf | --robot panda|ur5]``: a 3D target from a
  point cloud, voxelised on a grid of cell ``--dx`` (default: the cloud's largest extent / 30)
  around the cloud (``--pad`` metres of free space, default 0.1) moved so that its bounding-box
  centre sits at ``--place`` (robot base frame,
  default ``0.5 0 0.3`` m); a cloud with a red channel weights its points by it (the scans in
  ``../shared/data`` mark their target in red), otherwise all points weigh the same. The robot
  is read from the URDF (``--urdf``; capsule / cylinder / sphere / box collision shapes become
  the sensing shapes; mesh shapes are read and bounded by capsules) or a shipped model
  (``--robot``, default the Panda's URDF; ``panda_meshes`` has the franka_description meshes); the
  last three shaped links sense and drive (``--active`` to choose); ``--agent-surface mesh`` puts
  the agents on the link meshes. Besides Eq. 3.14 the summary reports how the target's own cells
  are covered (``target_coverage_final``): Eq. 3.14 normalises the coverage over the whole grid,
  so on a small marked region it hardly falls however well the region is visited.

A target out of the arm's reach (no target voxel within the ball the arm's shapes can reach)
exits with status 2 and a message before any control step; finding the initial configuration
is capped at ``--attempts`` batches of 256 random draws.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ._args import finite_float, float_range, input_file, nonneg_float, nonneg_int, pos_float, pos_int
from ._runtime import stem_of


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("explore-arm",
                       help="whole-body ergodic exploration of a target grid (.npy) with a planar arm or a Franka")
    p.add_argument("target", type=input_file, nargs="?", default=None,
                   help=".npy file with a non-negative 2D (planar arm) or 3D (Franka) target (or give --cloud)")
    p.add_argument("--cloud", type=input_file, default=None,
                   help="point cloud / mesh file (.ply, .obj, .xyz, .pcd, .npy) as the 3D target")
    p.add_argument("--urdf", type=input_file, default=None,
                   help="robot URDF file (serial chain; primitive or mesh collision shapes)")
    p.add_argument("--robot", choices=("panda", "ur5", "panda_meshes"), default=None,
                   help="a shipped URDF robot (default with --cloud: panda; panda_meshes: with link meshes)")
    p.add_argument("--agent-surface", choices=("capsules", "mesh"), default="capsules",
                   help="sample the virtual agents on the link capsules or on the link meshes (URDF mesh shapes)")
    p.add_argument("--place", type=finite_float, nargs=3, default=(0.5, 0.0, 0.3),
                   help="where the cloud's bounding-box centre goes in the robot base frame [m] (default 0.5 0 0.3)")
    p.add_argument("--pad", type=nonneg_float, default=0.1,
                   help="free space around the cloud inside the grid [m] (default 0.1: the sensing links stay "
                        "in the field)")
    p.add_argument("--attempts", type=pos_int, default=40,
                   help="batches of 256 random draws when searching the initial configuration (default 40)")
    p.add_argument("--dx", type=pos_float, default=None,
                   help="cell size [m] (required for a .npy target; default with --cloud: the extent / 30)")
    p.add_argument("--origin", type=finite_float, nargs="+", default=None,
                   help="lower corner of the grid [m] (default 0s)")
    p.add_argument("--steps", type=pos_int, default=1000, help="control steps (default 1000)")
    p.add_argument("--active", nargs="+", default=None, help="active links (default: last link planar, link5-7 Franka)")
    p.add_argument("--lengths", type=pos_float, nargs="+", default=None,
                   help="planar arm link lengths [m] (default: 3 links filling the grid)")
    p.add_argument("--base", type=finite_float, nargs=2, default=None,
                   help="planar arm base position [m] (default: grid centre)")
    p.add_argument("--q0", type=finite_float, nargs="+", default=None,
                   help="initial joint angles [rad] (default: random / Franka ready pose)")
    p.add_argument("--n-k", type=pos_int, default=None,
                   help="explicit diffusion steps per control step (default 1 planar, 3 Franka)")
    p.add_argument("--stationary", action="store_true", help="use the stationary screened-Poisson field (Eq. 2.28)")
    p.add_argument("--alpha", type=pos_float, default=None,
                   help="diffusion coefficient in cell^2 (default 16 planar, 4 Franka)")
    p.add_argument("--gain", type=pos_float, default=0.2, help="coverage gain inside exp(-p_s) (default 0.2)")
    p.add_argument("--speed", type=float_range(0.0, 1.0, open_min=True), default=None,
                   help="fraction of the joint velocity limits (default 0.5 with a .npy target, 1 with --cloud: the "
                        "smooth command saturates there)")
    p.add_argument("--dt", type=pos_float, default=None, help="control period [s] (default 0.05 planar, 0.02 Franka)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed for the initial configuration and agent sampling")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/explore-arm"),
                   help="parent folder of the run folder, named by the target (or --cloud) file stem")
    p.set_defaults(func=_run, run_folder=stem_of("target", "cloud", default="explore-arm"), writes_html=True)
    from ._inputs import add_input_arguments

    add_input_arguments(p)  # --voxel, --units (with --cloud)


def _run(args) -> int:
    import numpy as np

    from ..ergodic.hedac import HEDAC
    from ..ergodic.wholebody import WholeBodyExplorer
    from ..errors import FileFormatError, InputError
    from ..geometry.grid import Grid
    from ..robots.robot import franka_panda, planar_arm, sample_franka_configurations

    if args.cloud is not None or args.urdf is not None or args.robot is not None:
        return _run_model(args)
    if args.target is None:
        raise InputError("give a target: a .npy grid (with --dx) or --cloud FILE")
    if args.dx is None:
        raise InputError("a .npy target needs --dx (the cell size in metres)")
    if not args.target.is_file():
        raise FileFormatError(f"target file {args.target} not found; give a .npy array saved with numpy.save")
    try:
        target = np.load(args.target, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise FileFormatError(f"could not read {args.target} as a .npy array: {exc}") from None
    if target.ndim not in (2, 3):
        raise InputError(f"the target must be a 2D or 3D array, got shape {target.shape}")
    grid = Grid(target.shape, args.dx, origin=args.origin)
    rng = np.random.default_rng(args.seed)
    planar = target.ndim == 2
    alpha = (16.0 if planar else 4.0) if args.alpha is None else args.alpha
    n_k = (1 if planar else 3) if args.n_k is None else args.n_k
    h = HEDAC(grid, target, stationary=args.stationary, alpha=alpha * grid.dx**2, n_k=n_k, coverage_gain=args.gain)
    if planar:
        base = grid.origin + grid.extent / 2 if args.base is None else np.asarray(args.base)
        lengths = args.lengths
        if lengths is None:
            R = 0.95 * float(np.min(np.minimum(base - grid.origin, grid.upper - base)))
            lengths = [R * 5 / 12, R * 4 / 12, R * 3 / 12]
        robot = planar_arm(lengths, base=base)
        q0 = rng.uniform(-np.pi, np.pi, robot.chain.n_joints) if args.q0 is None else np.asarray(args.q0)
        active = args.active or [robot.chain.link_names[-1]]
        ex = WholeBodyExplorer(robot, h, q0, active_links=active, coverage_links=active, dt=args.dt or 0.05,
                               speed=0.5 if args.speed is None else args.speed, rng=rng)
    else:
        robot = franka_panda()
        _check_reachable(robot, grid, h.target)
        if args.q0 is not None:
            q0 = np.asarray(args.q0)
        else:
            q0 = sample_franka_configurations(robot, grid, 1, rng, max_batches=args.attempts)[0]
        active = args.active or ["link7", "link6", "link5"]
        ex = WholeBodyExplorer(robot, h, q0, active_links=active, coverage_links=["link5", "link6", "link7"],
                               agent_spacing=max(2 * grid.dx, 0.01), dt=args.dt or 0.02,
                               speed=1.0 if args.speed is None else args.speed,
                               reach="allow", rng=rng)
    return _explore_and_write(args, ex, h, grid, robot, planar, str(args.target))


def _check_reachable(robot, grid, target) -> None:
    """GeometryError unless some target cell lies within the robot's reach ball (fast, before any step)."""
    import numpy as np

    from ..errors import GeometryError

    c = grid.centers()[target > 0]
    base = robot.base_position()[: grid.dim]
    R = robot.reach()
    d = np.linalg.norm(c - base, axis=-1)
    if d.size == 0 or d.min() > R:
        raise GeometryError(
            f"the target is out of {robot.name}'s reach: its nearest cell is {d.min():.2f} m from the base at "
            f"{np.round(base, 3).tolist()}, the arm reaches at most {R:.2f} m; move the target closer "
            "(--place / --origin) or use a larger robot")


def _voxelise(points, weights, dx, pad: int = 2):
    """A grid around ``points`` (cell ``dx``) and the target: per-cell sums of ``weights``."""
    import numpy as np

    from ..geometry.grid import Grid

    lo = points.min(0) - pad * dx
    shape = tuple(int(v) for v in np.ceil((points.max(0) + pad * dx - lo) / dx).astype(int))
    grid = Grid(shape, dx, origin=lo)
    idx = np.clip(np.floor((points - lo) / dx).astype(int), 0, np.array(shape) - 1)
    target = np.zeros(shape)
    np.add.at(target, tuple(idx.T), weights)
    return grid, target


def _run_model(args) -> int:
    import numpy as np

    from ..ergodic.hedac import HEDAC
    from ..ergodic.wholebody import WholeBodyExplorer
    from ..errors import InputError
    from ..geometry.io import load_data
    from ..robots.robot import sample_configurations
    from ..robots.urdf import load_bundled, load_urdf

    if args.cloud is None:
        raise InputError("--urdf / --robot explore a point-cloud target: give --cloud FILE")
    if args.urdf is not None and args.robot is not None:
        raise InputError("give either --urdf FILE or --robot NAME, not both")
    robot = load_urdf(args.urdf) if args.urdf is not None else load_bundled(args.robot or "panda")
    from ._fieldio import _printed_warnings
    from ._inputs import raw_points

    data = load_data(args.cloud)
    with _printed_warnings():
        P, rows = raw_points(data, args, str(args.cloud))  # --units, --voxel; finite rows
    w = np.ones(len(P))
    if data.colors is not None:
        from ..geometry.io.targets import target_weights

        red = np.asarray(target_weights(data))[rows]
        if red.sum() > 0:
            w = red
    P = P - 0.5 * (P.min(0) + P.max(0)) + np.asarray(args.place, dtype=np.float64)
    dx = float(np.max(np.ptp(P, axis=0))) / 30 if args.dx is None else args.dx
    if not dx > 0:
        raise InputError(f"--dx must be positive, got {dx}")
    if args.pad < 0:
        raise InputError(f"--pad must be >= 0 [m], got {args.pad}")
    grid, target = _voxelise(P, w, dx, pad=int(np.ceil(args.pad / dx)) + 2)
    _check_reachable(robot, grid, target)
    rng = np.random.default_rng(args.seed)
    shaped = [n for n in robot.chain.link_names if n in robot.links]
    active = args.active or shaped[-3:]
    alpha = 4.0 if args.alpha is None else args.alpha
    n_k = 3 if args.n_k is None else args.n_k
    h = HEDAC(grid, target, stationary=args.stationary, alpha=alpha * grid.dx**2, n_k=n_k, coverage_gain=args.gain)
    if args.q0 is not None:
        q0 = np.asarray(args.q0, dtype=float)
    else:
        last = max(robot.chain.link_index(a) for a in active)  # its origin starts inside the grid
        q0 = sample_configurations(robot, grid, 1, rng, link=last, floor=0.0, max_batches=args.attempts)[0]
    ex = WholeBodyExplorer(robot, h, q0, active_links=active, coverage_links=active,
                           agent_spacing=max(2 * grid.dx, 0.01), dt=args.dt or 0.05,
                           speed=1.0 if args.speed is None else args.speed,
                           reach="allow", agent_surface=args.agent_surface, rng=rng)
    return _explore_and_write(args, ex, h, grid, robot, False, str(args.cloud))


def _explore_and_write(args, ex, h, grid, robot, planar, target_name) -> int:
    import numpy as np

    from .._io import save_figure, save_npz, write_json
    from .._progress import progress, stage

    q_list = [ex.q.copy()]
    steps, metric, on_target = [], [], []
    every = max(args.steps // 40, 1)
    t0 = time.perf_counter()
    with stage("whole-body exploration", steps=args.steps):
        for t in progress(range(1, args.steps + 1), desc="explore-arm steps"):
            ex.step()
            q_list.append(ex.q.copy())
            if t % every == 0 or t == args.steps:
                steps.append(t)
                metric.append(ex.ergodicity())
                on_target.append(ex.target_coverage())
    wall = time.perf_counter() - t0
    qs = np.asarray(q_list)
    out = args.out
    summary = {
        "target": target_name, "grid_shape": list(grid.shape), "dx": grid.dx, "origin": grid.origin.tolist(),
        "robot": robot.name, "active_links": ex.active_links, "steps": args.steps,
        "ergodicity_start": metric[0] if metric else None, "ergodicity_final": metric[-1] if metric else None,
        "control_rate_hz": args.steps / wall, "n_agents": int(sum(len(v) for v in ex.agents.values())),
        "command": ex.command_kind,
        # Eq. 3.14 normalises the coverage over the whole grid; on a sparse target these say how the
        # target itself is covered (WholeBodyExplorer.target_coverage)
        "target_coverage_final": on_target[-1] if on_target else None,
    }
    if ex.command is not None:
        from ..ergodic.arm_command import motion_statistics

        summary["motion"] = motion_statistics(qs, ex.dt, robot)
        summary["barrier_unmet_steps"] = ex.command.n_barrier_unmet
    write_json(out / "summary.json", summary)
    save_npz(out / "run.npz", q=qs, coverage=h.coverage.raw, target=h.target, steps=np.asarray(steps),
             ergodicity=np.asarray(metric))

    from ..viz.figures import pyplot

    plt = pyplot()

    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    F = robot.chain.fk(qs)
    if planar:
        ext = [grid.origin[0], grid.upper[0], grid.origin[1], grid.upper[1]]
        axs[0].imshow(h.target.T, origin="lower", extent=ext, cmap="Greys")
        im = axs[0].imshow(h.coverage.raw.T, origin="lower", extent=ext, alpha=0.5)
        for k in range(0, len(F), max(len(F) // 20, 1)):
            axs[0].plot(F[k, :, 0, 3], F[k, :, 1, 3], "r-", lw=0.8, alpha=0.5)
    else:
        im = axs[0].imshow(h.coverage.raw.max(axis=2).T, origin="lower",
                      extent=[grid.origin[0], grid.upper[0], grid.origin[1], grid.upper[1]])
        fl = F[:, -1, :3, 3]
        axs[0].plot(fl[:, 0], fl[:, 1], "r-", lw=0.6)
    axs[0].set_title("coverage (top view)")
    axs[0].set_xlabel("x [m]")
    axs[0].set_ylabel("y [m]")
    fig.colorbar(im, ax=axs[0], shrink=0.8, label="coverage")
    axs[1].plot(steps, metric)
    axs[1].set_xlabel("step")
    axs[1].set_ylabel("normalised ergodicity (Eq. 3.14)")
    save_figure(fig, out / "exploration.png")

    import plotly.graph_objects as go

    figh = go.Figure()
    c = h.coverage.raw / max(h.coverage.raw.max(), 1e-300)
    centers = grid.centers()
    if planar:
        centers = np.concatenate([centers, np.zeros(centers.shape[:-1] + (1,))], axis=-1)
    sel = c > 0.05
    pts = centers[sel]
    figh.add_trace(go.Scatter3d(x=pts[:, 0], y=pts[:, 1], z=pts[:, 2], mode="markers",
                                marker=dict(size=2, color=c[sel], colorscale="Viridis", opacity=0.4, showscale=True,
                                            colorbar=dict(title=dict(text="coverage (normalised)"), len=0.5)),
                                name="coverage"))
    tsel = h.target > 0.5 * h.target.max()
    tp = centers[tsel][:: max(int(tsel.sum()) // 5000, 1)]
    figh.add_trace(go.Scatter3d(x=tp[:, 0], y=tp[:, 1], z=tp[:, 2], mode="markers",
                                marker=dict(size=1.5, color="black", opacity=0.15), name="target"))
    for idx in np.linspace(0, len(F) - 1, 4).astype(int):
        xs, ys, zs = [], [], []
        for name, geom in robot.links.items():
            T = F[idx, robot.chain.link_index(name)]
            for cap in geom.capsules:
                a, b = T[:3, :3] @ cap.p0 + T[:3, 3], T[:3, :3] @ cap.p1 + T[:3, 3]
                xs += [a[0], b[0], None]
                ys += [a[1], b[1], None]
                zs += [a[2], b[2], None]
        figh.add_trace(go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", line=dict(width=8), name=f"robot at step {idx}"))
    figh.update_layout(title=f"explore-arm: {target_name}",
                       scene=dict(aspectmode="data", xaxis=dict(title=dict(text="x [m]")),
                                  yaxis=dict(title=dict(text="y [m]")), zaxis=dict(title=dict(text="z [m]"))))
    from ..viz.html import write_figure_page

    write_figure_page(out / "view.html", figh, title=f"heatfields explore-arm: {target_name}")
    print(f"explore-arm: {robot.name}, {args.steps} steps at {summary['control_rate_hz']:.0f} Hz, "
          f"ergodicity {summary['ergodicity_start']:.4g} -> {summary['ergodicity_final']:.4g} "
          f"(on the target's cells {on_target[0]['ergodicity_on_target']:.4g} -> "
          f"{on_target[-1]['ergodicity_on_target']:.4g}, target mass touched "
          f"{on_target[-1]['target_mass_touched']:.0%})")
    return 0
