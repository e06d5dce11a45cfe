"""The ``heatfields`` command line.

Thin by design: each sub-command lives in its own module under ``heatfields.commands``
and defines ``register(subparsers)``, which adds a parser whose ``func`` attribute is
called with the parsed arguments and returns an exit code. Modules are discovered
automatically, so adding a command never edits this file. ``register`` must stay cheap:
a command module imports numerics only inside its run function, so that ``heatfields --help``
starts fast.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from ._version import __version__
from .errors import HeatfieldsError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    from . import commands

    parser = argparse.ArgumentParser(
        prog="heatfields",
        description="Smooth geometric fields from heat diffusion on point clouds, robot links and SE(3).",
    )
    parser.add_argument("--version", action="version", version=f"heatfields {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        register = getattr(mod, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except HeatfieldsError as exc:
        print(f"heatfields {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
