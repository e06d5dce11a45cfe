"""``heatfields info``: versions and which accelerations are active."""

from __future__ import annotations

import argparse
import platform


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print versions and active acceleration backends")
    p.set_defaults(func=_run)


def _version(dist: str) -> str:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def _run(args) -> int:
    from .._numba import numba_status
    from .._version import __version__
    from ..diffusion.factor import cholesky_backend
    from ..spatial import kdtree_backend

    print(f"heatfields {__version__}")
    print(f"python     {platform.python_version()} ({platform.machine()})")
    for mod in ("numpy", "scipy", "robust-laplacian", "potpourri3d", "trimesh", "numba", "cholespy",
                "pykdtree", "matplotlib", "plotly", "tqdm", "mujoco"):
        print(f"{mod:16s} {_version(mod)}")
    print("accelerations:")
    print(f"  numba            {numba_status()}")
    print(f"  sparse Cholesky  {cholesky_backend()}")
    print(f"  kd-tree          {kdtree_backend()}")
    return 0
