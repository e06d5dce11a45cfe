"""Sweep descriptions: a grid of parameter cells times a list of seeds, and what to aggregate.

A sweep is given either by a built-in experiment (``SWEEPS`` of an experiment module, e.g.
``fig3.3``) or by a small TOML file::

    experiment = "fig3.3"          # a built-in sweep, or any name together with `task`
    task = "mypkg.mymod:run_one"   # optional: task(params, seed) -> {metric: value}
    seeds = 20                     # 20 -> 0..19; or a list [0, 1, 5]; or {start = 0, stop = 20}
    metrics = ["eps_final"]        # scalar results aggregated per cell
    retries = 1                    # extra attempts for a unit that raises

    [grid]                         # cells: the Cartesian product of these lists
    method = ["smc", "active_nonstationary"]
    target = ["fine"]

    [fixed]                        # parameters of every unit (part of its identity)
    [quick]                        # overrides used with --quick: grid, seeds, fixed

Keys left out of a file that names a built-in experiment keep the built-in values.
"""

from __future__ import annotations

import importlib
import itertools
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from ..errors import InputError

__all__ = ["SweepSpec", "Unit", "builtin_spec", "load_spec", "resolve_task"]

_SCALAR = (str, int, float, bool)
_FILE_KEYS = {"experiment", "task", "grid", "seeds", "metrics", "retries", "fixed", "quick"}
_QUICK_KEYS = {"grid", "seeds", "fixed"}


@dataclass(frozen=True)
class Unit:
    """One unit of work: the cell's grid values, all parameters (cell + fixed) and the seed."""

    cell: dict
    params: dict
    seed: int


@dataclass(frozen=True)
class SweepSpec:
    """A parameter grid times seeds for one experiment.

    Attributes:
        experiment: name of the experiment (part of every unit's identity).
        grid: parameter name -> list of values; cells are the Cartesian product, in key order.
        seeds: seeds run in every cell.
        metrics: scalar results aggregated per cell.
        retries: extra attempts for a unit that raises (0 = one attempt).
        fixed: parameters given to every unit, not part of its cell.
        task: ``task(params, seed) -> dict``, a module-level (picklable) function.
        thesis: the thesis's numbers, ``[{param: value, ..., metric: shown value}]``.
        figure: optional ``figure(rows, records, out_dir) -> list[Path]``.
    """

    experiment: str
    grid: dict[str, list]
    seeds: list[int]
    metrics: list[str]
    retries: int = 1
    fixed: dict = field(default_factory=dict)
    task: Callable[[dict, int], dict] | None = None
    thesis: tuple = ()
    figure: Callable | None = None

    def __post_init__(self):
        _check_spec(self)

    def cells(self) -> list[dict]:
        """Every cell of the grid, ``{name: value}``, in a fixed order."""
        names = list(self.grid)
        return [dict(zip(names, vals)) for vals in itertools.product(*(self.grid[n] for n in names))]

    def units(self) -> list[Unit]:
        """Every (cell, seed) unit, cell-major."""
        return [Unit(cell, {**self.fixed, **cell}, int(s)) for cell in self.cells() for s in self.seeds]


def _fail(key: str, msg: str, source: str = "sweep") -> NoReturn:
    raise InputError(f"{source}: key {key!r}: {msg}")


def _check_spec(s: SweepSpec, source: str = "sweep") -> None:
    if not isinstance(s.experiment, str) or not s.experiment:
        _fail("experiment", f"expected a non-empty string, got {s.experiment!r}", source)
    if not isinstance(s.grid, dict) or not s.grid:
        _fail("grid", f"expected a table of parameter lists, got {s.grid!r}", source)
    for k, v in s.grid.items():
        if not isinstance(v, list) or not v:
            _fail(f"grid.{k}", f"expected a non-empty list of values, got {v!r}", source)
        if not all(isinstance(x, _SCALAR) for x in v):
            _fail(f"grid.{k}", f"values must be strings, numbers or booleans, got {v!r}", source)
        if len({repr(x) for x in v}) != len(v):
            _fail(f"grid.{k}", f"values repeat: {v!r}", source)
    if not isinstance(s.seeds, list) or not s.seeds or not all(isinstance(x, int) and not isinstance(x, bool) for x in s.seeds):
        _fail("seeds", f"expected a non-empty list of integers, got {s.seeds!r}", source)
    if len(set(s.seeds)) != len(s.seeds):
        _fail("seeds", "seeds repeat", source)
    if not isinstance(s.metrics, list) or not s.metrics or not all(isinstance(m, str) and m for m in s.metrics):
        _fail("metrics", f"expected a non-empty list of metric names, got {s.metrics!r}", source)
    if not isinstance(s.retries, int) or isinstance(s.retries, bool) or s.retries < 0:
        _fail("retries", f"expected an integer >= 0, got {s.retries!r}", source)
    if not isinstance(s.fixed, dict):
        _fail("fixed", f"expected a table, got {s.fixed!r}", source)
    both = set(s.fixed) & set(s.grid)
    if both:
        _fail("fixed", f"parameters {sorted(both)} are both fixed and in the grid", source)
    if s.task is not None and not callable(s.task):
        _fail("task", f"expected a function task(params, seed) -> dict, got {s.task!r}", source)


