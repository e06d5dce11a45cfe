"""Benchmark suites for ``heatfields bench <suite> [--json FILE]``.

Each suite is a module ``heatfields.bench.<suite>`` defining

``def run(quick: bool = False, data_dir: pathlib.Path | None = None) -> list[BenchRecord]``

and a one-line module docstring. Records follow the JSON contract
``{"suite", "name", "n_points", "value", "unit", "baseline", "ratio"}``; ``baseline`` is the
value of a reference implementation measured in the same process and ``ratio`` is
``baseline / value`` for times (speed-up, > 1 means faster than the baseline) or
``value / baseline`` for rates, as stated per record by ``higher_is_better``.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from dataclasses import dataclass
from pathlib import Path

from ..experiments.timing import timeit

__all__ = ["BenchRecord", "timeit", "suites", "run_suite", "default_data_dir", "format_table"]


@dataclass
class BenchRecord:
    """One measured number. ``ratio`` is filled from ``baseline`` so that > 1 is better."""

    suite: str
    name: str
    n_points: int | None
    value: float
    unit: str
    baseline: float | None = None
    ratio: float | None = None
    higher_is_better: bool = False

    def __post_init__(self):
        if self.baseline is not None and self.ratio is None and self.value:
            if self.higher_is_better:
                self.ratio = float(self.value / self.baseline)
            else:
                self.ratio = float(self.baseline / self.value)

    def as_json(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("higher_is_better")
        return d


def default_data_dir() -> Path | None:
    """``../shared/data`` next to the current folder or the repository, if present."""
    candidates = [Path.cwd().parent / "shared" / "data", Path(__file__).resolve().parents[3].parent / "shared" / "data"]
    for c in candidates:
        if c.is_dir():
            return c
    return None


def suites() -> dict[str, str]:
    """Available suite names mapped to their one-line descriptions."""
    from . import __path__ as pkg_path

    out = {}
    for info in pkgutil.iter_modules(pkg_path):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        out[info.name] = (mod.__doc__ or "").strip().splitlines()[0] if mod.__doc__ else ""
    return out


def run_suite(name: str, quick: bool = False, data_dir: Path | None = None) -> list[BenchRecord]:
    from ..errors import InputError

    available = suites()
    if name not in available:
        raise InputError(f"unknown bench suite {name!r}; choose one of {sorted(available)}")
    mod = importlib.import_module(f"{__name__}.{name}")
    return list(mod.run(quick=quick, data_dir=data_dir))


def format_table(records: list[BenchRecord]) -> str:
    rows = [("name", "n_points", "value", "unit", "baseline", "ratio")]
    for r in records:
        rows.append((
            r.name,
            "" if r.n_points is None else str(r.n_points),
            f"{r.value:.4g}",
            r.unit,
            "" if r.baseline is None else f"{r.baseline:.4g}",
            "" if r.ratio is None else f"{r.ratio:.3g}x",
        ))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows)
