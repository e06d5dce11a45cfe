"""``heatfields field --cloud FILE [--keypoints i,j|auto|boundary] [--beta B] [--out DIR]``:
the diffused orientation field (Ch. 6) of a user's point cloud."""

from __future__ import annotations

import argparse

from .._progress import stage
from ._fieldio import add_field_arguments, build_field, load_cloud, out_dir, write_field_outputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("field", help="orientation field of a point-cloud file -> field.npz, PNG, HTML, summary.json",
                       description=__doc__)
    add_field_arguments(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    import numpy as np

    with stage("loading", file=args.cloud):
        cloud = load_cloud(args)
    with stage("orientation field", n=cloud.n_points):
        field = build_field(args, cloud)
    out = out_dir(args, "field")
    with stage("writing outputs"):
        s = write_field_outputs(out, field, f"{cloud.name or 'cloud'}: orientation field",
                                rng=np.random.default_rng(args.seed))
    f = s["field"]
    print(f"{cloud.name}: {f['n_points']} points, keypoints {f['keypoints']['kind']} "
          f"(start {f['keypoints']['start'][:3]}, goal {f['keypoints']['goal'][:3]}), beta {f['beta']:g}, "
          f"{f['singular_points']} singular points, preprocessing {f['preprocessing_total_s'] * 1e3:.0f} ms")
    return 0
