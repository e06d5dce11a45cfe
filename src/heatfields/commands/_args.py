"""Argument types shared by every command: validation by type and range at the boundary.

Each factory returns a callable for ``argparse``'s ``type=``; a bad value raises
``argparse.ArgumentTypeError`` whose text the CLI prints as one line naming the flag, e.g.
``heatfields cover: error: --seed: expected an integer >= 0, got -1`` (exit 2).

* ``nonneg_int`` (seeds, counts that may be 0), ``pos_int`` (steps, sizes), ``int_range(lo, hi)``;
  integers outside int64 (``99999999999999999999999``) are refused, never an OverflowError later;
* ``pos_float`` (finite and > 0), ``nonneg_float`` (finite and >= 0), ``finite_float``,
  ``probability`` (a number in [0, 1]);
* ``triplet`` (``'x,y,z'``: three finite numbers, returned as a tuple of floats).

Nothing here imports numerics, so ``register()`` stays cheap.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["Renamed", "input_file", "INT64_MAX", "int_range", "nonneg_int", "pos_int", "float_range", "pos_float", "nonneg_float",
           "finite_float", "probability", "triplet", "parse_int", "parse_float"]

INT64_MAX = 2**63 - 1


def parse_int(text: str, what: str = "an integer") -> int:
    """``text`` as a Python int (also '1e3' when integral); ArgumentTypeError naming ``what``."""
    s = str(text).strip()
    try:
        return int(s)
    except ValueError:
        pass
    try:
        f = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(f) or f != int(f):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return int(f)


def parse_float(text: str, what: str = "a finite number") -> float:
    """``text`` as a finite float; ArgumentTypeError naming ``what`` (nan, inf, 1e400 refused)."""
    try:
        v = float(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def _bounds_text(lo, hi, kind: str) -> str:
    if lo is not None and hi is not None:
        return f"{kind} in [{lo}, {hi}]"
    if lo is not None:
        return f"{kind} >= {lo}"
    if hi is not None:
        return f"{kind} <= {hi}"
    return kind


def int_range(minimum: int | None = None, maximum: int | None = INT64_MAX) -> Callable[[str], int]:
    """An integer type within ``[minimum, maximum]`` (``maximum`` defaults to the int64 range)."""
    what = "an integer " + _bounds_text(minimum, maximum if maximum != INT64_MAX else None, "").strip()
    what = what.strip()

    def conv(text: str) -> int:
        v = parse_int(text, what)
        if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
            if maximum == INT64_MAX and v > maximum:
                raise argparse.ArgumentTypeError(f"expected {what} (at most {INT64_MAX}), got {text}")
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return v

    conv.__name__ = "integer"
    return conv


def float_range(minimum: float | None = None, maximum: float | None = None, *, open_min: bool = False) -> Callable[[str], float]:
    """A finite float within ``[minimum, maximum]`` (``(minimum, ...`` with ``open_min``)."""
    if open_min and minimum is not None:
        what = f"a finite number > {minimum:g}" + (f" and <= {maximum:g}" if maximum is not None else "")
    else:
        what = "a finite number " + _bounds_text(minimum, maximum, "").strip()
        what = what.strip()

    def conv(text: str) -> float:
        v = parse_float(text, what)
        if minimum is not None and (v <= minimum if open_min else v < minimum):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return v

    conv.__name__ = "number"
    return conv


nonneg_int = int_range(0)
nonneg_int.__doc__ = "An integer >= 0 (seeds, counts that may be zero)."
pos_int = int_range(1)
pos_int.__doc__ = "An integer >= 1 (steps, sizes)."
pos_float = float_range(0.0, open_min=True)
pos_float.__doc__ = "A finite number > 0 (lengths, times)."
nonneg_float = float_range(0.0)
nonneg_float.__doc__ = "A finite number >= 0."
finite_float = float_range()
finite_float.__doc__ = "Any finite number (coordinates, offsets)."
probability = float_range(0.0, 1.0)
probability.__doc__ = "A number in [0, 1] (fractions, progress values)."


def triplet(text: str) -> tuple[float, float, float]:
    """``'x,y,z'``: three finite comma-separated numbers."""
    parts = [p for p in str(text).split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers 'x,y,z', got {text!r}")
    try:
        x, y, z = (parse_float(p) for p in parts)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected three finite comma-separated numbers 'x,y,z', got {text!r}") from None
    return (x, y, z)


triplet.__name__ = "x,y,z"


class Renamed(argparse.Action):
    """A flag that was renamed: using it is a one-line usage error naming the new flag, e.g.
    ``p.add_argument("--start", action=Renamed, new="--start-progress", why="...")``."""

    def __init__(self, option_strings, dest, new: str, why: str = "", nargs="?", **kw):
        kw.setdefault("help", argparse.SUPPRESS)
        kw.pop("default", None)
        super().__init__(option_strings, dest=argparse.SUPPRESS, nargs=nargs, default=argparse.SUPPRESS, **kw)
        self.new, self.why = new, why

    def __call__(self, parser, namespace, values, option_string=None):
        why = f" ({self.why})" if self.why else ""
        parser.error(f"{option_string} was renamed to {self.new}{why}; use {self.new}")


def input_file(text: str):
    """An existing regular file (a ``Path``): a missing path, a folder, a FIFO or a device is
    refused when the command line is parsed, before any computation."""
    import os
    import stat
    from pathlib import Path

    p = Path(text)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise argparse.ArgumentTypeError(f"{text}: no such file") from None
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text}: cannot be read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise argparse.ArgumentTypeError(f"{text}: is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        kind = "a FIFO (named pipe)" if stat.S_ISFIFO(st.st_mode) else "a device or socket"
        raise argparse.ArgumentTypeError(f"{text}: is {kind}, not a regular file")
    if not os.access(p, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: is not readable")
    return p


input_file.__name__ = "file"
