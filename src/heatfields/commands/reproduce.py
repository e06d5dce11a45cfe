"""``heatfields reproduce NAME [--quick] [--out DIR] [--seed S] [--sim kinematic|mujoco] [--option KEY=VALUE ...] [--workers N [--scheduler ADDR]]``.

With ``--workers`` (or ``--scheduler``) an experiment that defines a sweep runs through
:mod:`heatfields.sweep`: one record per unit under ``OUT/NAME/records``, resumable, with
``aggregate.csv`` / ``aggregate.md`` (mean, std, 95% CI, the thesis's numbers) and its figure.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._args import nonneg_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="reproduce a thesis experiment (table/figure); 'list' shows all")
    p.add_argument("name", help="experiment name, e.g. fig3.3, table4.1; 'list' shows all")
    p.add_argument("--quick", action="store_true", help="CI-sized run instead of the thesis scale")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/reproduce"),
                   help="parent folder of the run folder NAME (which a rerun resumes: finished parts are kept)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="root random seed")
    from .sweep import add_execution_args

    add_execution_args(p, None)
    p.add_argument("--sim", choices=["kinematic", "mujoco"], default=None,
                   help="contact model of the insertion experiment fig5.10 (default kinematic; mujoco needs "
                        "pip install 'heatfields[sim]')")
    p.add_argument("--option", dest="options", action="append", type=_option, default=None, metavar="KEY=VALUE",
                   help="experiment-specific setting, repeatable; VALUE is read as JSON when it parses (numbers, "
                        "lists such as [0,0.2,0.4], true/false), else as text; e.g. table4.1 takes runs=30, "
                        "policy=residual_keep, alphas=[0,0.2]; an option the experiment does not read is an error")
    # a reproduction resumes its folder (ctx.cached results), so it is written in place, not atomically
    p.set_defaults(func=_run, run_folder=_run_name, run_folder_mode="resume", run_folder_parent=True)


def _option(text: str) -> tuple[str, object]:
    import json
    import math

    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with KEY a name, got {text!r}")
    try:
        parsed = json.loads(value)
    except ValueError:
        parsed = value
    if isinstance(parsed, float) and not math.isfinite(parsed):
        raise argparse.ArgumentTypeError(f"{key}: expected a finite value, got {value!r}")
    return key, parsed


def _run_name(args) -> str | None:
    if args.name == "list":
        return None
    from ..errors import InputError
    from ..experiments import registry

    reg = registry()
    if args.name not in reg:  # before any folder is made
        raise InputError(f"unknown experiment {args.name!r}; choose one of {sorted(reg)} ('list' describes them)")
    return args.name


def _run(args) -> int:
    from .._progress import progress_enabled
    from ..experiments import registry, run_experiment

    if args.name == "list":
        from ..experiments import sweep_registry

        sweeps = sweep_registry()
        for name, fn in sorted(registry().items()):
            doc = (fn.__doc__ or "").strip().splitlines()
            mark = "[sweep] " if name in sweeps else ""
            print(f"{name:12s} {mark}{doc[0] if doc else ''}")
        print("[sweep]: also runs with --workers N / --scheduler ADDR as a resumable sweep with 95% CIs")
        return 0
    if args.workers is not None or args.scheduler or args.retries is not None:  # any sweep flag
        from ..errors import InputError
        from ..sweep import builtin_spec
        from .sweep import run_and_report

        if args.seed != 0:
            raise InputError("--seed does not apply to a sweep (its seeds are the sweep's units); leave it out")
        if args.sim is not None:
            raise InputError("--sim applies to reproduce fig5.10 without --workers/--scheduler/--retries")
        if args.options:
            raise InputError("--option applies to a single reproduction, not to a sweep (--workers/--scheduler/"
                             "--retries); leave it out")
        spec = builtin_spec(args.name, quick=args.quick)
        return run_and_report(spec, Path(args.out) / args.name, args)
    summary = run_experiment(args.name, args.out, quick=args.quick, seed=args.seed,
                             progress=progress_enabled() and not args.quiet,
                             options={"sim": args.sim, **dict(args.options or [])})
    print(f"{args.name}: wrote {Path(args.out) / args.name} ({len(summary['files'])} files)")
    for k, v in summary.items():
        if k not in ("files", "experiment") and isinstance(v, (int, float, str, bool)):
            print(f"  {k}: {v}")
    return 0
