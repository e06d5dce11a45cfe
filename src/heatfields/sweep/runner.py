"""Run a sweep: skip the units already recorded, run the rest, retry failures, aggregate."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._io import write_json, write_text
from .aggregate import aggregate, to_csv, to_markdown
from .executors import make_executor
from .spec import SweepSpec
from .store import RecordStore, package_version, task_id

__all__ = ["SweepResult", "run_sweep", "Progress"]


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes:
        out_dir: folder with ``records/``, ``aggregate.csv``, ``aggregate.md``, ``sweep.json``.
        total: units in the sweep; ``skipped``: already recorded as ok before this run;
        ran: units executed now (each counted once, whatever its attempts); ``ok`` / ``failed``:
        units with a result / still failing after the retries (over the whole sweep).
        rows: the aggregate rows; ``records``: the records of this sweep's units.
        executor: ``serial`` | ``process`` | ``dask``; ``wall_s``: seconds of this run.
    """

    out_dir: Path
    total: int
    skipped: int
    ran: int
    ok: int
    failed: int
    executor: str
    workers: int
    wall_s: float
    rows: list = field(default_factory=list)
    records: list = field(default_factory=list)
    files: list = field(default_factory=list)


class Progress:
    """``done/total, rate, ETA`` on one stderr line; silent when disabled."""

    def __init__(self, label: str, total: int, done: int, enabled: bool, stream=None):
        self.label, self.total, self.done, self.enabled = label, total, done, enabled
        self.stream = stream or sys.stderr
        self.failed = 0
        self.start_done = done
        self.t0 = time.perf_counter()

    def text(self) -> str:
        el = time.perf_counter() - self.t0
        n = self.done - self.start_done
        rate = n / el if el > 0 else 0.0
        left = self.total - self.done
        eta = "?" if n == 0 else _hms(left / rate) if rate > 0 else "?"
        fail = f", {self.failed} failed" if self.failed else ""
        return f"{self.label}: {self.done}/{self.total} done{fail}, {rate:.2f}/s, ETA {eta}"

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        if self.enabled:
            self.stream.write("\r" + self.text() + " " * 4)
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s" if m else f"{sec}s"


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, workers: int = 1, scheduler: str | None = None,
              executor="auto", progress: bool | None = None, limit: int | None = None,
              on_record: Callable[[dict], None] | None = None) -> SweepResult:
    """Run ``spec`` into ``out_dir`` (records under ``out_dir/records``) and aggregate it.

    Units whose record is ``ok`` are skipped; the others run on the executor chosen by
    :func:`heatfields.sweep.make_executor` (``workers``, ``scheduler``, ``executor``: "auto",
    "serial", "process", "dask", or an executor already entered with ``with``, which is then
    reused and left open, e.g. one Dask cluster for several sweeps). A unit
    that raises is recorded as failed with its error and retried up to ``spec.retries`` times;
    the rest of the sweep goes on. ``limit`` runs at most that many pending units (the others stay
    pending for a later run). ``on_record`` is called with every record written. An interrupt
    (Ctrl-C) stops the workers; the records written so far stay, so a rerun resumes.
    """
    if spec.task is None:
        from ..errors import InputError

        raise InputError(f"sweep {spec.experiment!r} has no task function")
    from .._progress import progress_enabled

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    store = RecordStore(out_dir)
    version = package_version()
    units = spec.units()
    ids = [task_id(spec.experiment, u.params, u.seed, version) for u in units]
    prev: dict[str, Any] = {tid: store.load(tid) for tid in ids}
    pending = [i for i, tid in enumerate(ids) if not (prev[tid] and prev[tid].get("status") == "ok")]
    skipped = len(units) - len(pending)
    if limit is not None:
        pending = pending[: max(0, int(limit))]
    bar = Progress(f"sweep {spec.experiment}", len(units), skipped, progress_enabled() if progress is None else progress)

    own = isinstance(executor, str)  # an executor object is entered and closed by its owner
    ex = make_executor(workers, scheduler, executor) if own else executor
    ran = set()
    attempts = {i: (prev[ids[i]] or {}).get("attempts", 0) if (prev[ids[i]] or {}).get("status") == "failed" else 0
                for i in pending}
    try:
        with ex if own and pending else contextlib.nullcontext(ex):  # nothing to do: no cluster
            todo = list(pending)
            for _round in range(spec.retries + 1):
                if not todo:
                    break
                items = [(ids[i], spec.task, units[i].params, units[i].seed) for i in todo]
                index = {ids[i]: i for i in todo}
                again = []
                for item, out in ex.run(items):
                    i = index[item[0]]
                    ran.add(i)
                    attempts[i] += 1
                    rec = {"id": ids[i], "experiment": spec.experiment, "params": units[i].params, "cell": units[i].cell,
                           "seed": units[i].seed, "version": version, "attempts": attempts[i], **out}
                    store.write(rec)
                    prev[ids[i]] = rec
                    if on_record is not None:
                        on_record(rec)
                    if out["status"] == "ok":
                        bar.update(True)
                    elif _round < spec.retries:
                        again.append(i)
                    else:
                        bar.update(False)
                todo = again
    finally:
        bar.close()

    records = [prev[tid] for tid in ids if prev[tid] is not None]
    n_ok = sum(r["status"] == "ok" for r in records)
    res = SweepResult(out_dir, len(units), skipped, len(ran), n_ok, len(units) - n_ok, ex.name, ex.workers,
                      time.perf_counter() - t0, records=records)
    res.rows = aggregate(spec.cells(), spec.metrics, records, spec.thesis)
    _write_outputs(spec, res)
    return res


def _write_outputs(spec: SweepSpec, res: SweepResult) -> None:
    out = res.out_dir
    names = list(spec.grid)
    files = [write_text(out / "aggregate.csv", to_csv(res.rows)),
             write_text(out / "aggregate.md", to_markdown(
                 res.rows, names, f"{spec.experiment}: {len(spec.seeds)} seeds per cell, mean ± std, t-based 95% CI"))]
    failed = [{"params": r["params"], "seed": r["seed"], "attempts": r["attempts"], "error": r.get("error")}
              for r in res.records if r["status"] == "failed"]
    if spec.figure is not None and res.ok:
        files += [Path(p) for p in spec.figure(res.rows, [r for r in res.records if r["status"] == "ok"], out) or []]
    summary = {"experiment": spec.experiment, "version": package_version(), "grid": spec.grid, "fixed": spec.fixed,
               "seeds": spec.seeds, "metrics": spec.metrics, "retries": spec.retries, "total": res.total,
               "skipped": res.skipped, "ran": res.ran, "ok": res.ok, "failed": res.failed, "executor": res.executor,
               "workers": res.workers, "wall_s": res.wall_s, "failures": failed,
               "files": sorted(p.name for p in files)}
    files.append(write_json(out / "sweep.json", summary))
    res.files = [p.name for p in files]
