"""Experiment sweeps: a parameter grid times seeds, run in parallel, resumable, with statistics.

* :mod:`~heatfields.sweep.spec`: :class:`SweepSpec` from a TOML file (:func:`load_spec`) or a
  built-in experiment (:func:`builtin_spec`, from the ``SWEEPS`` of an experiment module).
* :mod:`~heatfields.sweep.store`: one atomic JSON record per (parameters, seed) unit under the
  content hash :func:`task_id` of its inputs and the package version.
* :mod:`~heatfields.sweep.executors`: serial, process pool, or Dask (``LocalCluster`` or an
  existing scheduler; the ``sweep`` extra), one BLAS/numba thread per worker.
* :mod:`~heatfields.sweep.aggregate`: mean, std and t-based 95% CI per cell; CSV + Markdown.
* :func:`run_sweep` ties them together (``heatfields sweep FILE``,
  ``heatfields reproduce NAME --workers N``). See ``docs/sweep.md``.
"""

from .aggregate import aggregate, cell_stats, to_csv, to_markdown
from .executors import DaskExecutor, ProcessExecutor, SerialExecutor, make_executor, run_unit, worker_env
from .runner import SweepResult, run_sweep
from .spec import SweepSpec, Unit, builtin_spec, load_spec
from .store import RecordStore, package_version, task_id

__all__ = [
    "SweepSpec", "Unit", "builtin_spec", "load_spec", "RecordStore", "package_version", "task_id",
    "SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor", "run_unit", "worker_env", "aggregate", "cell_stats", "to_csv", "to_markdown",
    "SweepResult", "run_sweep",
]
