"""Reproductions of the thesis experiments, run by ``heatfields reproduce NAME``.

Each module in this package defines ``EXPERIMENTS: dict[str, Callable[[RunContext], dict]]``
mapping a name such as ``"fig3.3"`` to a function. The function receives a
:class:`RunContext` (output folder, quick/full scale, seed, progress flag), writes its
tables and figures through the context, and returns a JSON-serialisable summary, which the
runner stores as ``summary.json``. Sweeps call :meth:`RunContext.cached` per unit of work so
that an interrupted run resumes where it stopped.

A module may also define ``SWEEPS: dict[str, SweepDef]``: the experiment split into
independent units ``task(params, seed) -> {metric: value}`` over a parameter grid, which
:mod:`heatfields.sweep` runs in parallel (``heatfields reproduce NAME --workers N``) with one
record per unit and confidence intervals per cell.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._io import save_figure, save_npz, to_jsonable, write_json, write_text
from ..errors import InputError

__all__ = ["RunContext", "SweepDef", "registry", "sweep_registry", "run_experiment"]


@dataclass
class RunContext:
    """What an experiment needs from the runner.

    Attributes:
        out_dir: folder for this experiment's files (created).
        quick: CI-sized run when True, the thesis scale when False.
        seed: root seed; derive per-run generators with :meth:`rng`.
        progress: show progress bars.
        options: experiment-specific settings from the command line (e.g. ``{"sim": "mujoco"}``
            from ``reproduce fig5.10 --sim mujoco``); read them with :meth:`option`.
    """

    out_dir: Path
    quick: bool = True
    seed: int = 0
    progress: bool = False
    files: list[str] = field(default_factory=list)
    options: dict[str, Any] = field(default_factory=dict)
    _read: set = field(default_factory=set, repr=False)

    def __post_init__(self):
        self.out_dir = Path(self.out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)

    def option(self, key: str, default: Any = None) -> Any:
        """The command-line option ``key`` (``default`` when not given); marks it as used."""
        self._read.add(key)
        return self.options.get(key, default)

    def int_option(self, key: str, default: int, minimum: int = 1) -> int:
        """An integer option (``--option key=N``) checked against ``minimum``; an
        :class:`InputError` names the option otherwise."""
        v = self.option(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v or int(v) < minimum:
            raise InputError(f"--option {key}: expected an integer >= {minimum}, got {v!r}")
        return int(v)

    def rng(self, *keys: int) -> np.random.Generator:
        """Independent generator for the sub-run identified by integer ``keys``."""
        return np.random.default_rng(np.random.SeedSequence([self.seed, *[int(k) for k in keys]]))

    def cached(self, key: str, fn: Callable[[], Any]) -> Any:
        """Return the stored JSON result for ``key`` or compute it with ``fn`` and store it."""
        path = self.out_dir / "runs" / f"{key}.json"
        if path.exists():
            try:
                return json.loads(path.read_text())
            except json.JSONDecodeError:
                path.unlink()
        value = to_jsonable(fn())
        write_json(path, value)
        return value

    def save_json(self, name: str, data: Any) -> Path:
        return self._record(write_json(self.out_dir / name, data))

    def save_text(self, name: str, text: str) -> Path:
        return self._record(write_text(self.out_dir / name, text))

    def save_npz(self, name: str, **arrays) -> Path:
        return self._record(save_npz(self.out_dir / name, **arrays))

    def save_figure(self, name: str, fig) -> Path:
        return self._record(save_figure(fig, self.out_dir / name))

    def save_page(self, name: str, fig) -> Path:
        """One offline page showing the plotly figure ``fig``, through the shared page writer
        (the plotly.js choice the command line set with ``--plotly``; inline by default)."""
        from ..viz.html import write_figure_page

        return self._record(write_figure_page(self.out_dir / name, fig, title=f"heatfields {name}"))

    def _record(self, p: Path) -> Path:
        self.files.append(p.name)
        return p


@dataclass(frozen=True)
class SweepDef:
    """An experiment as a grid of independent units (see :mod:`heatfields.sweep`).

    Attributes:
        task: module-level function ``task(params: dict, seed: int) -> dict`` returning the
            metrics of one unit (JSON-serialisable; scalars are aggregated, lists are kept in the
            record for figures). It must be deterministic in ``(params, seed)``.
        grid: parameter name -> list of values; the cells are their Cartesian product.
        seeds: seeds run in every cell (e.g. initial configurations, layouts, runs).
        metrics: names of the scalar results aggregated per cell (mean, std, 95% CI).
        fixed: parameters passed to every unit (part of its identity, not of its cell).
        quick: overrides for a CI-sized run: any of ``grid``, ``seeds``, ``fixed``.
        thesis: the thesis's numbers, a list of ``{param: value, ..., metric: shown value}``.
        figure: optional ``figure(rows, records, out_dir) -> list[Path]`` drawing the result
            from the aggregate rows and the ok records.
        doc: one line describing the sweep.
    """

    task: Callable[[dict, int], dict]
    grid: dict
    seeds: tuple
    metrics: tuple
    fixed: dict = field(default_factory=dict)
    quick: dict = field(default_factory=dict)
    thesis: tuple = ()
    figure: Callable | None = None
    doc: str = ""


def _collect(attr: str) -> dict:
    """Merge the ``attr`` dicts of every public module of this package."""
    out: dict = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        out.update(getattr(mod, attr, {}))
    return out


def sweep_registry() -> dict[str, SweepDef]:
    """Every experiment that defines a sweep (``SWEEPS`` in its module), by name."""
    return _collect("SWEEPS")


def registry() -> dict[str, Callable[[RunContext], dict]]:
    """All experiments found in this package, by name."""
    return _collect("EXPERIMENTS")


def run_experiment(name: str, out_dir: str | Path, quick: bool = True, seed: int = 0, progress: bool = False,
                   options: dict[str, Any] | None = None) -> dict:
    """Run experiment ``name`` into ``out_dir/name`` and return its summary.

    ``options``: experiment-specific settings (:attr:`RunContext.options`); an option the
    experiment never reads raises :class:`InputError` after the run (it had no effect).
    """
    reg = registry()
    if name not in reg:
        raise InputError(f"unknown experiment {name!r}; choose one of {sorted(reg)}")
    opts = {k: v for k, v in (options or {}).items() if v is not None}
    ctx = RunContext(Path(out_dir) / name, quick=quick, seed=seed, progress=progress, options=opts)
    summary = reg[name](ctx)
    unused = sorted(set(opts) - ctx._read)
    if unused:
        raise InputError(f"experiment {name!r} does not take the option(s) {unused}; remove them")
    summary = {"experiment": name, "quick": quick, "seed": seed, **({"options": opts} if opts else {}),
               **(summary or {}), "files": sorted(set(ctx.files))}
    write_json(ctx.out_dir / "summary.json", summary)
    return summary
