"""``heatfields peel | slice | surface-cover --cloud FILE``: run a local action primitive
(Sec. 6.2.4) on a user's point cloud and write the field, the tool path and its statistics.

``surface-cover`` is the coverage primitive of Fig. 6.1B iii (tangential loops moving inward
from the open boundary); it is named so because ``heatfields cover`` is the tactile ergodic
coverage of Ch. 4. Lengths default to fractions of the object's size (bounding-box diagonal
``D``): step ``D / 150``, lift / hover / side-step ``D / 20``.
"""

from __future__ import annotations

import argparse

import numpy as np

from .._progress import stage
from ._args import Renamed, finite_float, pos_float, pos_int, probability
from ._fieldio import add_field_arguments, build_field, load_cloud, out_dir, write_field_outputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("peel", help="peeling primitive on a point-cloud file (several bidirectional peels)",
                       description=__doc__)
    add_field_arguments(p)
    _common(p)
    p.add_argument("--n-peels", type=pos_int, default=3, help="number of strokes (default 3)")
    p.add_argument("--one-way", action="store_true", help="return in the air instead of peeling back")
    p.add_argument("--lift", type=pos_float, default=None, help="lift height between strokes [m] (default D / 20)")
    p.add_argument("--side-step", type=pos_float, default=None,
                   help="side-step between strokes along local y [m] (default D / 20)")
    p.add_argument("--sweep", action="store_true",
                   help="put each stroke one side-step further to the same side (default: alternate sides "
                        "around the first stroke, which keeps them on a narrow partial scan)")
    p.set_defaults(func=_run, primitive="peel")

    p = sub.add_parser("slice", help="slicing primitive on a point-cloud file", description=__doc__)
    add_field_arguments(p)
    _common(p)
    p.add_argument("--n-slices", type=pos_int, default=4, help="number of cuts (default 4)")
    p.add_argument("--hover", type=pos_float, default=None,
                   help="height of the sliding phase above the surface [m] (default D / 20)")
    p.add_argument("--depth", type=pos_float, default=None, help="cut depth below the surface [m] (default D / 20)")
    p.set_defaults(func=_run, primitive="slice")

    p = sub.add_parser("surface-cover",
                       help="coverage primitive (inward loops from the boundary) on a point-cloud file",
                       description=__doc__)
    add_field_arguments(p, default_keypoints="boundary", default_beta=10.0)
    _common(p)
    p.add_argument("--spacing", type=pos_float, default=None, help="distance between loops [m] (default D / 20)")
    p.add_argument("--max-loops", type=pos_int, default=20, help="stop after this many loops")
    p.set_defaults(func=_run, primitive="cover")


def _common(p):
    p.add_argument("--step", type=pos_float, default=None, help="controller step delta [m] (Eq. 6.7; default D / 150)")
    p.add_argument("--distance", type=finite_float, default=0.0, help="commanded surface distance in contact [m]")
    p.add_argument("--start-progress", type=probability, default=None,
                   help="progress where the primitive starts, 0..1 (default 0.1 peel, 0.2 slice, 0.08 surface-cover)")
    p.add_argument("--start", action=Renamed, new="--start-progress",
                   why="it is a 0..1 progress value here, while --start of 'cover' is a point index")
    p.add_argument("--end", type=probability, default=None,
                   help="progress where it ends, 0..1 (default 0.9 peel, 0.8 slice, 0.85 surface-cover)")
    p.add_argument("--max-steps", type=pos_int, default=6000, help="safety limit on control steps")
    p.add_argument("--walks", type=pos_int, default=256, help="walks per WoS query")


def _run(args) -> int:
    from ..errors import InputError, TaskFailedError
    from ..tasks import Cover, LocalPrimitive, Peel, Slice, rollout, start_position, trajectory_stats
    from ._inputs import check_length

    with stage("loading", file=args.cloud):
        cloud = load_cloud(args)
    D = cloud.bbox_diagonal
    check_length(getattr(args, "spacing", None), "--spacing", minimum=cloud.h, maximum=D,
                 what=f"loops closer than the point spacing h = {cloud.h:.3g} m cannot be told apart; at most the "
                      f"object's size {D:.3g} m")
    with stage("orientation field", n=cloud.n_points):
        field = build_field(args, cloud)
    step = args.step if args.step is not None else D / 150.0
    start = args.start_progress
    if start is not None and args.end is not None and not start < args.end:
        raise InputError(f"--start-progress ({start:g}) must be below --end ({args.end:g})")
    rng = np.random.default_rng(args.seed)
    pol: LocalPrimitive
    if args.primitive == "peel":
        s0, s1 = start if start is not None else 0.1, args.end if args.end is not None else 0.9
        lift = args.lift if args.lift is not None else D / 20.0
        pol = Peel(args.n_peels, bidirectional=not args.one_way, start=s0, end=s1, distance=args.distance,
                   lift_height=max(lift, args.distance + step),
                   side_step=args.side_step if args.side_step is not None else D / 20.0,
                   centred=not args.sweep)
        x0 = start_position(field, s0, lift)
    elif args.primitive == "slice":
        s0, s1 = start if start is not None else 0.2, args.end if args.end is not None else 0.8
        hover = args.hover if args.hover is not None else D / 20.0
        pol = Slice(args.n_slices, start=s0, end=s1, hover=hover,
                    depth=args.depth if args.depth is not None else D / 20.0)
        x0 = start_position(field, max(s0 - 0.05, 0.0), hover)
    else:
        s0, s1 = start if start is not None else 0.08, args.end if args.end is not None else 0.85
        pol = Cover(spacing=args.spacing if args.spacing is not None else D / 20.0, start=s0, end=s1, distance=args.distance,
                    max_loops=args.max_loops)
        x0 = start_position(field, s0, D / 20.0)
    with stage(f"{pol.name} rollout", max_steps=args.max_steps):
        tr = rollout(field, pol, x0, step=step, max_steps=args.max_steps, n_walks=args.walks, rng=rng)
    stats = trajectory_stats(tr, policy=pol)
    out = out_dir(args, args.primitive if args.primitive != "cover" else "surface-cover")
    write_field_outputs(out, field, f"{cloud.name or 'cloud'}: {pol.name}", trajectories=[(pol.name, tr)],
                        extra={"primitive": pol.name, "step_m": step, "trajectory": stats}, rng=rng)
    print(f"{cloud.name}: {pol.name} with {stats['n_steps']} steps (done={stats['done']}, "
          f"{stats['n_phase_changes']} phase changes, path {stats['path_length_m']:.3f} m, {stats['rate_hz']:.0f} Hz)")
    if not stats["done"]:  # the outputs stay: the run folder records why it stopped
        raise TaskFailedError(f"{pol.name} did not finish: FAILED ({tr.status}): {tr.message}")
    return 0
