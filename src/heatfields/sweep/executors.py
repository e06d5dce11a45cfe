"""Where the units run: in this process, in a process pool, or on Dask.

Every executor maps ``(key, task, params, seed)`` items to outcomes through :func:`run_unit`,
which never raises for an ordinary exception of the task: it returns ``{"status": "failed",
"error", "traceback"}`` so that one bad unit cannot take the others down. A worker that dies
(``os._exit``, a segfault, the OOM killer) is reported as a failed attempt of the units it held.

Workers run one thread each: ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``,
``MKL_NUM_THREADS`` and ``NUMBA_NUM_THREADS`` are set to 1 (see :func:`worker_env`) in the
environment the worker processes are *spawned* with, so they apply before numpy and numba are
imported there; all workers share one compiled-kernel cache (numba's default, or
``NUMBA_CACHE_DIR`` passed on).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import socket
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .._io import to_jsonable
from ..errors import InputError, MissingDependencyError

__all__ = ["run_unit", "single_threaded", "worker_env", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor",
           "have_dask"]

Item = tuple  # (key, task, params, seed)


def run_unit(task: Callable[[dict, int], dict], params: dict, seed: int) -> dict:
    """Run one unit and return its outcome (never raises an ``Exception`` of the task)."""
    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        with single_threaded():
            out = task(dict(params), int(seed))
        if not isinstance(out, dict):
            raise TypeError(f"task returned {type(out).__name__}, expected a dict of metrics")
        metrics = to_jsonable(out)
        json.dumps(metrics)  # a value the record cannot hold fails this unit, not the sweep
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        return {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "seconds": time.perf_counter() - t0, "worker": worker}
    return {"status": "ok", "metrics": metrics, "seconds": time.perf_counter() - t0, "worker": worker}


@contextlib.contextmanager
def single_threaded():
    """One BLAS/OpenMP thread (through threadpoolctl, when installed) and one numba thread.

    Every unit runs under it, on every executor, so its numbers do not depend on where it ran:
    a multi-threaded BLAS sums in another order and closed-loop runs amplify the last bits. The
    previous settings are restored afterwards (the serial executor runs in the caller's process).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl ships with the sweep extra
        limits = contextlib.nullcontext()
    else:
        limits = threadpool_limits(limits=1)
    nb = sys.modules.get("numba")
    prev = nb.get_num_threads() if nb is not None else None
    with limits:
        if nb is not None:
            nb.set_num_threads(1)
        try:
            yield
        finally:
            if nb is not None:
                nb.set_num_threads(prev)


def _died(exc: BaseException) -> dict:
    return {"status": "failed", "error": f"worker lost: {type(exc).__name__}: {exc}", "traceback": "",
            "seconds": float("nan"), "worker": ""}


def worker_env(threads: int = 1) -> dict[str, str]:
    """Environment of a worker process: ``threads`` BLAS/OpenMP/numba threads.

    ``NUMBA_CACHE_DIR`` is passed on when set here; otherwise workers use numba's default cache
    (``__pycache__`` beside the installed sources, or the user cache folder when those are read
    only), which every process of one installation shares, so kernels compile once.
    """
    n = str(int(threads))
    env = {"OMP_NUM_THREADS": n, "OPENBLAS_NUM_THREADS": n, "MKL_NUM_THREADS": n, "NUMBA_NUM_THREADS": n}
    if os.environ.get("NUMBA_CACHE_DIR"):
        env["NUMBA_CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]
    return env


@contextlib.contextmanager
def _environ(env: dict[str, str]):
    """Set ``env`` in ``os.environ`` while child processes are spawned; restore it after."""
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _init_worker(env: dict[str, str]) -> None:
    os.environ.update(env)


class SerialExecutor:
    """Units one after the other in this process (no extra dependency, easiest to debug)."""

    name = "serial"
    workers = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def run(self, items: Iterable[Item]) -> Iterator[tuple[Item, dict]]:
        for item in items:
            yield item, run_unit(*item[1:])


class ProcessExecutor:
    """A ``concurrent.futures.ProcessPoolExecutor`` of ``workers`` spawned processes.

    At most ``workers`` units are in flight, so when a worker process dies (which breaks the
    whole pool) only those units are lost; they are then rerun one at a time in a one-process
    pool, which tells the unit that killed its worker (recorded as a failed attempt) from the
    ones that merely shared the pool (their real outcome, no attempt lost).
    """

    name = "process"

    def __init__(self, workers: int):
        self.workers = int(workers)
        self.env = worker_env()
        self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._drop_pool(wait=True)
        return False

    def _drop_pool(self, wait: bool = False) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=wait, cancel_futures=True)
            self._pool = None

    def _new_pool(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker, initargs=(self.env,))

    def _submit(self, pool, item):
        with _environ(self.env):  # workers start on demand during submit: they inherit env
            return pool.submit(run_unit, *item[1:])

    def run(self, items: Iterable[Item]) -> Iterator[tuple[Item, dict]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        queue = list(items)[::-1]
        for task in {id(it[1]): it[1] for it in queue}.values():
            try:
                pickle.dumps(task)
            except (pickle.PicklingError, AttributeError, TypeError) as exc:
                raise InputError(f"the task {task!r} cannot be sent to worker processes ({exc}); define it at "
                                 "module level in an importable module, or run with --workers 1") from None
        inflight: dict = {}
        while queue or inflight:
            if self._pool is None:
                self._pool = self._new_pool(self.workers)
            while queue and len(inflight) < self.workers:
                it = queue.pop()
                inflight[self._submit(self._pool, it)] = it
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            if not any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                for f in done:
                    yield inflight.pop(f), f.result()
                continue
            # a worker died and took the pool down: every unit in flight is a suspect
            wait(list(inflight), timeout=60)
            lost = []
            for f, it in inflight.items():
                if f.done() and f.exception() is None:
                    yield it, f.result()
                else:
                    lost.append(it)
            inflight.clear()
            self._drop_pool()
            yield from self._isolate(lost)

    def _isolate(self, items: list) -> Iterator[tuple[Item, dict]]:
        from concurrent.futures.process import BrokenProcessPool

        pool = None
        try:
            for it in items:
                if pool is None:
                    pool = self._new_pool(1)
                try:
                    out = self._submit(pool, it).result()
                except BrokenProcessPool as exc:
                    out = _died(exc)
                    pool.shutdown(wait=False, cancel_futures=True)
                    pool = None
                yield it, out
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)


def have_dask() -> bool:
    """True when ``dask.distributed`` (the ``sweep`` extra) is importable."""
    import importlib.util

    return importlib.util.find_spec("distributed") is not None


class DaskExecutor:
    """Dask: a ``LocalCluster(workers, threads_per_worker=1)`` or an existing scheduler.

    With ``address`` the workers belong to someone else (``dask worker``, dask-jobqueue on
    SLURM): start them with one thread (``--nthreads 1``) and the variables of
    :func:`worker_env` exported; they are also set on each worker at registration, and every
    unit runs under :func:`single_threaded` anyway.
    """

    name = "dask"

    def __init__(self, workers: int = 2, address: str | None = None):
        if not have_dask():
            raise MissingDependencyError("Dask execution needs dask.distributed: pip install 'heatfields[sweep]' "
                                         "(or run with --workers 1, or without the extra for a process pool)")
        self.workers = int(workers)
        self.address = address
        self.env = worker_env()
        self.client: Any = None
        self.cluster = None

    def __enter__(self):
        import dask
        from distributed import Client, LocalCluster

        if self.address:
            try:
                self.client = Client(self.address, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise InputError(f"cannot reach the Dask scheduler at {self.address!r}: {exc}") from None
            self.client.register_plugin(_env_plugin(self.env), name="heatfields-sweep-env")
            self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        else:
            pre = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in self.env.items()}
            with dask.config.set(pre):
                snapshot = dict(os.environ)
                self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=40, env=self.env)
                # the nanny writes the pre-spawn variables into this process; undo that here
                for k in self.env:
                    if k in snapshot:
                        os.environ[k] = snapshot[k]
                    else:
                        os.environ.pop(k, None)
            self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None
        return False

    def run(self, items: Iterable[Item]) -> Iterator[tuple[Item, dict]]:
        from distributed import as_completed

        items = list(items)
        futs = {}
        for it in items:
            f = self.client.submit(run_unit, *it[1:], pure=False, key=f"sweep-{it[0]}-{time.monotonic_ns()}")
            futs[f.key] = (f, it)
        try:
            for fut in as_completed([f for f, _ in futs.values()]):
                try:
                    out = fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, lost connection
                    out = _died(exc)
                yield futs[fut.key][1], out
        finally:
            self.client.cancel([f for f, _ in futs.values()])