def _seeds(value: Any, source: str, key: str = "seeds") -> list[int]:
    if isinstance(value, bool):
        _fail(key, f"expected a count, a list or {{start, stop}}, got {value!r}", source)
    if isinstance(value, int):
        if value < 1:
            _fail(key, f"a count of seeds must be >= 1, got {value}", source)
        return list(range(value))
    if isinstance(value, dict):
        extra = set(value) - {"start", "stop"}
        if extra or "stop" not in value:
            _fail(key, f"expected {{start = A, stop = B}}, got {value!r}", source)
        a, b = value.get("start", 0), value["stop"]
        if not (isinstance(a, int) and isinstance(b, int)) or b <= a:
            _fail(key, f"expected integers start < stop, got {value!r}", source)
        return list(range(a, b))
    if isinstance(value, (list, tuple, range)):
        return list(value)
    _fail(key, f"expected a count, a list or {{start, stop}}, got {value!r}", source)
    return []  # unreachable


def resolve_task(ref: str, source: str = "sweep") -> Callable:
    """Import ``"package.module:function"``."""
    if not isinstance(ref, str) or ref.count(":") != 1:
        _fail("task", f"expected 'package.module:function', got {ref!r}", source)
    mod_name, attr = ref.split(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        _fail("task", f"cannot import module {mod_name!r} ({exc}); is it on PYTHONPATH?", source)
    fn = getattr(mod, attr, None)
    if not callable(fn):
        _fail("task", f"module {mod_name!r} has no function {attr!r}", source)
    return fn


def builtin_spec(name: str, *, quick: bool = False, retries: int = 1) -> SweepSpec:
    """The sweep of a built-in experiment (``SWEEPS`` in :mod:`heatfields.experiments`)."""
    from ..experiments import registry, sweep_registry

    defs = sweep_registry()
    if name not in defs:
        if name in registry():
            raise InputError(f"experiment {name!r} has no sweep definition; sweepable experiments: {sorted(defs)} "
                             f"(run it without --workers)")
        raise InputError(f"unknown experiment {name!r}; sweepable experiments: {sorted(defs)}")
    d = defs[name]
    grid = {k: list(v) for k, v in d.grid.items()}
    seeds = list(d.seeds)
    fixed = dict(d.fixed)
    if quick:
        grid.update({k: list(v) for k, v in d.quick.get("grid", {}).items()})
        seeds = list(d.quick.get("seeds", seeds))
        fixed.update(d.quick.get("fixed", {}))
    return SweepSpec(name, grid, seeds, list(d.metrics), retries, fixed, d.task, tuple(d.thesis), d.figure)


def load_spec(path: str | Path, *, quick: bool = False) -> SweepSpec:
    """Read a TOML sweep description (see the module docstring); errors name the key."""
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"sweep file {src!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{src}: not valid TOML: {exc}") from None
    unknown = set(data) - _FILE_KEYS
    if unknown:
        _fail(sorted(unknown)[0], f"unknown key; valid keys are {sorted(_FILE_KEYS)}", src)
    if "experiment" not in data:
        _fail("experiment", "missing (the experiment's name, e.g. 'fig3.3')", src)
    name = data["experiment"]
    if not isinstance(name, str) or not name:
        _fail("experiment", f"expected a non-empty string, got {name!r}", src)
    q = data.get("quick", {})
    if not isinstance(q, dict) or set(q) - _QUICK_KEYS:
        _fail("quick", f"expected a table with keys among {sorted(_QUICK_KEYS)}, got {q!r}", src)
    for key in ("grid", "fixed"):
        if key in data and not isinstance(data[key], dict):
            _fail(key, f"expected a table, got {data[key]!r}", src)

    if "task" in data:
        task: Callable[[dict, int], dict] | None = resolve_task(data["task"], src)
        for key in ("grid", "seeds", "metrics"):
            if key not in data:
                _fail(key, "missing (required with 'task')", src)
        base: dict[str, Any] = dict(grid={}, seeds=[], metrics=[], fixed={}, thesis=(), figure=None)
    else:
        from ..experiments import sweep_registry

        if name not in sweep_registry():
            _fail("experiment", f"{name!r} is not a built-in sweep ({sorted(sweep_registry())}); "
                  "give 'task' = 'module:function' for your own", src)
        b = builtin_spec(name, quick=quick)
        task = b.task
        base = dict(grid=b.grid, seeds=b.seeds, metrics=b.metrics, fixed=b.fixed, thesis=b.thesis, figure=b.figure)

    grid = dict(base["grid"]) if "grid" not in data else dict(data["grid"])
    seeds = base["seeds"] if "seeds" not in data else _seeds(data["seeds"], src)
    fixed = {**base["fixed"], **data.get("fixed", {})}
    if quick:
        if "grid" in q:
            if not isinstance(q["grid"], dict):
                _fail("quick.grid", f"expected a table, got {q['grid']!r}", src)
            grid.update(q["grid"])
        if "seeds" in q:
            seeds = _seeds(q["seeds"], src, "quick.seeds")
        if "fixed" in q:
            if not isinstance(q["fixed"], dict):
                _fail("quick.fixed", f"expected a table, got {q['fixed']!r}", src)
            fixed.update(q["fixed"])
    metrics = data.get("metrics", base["metrics"])
    retries = data.get("retries", 1)
    spec = SweepSpec.__new__(SweepSpec)  # validate with the file name in messages
    for k, v in dict(experiment=name, grid=grid, seeds=seeds, metrics=metrics, retries=retries, fixed=fixed,
                     task=task, thesis=tuple(base["thesis"]), figure=base["figure"]).items():
        object.__setattr__(spec, k, v)
    _check_spec(spec, src)
    if "grid" in data and base["grid"]:  # a subset of a built-in grid keeps its parameter names
        missing = set(base["grid"]) - set(grid)
        if missing:
            _fail("grid", f"a built-in grid needs the parameters {sorted(base['grid'])}; missing {sorted(missing)}", src)
    return spec
