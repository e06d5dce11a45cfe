"""``heatfields reproduce NAME [--quick] [--out DIR] [--seed S] [--sim kinematic|mujoco]``."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="reproduce a thesis experiment (table/figure); 'list' shows all")
    p.add_argument("name", help="experiment name, e.g. fig3.3, table4.1; 'list' shows all")
    p.add_argument("--quick", action="store_true", help="CI-sized run instead of the thesis scale")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/reproduce"), help="output folder")
    p.add_argument("--seed", type=int, default=0, help="root random seed")
    p.add_argument("--sim", choices=["kinematic", "mujoco"], default=None,
                   help="contact model of the insertion experiment fig5.10 (default kinematic; mujoco needs "
                        "pip install 'heatfields[sim]')")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from .._progress import progress_enabled
    from ..experiments import registry, run_experiment

    if args.name == "list":
        for name, fn in sorted(registry().items()):
            doc = (fn.__doc__ or "").strip().splitlines()
            print(f"{name:12s} {doc[0] if doc else ''}")
        return 0
    summary = run_experiment(args.name, args.out, quick=args.quick, seed=args.seed, progress=progress_enabled(),
                             options={"sim": args.sim})
    print(f"{args.name}: wrote {Path(args.out) / args.name} ({len(summary['files'])} files)")
    for k, v in summary.items():
        if k not in ("files", "experiment") and isinstance(v, (int, float, str, bool)):
            print(f"  {k}: {v}")
    return 0
