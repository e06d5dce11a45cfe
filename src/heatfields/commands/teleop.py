"""``heatfields teleop --cloud FILE --input FILE [--keypoints ...] [--start-position x,y,z] [--dt S]``:
replay a recorded 6-DoF input (CSV ``t,vx,vy,vz[,wx,wy,wz]`` or JSON of timestamped twists,
local-frame axes: x slides along the surface keeping the distance, z approaches, y slides
sideways) through the local frames of the cloud's orientation field (Fig. 6.4B); writes the
tool path and a summary. Needs no input device."""

from __future__ import annotations

import argparse

from ._args import Renamed, input_file, pos_float
from ._fieldio import add_field_arguments, build_field, load_cloud, out_dir, parse_vector


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teleop", description=__doc__,
                       help="replay a recorded twist file through the local frames -> teleop.npz, summary.json")
    add_field_arguments(p)
    p.add_argument("--input", type=input_file, required=True, help="recorded twists (.csv or .json)")
    p.add_argument("--start-position", default=None,
                   help="tool start 'x,y,z' [m] (default 3 cm above progress 0.3)")
    p.add_argument("--start", action=Renamed, new="--start-position",
                   why="a position 'x,y,z' here; --start-point of 'cover' is a point index, --start-progress of "
                       "'peel' a 0..1 progress")
    p.add_argument("--dt", type=pos_float, default=0.02, help="control period [s] (default 0.02)")
    p.set_defaults(func=_run, writes_html=False)


def _run(args) -> int:
    import numpy as np

    from .._io import save_npz, write_json
    from ..tasks.controller import start_position
    from ..tasks.teleop import load_twists, resample_twists, teleoperate

    t, V = load_twists(args.input)
    cloud = load_cloud(args)
    field = build_field(args, cloud)
    x0 = parse_vector(args.start_position, "--start-position")
    if x0 is None:
        x0 = start_position(field, 0.3, 0.03)
    U = resample_twists(t, V, args.dt)
    tr = teleoperate(field, x0, U, dt=args.dt, rng=np.random.default_rng(args.seed))
    out = out_dir(args, "teleop")
    save_npz(out / "teleop.npz", positions=tr.positions, frames=tr.frames, inputs=tr.inputs,
             world_twists=tr.world_twists, distance=tr.distance, commanded_distance=tr.commanded_distance,
             progress=tr.progress)
    s = tr.summary()
    write_json(out / "summary.json", {"input": str(args.input), "start": x0.tolist(), **s})
    msg = ", ".join(f"{k} {1e3 * v:.2f} mm" for k, v in s.items() if k.endswith("_max_abs_m"))
    print(f"{cloud.name}: {tr.n_steps} steps of {args.dt:g} s, path {s['path_length_m']:.3f} m; "
          f"distance error {msg or 'n/a'}")
    return 0
