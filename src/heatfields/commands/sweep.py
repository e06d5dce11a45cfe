"""``heatfields sweep FILE [--workers N] [--scheduler ADDR] [--out DIR] [--retries K] [--quick]``.

Runs a sweep description (TOML, see ``docs/sweep.md``) or, with ``FILE`` naming a built-in
experiment such as ``fig3.3``, its built-in sweep. Exit codes: 0 every unit done, 1 some units
still fail after the retries (recorded under ``OUT/EXPERIMENT/records``), 2 bad usage.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._args import nonneg_int, pos_int
from ._runtime import safe_name


def add_execution_args(p: argparse.ArgumentParser, workers_default: int | None) -> None:
    """The execution flags shared by ``sweep`` and ``reproduce``."""
    p.add_argument("--workers", type=pos_int, default=workers_default, metavar="N",
                   help="parallel workers: a Dask LocalCluster (the 'sweep' extra) or a process pool; 1 = serial")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of a running Dask scheduler (e.g. tcp://host:8786) instead of a local cluster")
    p.add_argument("--retries", type=nonneg_int, default=None, metavar="K",
                   help="extra attempts for a unit that raises")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress or information lines on stderr")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run an experiment sweep (grid x seeds) in parallel, resumable, with CIs")
    p.add_argument("file", help="sweep description (.toml), or a built-in experiment name such as fig3.3")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/sweep"),
                   help="parent folder of the sweep folder EXPERIMENT (which a rerun resumes)")
    p.add_argument("--quick", action="store_true", help="the CI-sized variant of the sweep")
    add_execution_args(p, 1)
    # a sweep resumes its folder (one record per unit), so it is written in place, not atomically
    p.set_defaults(func=_run, run_folder=lambda a: safe_name(_spec(a).experiment), run_folder_mode="resume",
                   run_folder_parent=True)


def _spec(args):
    from ..sweep import builtin_spec, load_spec

    f = Path(args.file)
    return load_spec(f, quick=args.quick) if f.suffix == ".toml" or f.exists() else builtin_spec(args.file, quick=args.quick)


def run_and_report(spec, out_dir: Path, args) -> int:
    """Run ``spec`` with the execution flags of ``args``, print a summary, return the exit code."""
    from dataclasses import replace

    from ..errors import InputError
    from ..sweep import run_sweep

    if args.retries is not None:
        if args.retries < 0:
            raise InputError(f"--retries must be >= 0, got {args.retries}")
        spec = replace(spec, retries=args.retries)
    workers = args.workers if args.workers is not None else 1
    res = run_sweep(spec, out_dir, workers=workers, scheduler=args.scheduler, progress=False if args.quiet else None)
    print(f"{spec.experiment}: {res.ok}/{res.total} ok, {res.failed} failed ({res.skipped} already done, {res.ran} ran) "
          f"on {res.executor} x{res.workers} in {res.wall_s:.1f} s -> {out_dir}")
    for rec in [r for r in res.records if r["status"] == "failed"][:5]:
        print(f"  failed {rec['params']} seed {rec['seed']} after {rec['attempts']} attempts: {rec['error']}")
    if res.failed > 5:
        print(f"  ... {res.failed - 5} more in {out_dir / 'sweep.json'}")
    return 0 if res.failed == 0 else 1


def _run(args) -> int:
    spec = _spec(args)
    return run_and_report(spec, args.out / safe_name(spec.experiment), args)
