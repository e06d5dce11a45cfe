"""``heatfields bench <suite> [--json FILE] [--quick]``."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark suite and print a table (optionally JSON)")
    p.add_argument("suite", help="suite name (e.g. core); 'list' shows all")
    p.add_argument("--json", type=Path, default=None, help="write the records as a JSON list to FILE")
    p.add_argument("--quick", action="store_true", help="smaller sizes and fewer repeats (CI-sized)")
    p.add_argument("--data", type=Path, default=None, help="folder with real scans (default ../shared/data if present)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from .._io import write_json
    from ..bench import default_data_dir, format_table, run_suite, suites

    if args.suite == "list":
        for name, desc in sorted(suites().items()):
            print(f"{name:12s} {desc}")
        return 0
    data_dir = args.data if args.data is not None else default_data_dir()
    records = run_suite(args.suite, quick=args.quick, data_dir=data_dir)
    print(format_table(records))
    if args.json is not None:
        write_json(args.json, [r.as_json() for r in records])
        print(f"wrote {args.json}")
    return 0