def _env_plugin_setup(env):
    os.environ.update(env)


def _env_plugin(env):
    """A WorkerPlugin setting ``env`` on every worker, present and future (pickled by value)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class EnvPlugin(WorkerPlugin):
        def setup(self, worker):
            _env_plugin_setup(env)

    return EnvPlugin()


def make_executor(workers: int = 1, scheduler: str | None = None, kind: str = "auto"):
    """The executor for ``workers`` and ``scheduler``.

    ``kind="auto"``: Dask when ``scheduler`` is given or ``workers > 1`` and the extra is
    installed, a process pool when ``workers > 1`` without it, else serial. ``kind`` may force
    ``"serial"``, ``"process"`` or ``"dask"``.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be an integer >= 1, got {workers!r}")
    if kind not in ("auto", "serial", "process", "dask"):
        raise InputError(f"unknown executor {kind!r}; choose auto, serial, process or dask")
    if scheduler and kind not in ("auto", "dask"):
        raise InputError(f"--scheduler needs the Dask executor, not {kind!r}")
    if kind == "dask" or scheduler:
        return DaskExecutor(workers, scheduler)
    if kind == "serial" or (kind == "auto" and workers == 1):
        return SerialExecutor()
    if kind == "process" or not have_dask():
        return ProcessExecutor(workers)
    return DaskExecutor(workers)
