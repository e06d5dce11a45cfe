"""Progress reporting on stderr: timestamped stage lines and progress bars.

Two tools, both silent in library use and switched on by the command line (``heatfields
<command>`` without ``--quiet``), or by ``HEATFIELDS_PROGRESS=1`` for a script:

``stage(name, **info)``, a context manager for one step that can take seconds::

    from heatfields._progress import stage

    with stage("laplacian", n=cloud.n_points):
        L = build()

prints ``[   3.2s] laplacian (n=3000) ...`` on stderr when the step starts and, when it took
at least ``SLOW_S`` seconds (1 s), ``[   9.8s] laplacian done in 6.6 s`` when it ends; the
clock is the time since the command started (``reset_clock()``). Stages nest (inner lines
are indented). Lines are printed whether or not stderr is a terminal, so a log of a long
batch run still shows where the time went. ``note(msg)`` prints one timestamped line.

``progress(iterable, desc, total)`` wraps a loop: a tqdm bar when stderr is a terminal, else
(when reporting is on) a timestamped ``desc i/total`` line at most every ``LINE_EVERY_S``
seconds (5 s), so a piped run is never silent for minutes; unchanged when reporting is off.

``stage_log()`` lists the stages finished since ``reset_clock()`` with their durations (the
CLI records them in ``run.json``).

Switches: ``set_enabled(True | False | None)`` (the CLI calls it; ``None`` restores the
default), ``is_enabled()`` reads it. ``CI`` or ``HEATFIELDS_NO_PROGRESS`` turn bars (not lines)
off; ``HEATFIELDS_QUIET=1`` turns everything off.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

T = TypeVar("T")

__all__ = ["progress", "progress_enabled", "stage", "stage_log", "note", "set_enabled", "is_enabled", "reset_clock",
           "elapsed",
           "SLOW_S", "LINE_EVERY_S"]

SLOW_S = 1.0  # a stage at least this long also prints its 'done in' line
LINE_EVERY_S = 5.0  # the non-terminal progress line interval

_state: dict[str, Any] = {"enabled": None, "t0": time.perf_counter(), "depth": 0, "log": []}


def set_enabled(flag: bool | None) -> None:
    """Turn stage lines and progress reporting on (``True``), off (``False``), or back to the
    default (``None``: on only when ``HEATFIELDS_PROGRESS=1``)."""
    _state["enabled"] = flag


def is_enabled() -> bool:
    """Whether stage lines and progress lines are printed now."""
    if os.environ.get("HEATFIELDS_QUIET"):
        return False
    if _state["enabled"] is None:
        return bool(os.environ.get("HEATFIELDS_PROGRESS"))
    return bool(_state["enabled"])


def reset_clock() -> None:
    """Start the clock of the ``[  t s]`` stamps now and clear the stage log (the CLI calls it
    when a command starts)."""
    _state["t0"] = time.perf_counter()
    _state["log"] = []


def stage_log() -> list[dict[str, Any]]:
    """The stages finished since ``reset_clock()``, in order: ``{"stage", "seconds", "depth",
    **info}`` (recorded whether or not lines are printed; the CLI puts them in run.json)."""
    return list(_state["log"])


def elapsed() -> float:
    """Seconds since ``reset_clock()``."""
    return time.perf_counter() - _state["t0"]


def _line(msg: str) -> None:
    print(f"[{elapsed():7.1f}s] {'  ' * _state['depth']}{msg}", file=sys.stderr, flush=True)


def note(msg: str) -> None:
    """Print one timestamped line ``[  t s] msg`` on stderr when reporting is on."""
    if is_enabled():
        _line(msg)


def _fmt_info(info: dict[str, Any]) -> str:
    if not info:
        return ""
    return " (" + ", ".join(f"{k}={v}" for k, v in info.items()) + ")"


@contextmanager
def stage(name: str, **info: Any) -> Iterator[None]:
    """Time one step: a start line, and a 'done in' line when it took >= ``SLOW_S`` seconds
    (both on stderr, only when reporting is on). ``info`` is shown as ``key=value`` pairs."""
    on = is_enabled()
    if on:
        _line(f"{name}{_fmt_info(info)} ...")
    t = time.perf_counter()
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
    dt = time.perf_counter() - t
    if len(_state["log"]) < 10_000:
        _state["log"].append({"stage": name, "seconds": round(dt, 6), "depth": _state["depth"],
                              **{k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v))
                                 for k, v in info.items()}})
    if on and dt >= SLOW_S:
        _line(f"{name} done in {dt:.1f} s")


def progress_enabled() -> bool:
    """True when a tqdm bar would show: stderr is a terminal and neither ``CI``,
    ``HEATFIELDS_NO_PROGRESS`` nor ``HEATFIELDS_QUIET`` is set (and the CLI's ``--quiet`` is off)."""
    if os.environ.get("CI") or os.environ.get("HEATFIELDS_NO_PROGRESS") or os.environ.get("HEATFIELDS_QUIET"):
        return False
    if _state["enabled"] is False:
        return False
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def _lines(iterable: Iterable[T], desc: str, total: int | None) -> Iterator[T]:
    last = time.perf_counter()
    for i, x in enumerate(iterable, 1):
        yield x
        now = time.perf_counter()
        if now - last >= LINE_EVERY_S:
            last = now
            _line(f"{desc or 'progress'} {i}/{total}" if total else f"{desc or 'progress'} {i}")


def progress(iterable: Iterable[T], desc: str = "", total: int | None = None, enabled: bool | None = None) -> Iterable[T]:
    """Wrap ``iterable``: a tqdm bar on a terminal, periodic timestamped lines when reporting is
    on but stderr is not a terminal, else the iterable unchanged. ``enabled=False`` forces it off,
    ``enabled=True`` forces the bar."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    bar = progress_enabled() if enabled is None else enabled
    if bar:
        from tqdm.auto import tqdm

        return tqdm(iterable, desc=desc, total=total, leave=False, file=sys.stderr)
    if enabled is None and is_enabled():
        return _lines(iterable, desc, total)
    return iterable
