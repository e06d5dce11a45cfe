"""Progress bars that show on a terminal and stay quiet when piped or under CI."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from typing import TypeVar

T = TypeVar("T")

__all__ = ["progress", "progress_enabled", "stage"]


def progress_enabled() -> bool:
    """True when stderr is a terminal and neither ``CI`` nor ``HEATFIELDS_NO_PROGRESS`` is set."""
    if os.environ.get("CI") or os.environ.get("HEATFIELDS_NO_PROGRESS"):
        return False
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def progress(iterable: Iterable[T], desc: str = "", total: int | None = None, enabled: bool | None = None) -> Iterable[T]:
    """Wrap ``iterable`` in a tqdm bar when progress is enabled, else return it unchanged."""
    if enabled is None:
        enabled = progress_enabled()
    if not enabled:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, desc=desc, total=total, leave=False, file=sys.stderr)


class stage:
    """Timestamped start / end lines on stderr for one step of a command (loading, normals,
    Laplacian, eigenpairs, ...): ``with stage("laplacian", n=N): ...`` prints
    ``[hh:mm:ss] laplacian (n=N) ...`` and ``[hh:mm:ss] laplacian done in 1.2 s``.

    Minimal on purpose (the command line's progress helper may replace it): silent when
    ``HEATFIELDS_QUIET`` or ``HEATFIELDS_NO_PROGRESS`` is set. Lines go to stderr, so piped
    stdout stays clean.
    """

    def __init__(self, name: str, **info):
        self.name = name
        self.info = info

    @staticmethod
    def enabled() -> bool:
        return not (os.environ.get("HEATFIELDS_QUIET") or os.environ.get("HEATFIELDS_NO_PROGRESS"))

    def __enter__(self) -> stage:
        import time

        self.t0 = time.perf_counter()
        if self.enabled():
            extra = ", ".join(f"{k}={v}" for k, v in self.info.items())
            print(f"[{time.strftime('%H:%M:%S')}] {self.name}{f' ({extra})' if extra else ''} ...", file=sys.stderr,
                  flush=True)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        import time

        self.elapsed = time.perf_counter() - self.t0
        if self.enabled() and exc_type is None:
            print(f"[{time.strftime('%H:%M:%S')}] {self.name} done in {self.elapsed:.1f} s", file=sys.stderr, flush=True)
