"""Sweeps: identical records on every executor, resume after a kill, recorded failures,
closed-form statistics, spec errors naming the key.

The synthetic experiment below computes numbers from its seed with numpy; the cell ``k = 3``
raises. Each execution drops a file in ``count_dir`` so the tests can count what ran.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from heatfields.errors import HeatfieldsError, HeatfieldsWarning, InputError
from heatfields.sweep import (
    DaskExecutor,
    ProcessExecutor,
    SweepSpec,
    builtin_spec,
    cell_stats,
    load_spec,
    run_sweep,
    task_id,
    worker_env,
)

TESTS = Path(__file__).resolve().parent


def synth_task(params: dict, seed: int) -> dict:
    """A deterministic unit: statistics of normals drawn from (seed, k); k = 3 raises."""
    count = Path(params["count_dir"])
    count.mkdir(parents=True, exist_ok=True)
    (count / f"k{params['k']}_s{seed}_{uuid.uuid4().hex}").touch()
    die = count.parent / "die_at"
    if die.exists() and die.read_text() == f"{params['k']} {seed}":
        os._exit(17)  # the driver dies mid-sweep (serial execution runs in the driver)
    if params["k"] == 3:
        raise ValueError(f"synthetic failure in cell k=3 (seed {seed})")
    x = np.random.default_rng([seed, params["k"]]).standard_normal(200) * params["scale"]
    return {"mean": float(x.mean()), "norm": float(np.linalg.norm(x)), "flag": bool(x[0] > 0),
            "maybe": None if seed % 2 else float(x[1]), "head": x[:3]}


def env_task(params: dict, seed: int) -> dict:
    """What a unit sees: its thread settings (numba reads NUMBA_NUM_THREADS at import)."""
    import numba
    from threadpoolctl import threadpool_info

    return {"numba_threads": numba.config.NUMBA_NUM_THREADS, "numba_now": numba.get_num_threads(),
            "blas_now": max(i["num_threads"] for i in threadpool_info()),
            "omp": os.environ.get("OMP_NUM_THREADS"), "blas": os.environ.get("OPENBLAS_NUM_THREADS"),
            "cache": os.environ.get("NUMBA_CACHE_DIR"), "pid": os.getpid()}


def _check_worker_env(tmp_path, executor, spawned=True):
    """Units run single-threaded on every executor; worker processes that the executor spawns
    start with the thread variables set (numba's thread pool is sized 1 at import), workers of
    an existing scheduler get them at registration; this process is left as it was."""
    pytest.importorskip("threadpoolctl")
    import numba

    assert set(worker_env()) >= {"OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"}
    before = {k: os.environ.get(k) for k in worker_env()}
    numba_before = numba.get_num_threads()
    spec = SweepSpec("env", {"k": [0]}, [0, 1, 2, 3], ["numba_threads"], 0, {}, env_task)
    res = run_sweep(spec, tmp_path / f"env-{uuid.uuid4().hex}", executor=executor, progress=False)
    assert res.ok == 4 and res.ran == 4
    for r in res.records:
        m = r["metrics"]
        assert m["numba_now"] == 1 and m["blas_now"] == 1, m
        if executor.name != "serial":
            assert m["omp"] == "1" and m["blas"] == "1" and m["pid"] != os.getpid(), m
            assert m["cache"] == os.environ.get("NUMBA_CACHE_DIR")
        if executor.name != "serial" and spawned:
            assert m["numba_threads"] == 1, m
    assert {k: os.environ.get(k) for k in worker_env()} == before
    assert numba.get_num_threads() == numba_before


def _spec(tmp_path, ks=(0, 1, 2), seeds=4, retries=1):
    return SweepSpec("synthetic", {"k": list(ks), "scale": [1.0, 2.5]}, list(range(seeds)),
                     ["mean", "norm", "flag", "maybe"], retries, {"count_dir": str(tmp_path / "count")}, synth_task)


def _executions(tmp_path) -> list[tuple[int, int]]:
    d = tmp_path / "count"
    if not d.is_dir():
        return []
    out = []
    for p in d.iterdir():
        k, s, _ = p.name.split("_")
        out.append((int(k[1:]), int(s[1:])))
    return out


def _core(records):
    """The parts of records that must not depend on the executor."""
    return sorted((r["id"], json.dumps(r["params"], sort_keys=True), r["seed"], r["status"],
                   json.dumps(r.get("metrics"), sort_keys=True), r["attempts"]) for r in records)


# ----------------------------------------------------------------------------- statistics
def test_cell_stats_matches_closed_form():
    x = [1.0, 2.0, 4.0, 7.0]
    st = cell_stats(x)
    mean = 3.5
    std = math.sqrt(((1 - 3.5) ** 2 + (2 - 3.5) ** 2 + (4 - 3.5) ** 2 + (7 - 3.5) ** 2) / 3)  # sqrt(7)
    t975_3 = 3.182446305284263  # Student t, 3 degrees of freedom, 97.5% quantile (tables: 3.182)
    assert st["n"] == 4
    assert st["mean"] == pytest.approx(mean, rel=1e-15)
    assert st["std"] == pytest.approx(math.sqrt(7.0), rel=1e-14) and st["std"] == pytest.approx(std, rel=1e-14)
    assert st["ci_high"] - st["mean"] == pytest.approx(t975_3 * math.sqrt(7.0) / 2.0, rel=1e-12)
    assert st["mean"] - st["ci_low"] == pytest.approx(st["ci_high"] - st["mean"], rel=1e-12)
    one = cell_stats([5.0])
    assert one == {"n": 1, "mean": 5.0, "std": None, "ci_low": None, "ci_high": None}
    assert cell_stats([])["n"] == 0 and cell_stats([])["mean"] is None


def test_large_sample_ci_approaches_normal():
    # n = 10001 values 0..10000: std = sqrt(n(n+1)/12) for a discrete uniform, t -> z = 1.95996
    x = np.arange(10001.0)
    st = cell_stats(x)
    std = math.sqrt(10001 * 10002 / 12)
    assert st["std"] == pytest.approx(std, rel=1e-12)
    assert (st["ci_high"] - st["mean"]) / (std / math.sqrt(10001)) == pytest.approx(1.959963984540054, rel=1e-3)


# ----------------------------------------------------------------------------- identity / spec
def test_task_id_depends_on_every_input():
    base = task_id("e", {"a": 1, "b": "x"}, 3, "1.0")
    assert base == task_id("e", {"b": "x", "a": 1}, 3, "1.0")  # key order does not matter
    others = {task_id("f", {"a": 1, "b": "x"}, 3, "1.0"), task_id("e", {"a": 2, "b": "x"}, 3, "1.0"),
              task_id("e", {"a": 1, "b": "x"}, 4, "1.0"), task_id("e", {"a": 1, "b": "x"}, 3, "1.1"),
              task_id("e", {"a": 1.0, "b": "x"}, 3, "1.0")}
    assert base not in others and len(others) == 5
    with pytest.raises(InputError, match="JSON"):
        task_id("e", {"a": float("nan")}, 0, "1")


def _toml(tmp_path, text) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, key", [
    ('experiment = "x"\ntask = "test_sweep:synth_task"\nseeds = 2\nmetrics = ["mean"]\n', "grid"),
    ('experiment = "x"\ntask = "test_sweep:synth_task"\nseeds = 0\nmetrics = ["m"]\n[grid]\nk = [1]\n', "seeds"),
    ('experiment = "x"\ntask = "test_sweep:synth_task"\nseeds = 2\nmetrics = []\n[grid]\nk = [1]\n', "metrics"),
    ('experiment = "x"\ntask = "test_sweep:synth_task"\nseeds = 2\nmetrics = ["m"]\n[grid]\nk = []\n', "grid.k"),
    ('experiment = "x"\ntask = "test_sweep:synth_task"\nseeds = 2\nmetrics = ["m"]\nretries = -1\n[grid]\nk = [1]\n',
     "retries"),
    ('experiment = "x"\ntask = "no_such_module_xyz:f"\nseeds = 2\nmetrics = ["m"]\n[grid]\nk = [1]\n', "task"),
    ('experiment = "x"\nseeds = 2\nmetrics = ["m"]\n[grid]\nk = [1]\n', "experiment"),
    ('experimnt = "fig3.3"\n', "experimnt"),
    ('seeds = 3\n', "experiment"),
    ('experiment = "fig3.3"\nseeds = {start = 5, stop = 2}\n', "seeds"),
    ('experiment = "fig3.3"\n[grid]\nmethod = ["smc"]\n', "grid"),
])
def test_spec_errors_name_the_key(tmp_path, text, key):
    with pytest.raises(HeatfieldsError, match=f"key '{key}'"):
        load_spec(_toml(tmp_path, text))


def test_spec_from_file_and_builtin(tmp_path):
    s = load_spec(_toml(tmp_path, 'experiment = "fig3.3"\nseeds = {start = 10, stop = 13}\n[grid]\n'
                                  'method = ["smc"]\ntarget = ["fine"]\n'))
    assert s.seeds == [10, 11, 12] and s.cells() == [{"method": "smc", "target": "fine"}]
    assert s.task is builtin_spec("fig3.3").task
    full, quick = builtin_spec("fig3.3"), builtin_spec("fig3.3", quick=True)
    assert len(full.seeds) == 100 and len(full.cells()) == 10 and len(quick.seeds) < len(full.seeds)  # 2 targets x 5 methods (incl. stationary at equal alpha)
    assert len(builtin_spec("table4.1").cells()) == 9 and len(builtin_spec("fig5.9").seeds) == 50
    with pytest.raises(InputError, match="no sweep definition"):
        builtin_spec("fig3.4")
    with pytest.raises(InputError, match="unknown experiment"):
        builtin_spec("fig9.9")


# ----------------------------------------------------------------------------- execution
def test_serial_records_failures_and_aggregates(tmp_path):
    from heatfields.sweep import SerialExecutor

    _check_worker_env(tmp_path, SerialExecutor())
    spec = _spec(tmp_path, ks=(0, 3), seeds=3, retries=2)
    res = run_sweep(spec, tmp_path / "out", workers=1, progress=False)
    assert res.executor == "serial" and res.total == 12 and res.ok == 6 and res.failed == 6
    ran = _executions(tmp_path)
    assert sorted(set(ran)) == [(k, s) for k in (0, 3) for s in range(3)]
    assert ran.count((3, 0)) == 2 * 3 and ran.count((0, 0)) == 2  # 2 scales x (1 + 2 retries) for k=3
    bad = [r for r in res.records if r["status"] == "failed"]
    assert len(bad) == 6 and all(r["attempts"] == 3 for r in bad)
    assert all("ValueError: synthetic failure in cell k=3" in r["error"] and "Traceback" in r["traceback"] for r in bad)
    # aggregates: the closed form on the stored values
    rows = {(r["k"], r["scale"], r["metric"]): r for r in res.rows}
    vals = [r["metrics"]["mean"] for r in res.records if r["status"] == "ok" and r["cell"] == {"k": 0, "scale": 2.5}]
    st = cell_stats(vals)
    assert rows[(0, 2.5, "mean")]["mean"] == st["mean"] and rows[(0, 2.5, "mean")]["ci_low"] == st["ci_low"]
    assert rows[(0, 1.0, "maybe")]["n"] == 2  # seeds 0 and 2 only (None is left out)
    assert 0.0 <= rows[(0, 1.0, "flag")]["mean"] <= 1.0
    assert rows[(3, 1.0, "mean")]["n"] == 0 and rows[(3, 1.0, "mean")]["failed"] == 3
    csv = (tmp_path / "out" / "aggregate.csv").read_text().splitlines()
    assert csv[0] == "k,scale,metric,n,mean,std,ci_low,ci_high,failed,thesis" and len(csv) == 1 + 4 * 4
    md = (tmp_path / "out" / "aggregate.md").read_text()
    assert "| k | scale | metric | n | mean ± std | 95% CI |" in md and "(3 failed)" in md
    summary = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert summary["failed"] == 6 and len(summary["failures"]) == 6
    # a rerun skips the ok units and retries only the failed ones
    res2 = run_sweep(_spec(tmp_path, ks=(0, 3), seeds=3, retries=0), tmp_path / "out", progress=False)
    assert res2.skipped == 6 and res2.ran == 6
    assert len(_executions(tmp_path)) == len(ran) + 6
    assert all(r["attempts"] == 4 for r in res2.records if r["status"] == "failed")
    # adding seeds runs only the new units (k = 0: 2 scales x 2 new seeds)
    n = len(_executions(tmp_path))
    res3 = run_sweep(_spec(tmp_path, ks=(0,), seeds=5), tmp_path / "out", progress=False)
    assert (res3.skipped, res3.ran, res3.ok) == (6, 4, 10) and len(_executions(tmp_path)) == n + 4


def test_process_pool_and_limit_resume(tmp_path):
    spec = _spec(tmp_path, ks=(0, 1), seeds=3)
    ref = run_sweep(spec, tmp_path / "serial", workers=1, progress=False)
    with ProcessExecutor(2) as pool:  # one pool of spawned workers for the three sweeps
        _check_worker_env(tmp_path, pool)
        part = run_sweep(spec, tmp_path / "pool", executor=pool, progress=False, limit=5)
        assert part.executor == "process" and part.ran == 5 and part.ok == 5
        n_before = len(_executions(tmp_path))
        done = run_sweep(spec, tmp_path / "pool", executor=pool, progress=False)
    assert done.skipped == 5 and done.ran == 7 and done.ok == 12
    assert len(_executions(tmp_path)) == n_before + 7
    assert _core(done.records) == _core(ref.records)  # bit-identical metrics, same ids


def test_unpicklable_task_and_non_json_result(tmp_path):
    def local_task(params, seed):  # not importable by a worker process
        return {"x": seed}

    spec = SweepSpec("local", {"k": [0]}, [0, 1], ["x"], 0, {}, local_task)
    with pytest.raises(InputError, match="cannot be sent to worker processes"):
        run_sweep(spec, tmp_path / "a", workers=2, executor="process", progress=False)
    assert run_sweep(spec, tmp_path / "a", workers=1, progress=False).ok == 2  # serial runs it

    def odd_task(params, seed):
        return {"x": object()} if seed else {"x": 1.0}

    res = run_sweep(SweepSpec("odd", {"k": [0]}, [0, 1], ["x"], 0, {}, odd_task), tmp_path / "b", progress=False)
    with pytest.warns(HeatfieldsWarning, match="metric 'y' is returned by none"):
        run_sweep(SweepSpec("odd", {"k": [0]}, [0, 1], ["x", "y"], 0, {}, odd_task), tmp_path / "b", progress=False)
    assert (res.ok, res.failed) == (1, 1)
    assert "not JSON serializable" in next(r["error"] for r in res.records if r["status"] == "failed")


def test_process_pool_worker_death_blames_only_its_unit(tmp_path):
    """A unit that kills its worker process is recorded as failed ('worker lost') after its
    retries; the units that shared the broken pool finish with one attempt."""
    (tmp_path / "die_at").write_text("1 1")
    spec = SweepSpec("crash", {"k": [0, 1]}, [0, 1, 2], ["mean"], 1, {"scale": 1.0, "count_dir": str(tmp_path / "count")},
                     synth_task)
    res = run_sweep(spec, tmp_path / "out", workers=2, executor="process", progress=False)
    assert res.ok == 5 and res.failed == 1
    (bad,) = [r for r in res.records if r["status"] == "failed"]
    assert (bad["params"]["k"], bad["seed"], bad["attempts"]) == (1, 1, 2) and "worker lost" in bad["error"]
    assert all(r["attempts"] == 1 for r in res.records if r["status"] == "ok")


def test_dask_local_cluster_matches_serial_and_resumes(tmp_path):
    pytest.importorskip("distributed")
    spec = _spec(tmp_path, ks=(0, 1, 3), seeds=3, retries=1)
    ref = run_sweep(spec, tmp_path / "serial", workers=1, progress=False)
    n_serial = len(_executions(tmp_path))

    class Stop(Exception):
        pass

    seen = []

    def interrupt(rec):
        seen.append(rec)
        if len(seen) == 4:
            raise Stop  # the driver is interrupted after four records

    from distributed import LocalCluster

    # someone else's cluster, reached by its address: the driver is interrupted, the cluster lives on
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, silence_logs=40) as external:
        with pytest.raises(Stop):
            run_sweep(spec, tmp_path / "dask", scheduler=external.scheduler_address, progress=False, on_record=interrupt)
        with DaskExecutor(address=external.scheduler_address) as ex:
            assert ex.workers == 2
            _check_worker_env(tmp_path, ex, spawned=False)
    written = {p.stem for p in (tmp_path / "dask" / "records").glob("*.json")}
    assert {r["id"] for r in seen} == written
    ok_before = {r["id"] for r in seen if r["status"] == "ok"}
    n_mid = len(_executions(tmp_path))
    with DaskExecutor(2) as cluster:  # our own LocalCluster, also used to check the workers' settings
        _check_worker_env(tmp_path, cluster)
        res = run_sweep(spec, tmp_path / "dask", executor=cluster, progress=False)
    assert res.executor == "dask" and res.skipped == len(ok_before)
    assert res.ran == res.total - len(ok_before)
    # workers may have started units in flight when interrupted; besides those, only missing units ran
    assert n_mid - n_serial >= 4
    assert res.ok == 12 and res.failed == 6
    assert all(r["attempts"] >= 2 and "synthetic failure" in r["error"] for r in res.records if r["status"] == "failed")
    assert [x for x in _core(res.records) if x[3] == "ok"] == [x for x in _core(ref.records) if x[3] == "ok"]
    workers = {r["worker"] for r in res.records if r["status"] == "ok"}
    assert all(str(os.getpid()) not in w for w in workers)  # ran in worker processes


def test_cli_killed_sweep_resumes_only_missing(tmp_path):
    spec_file = _toml(tmp_path, f'experiment = "synthetic"\ntask = "test_sweep:synth_task"\nseeds = 4\n'
                                f'metrics = ["mean", "norm"]\n[grid]\nk = [0, 1]\n[fixed]\nscale = 1.0\n'
                                f'count_dir = "{tmp_path / "count"}"\n')
    (tmp_path / "die_at").write_text("1 1")  # the 6th of 8 units kills the (serial) driver
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
           "HEATFIELDS_NO_PROGRESS": "1"}
    cmd = [sys.executable, "-m", "heatfields.cli", "sweep", str(spec_file), "--out", str(tmp_path / "out"), "--workers", "1"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 17, r.stderr
    out = tmp_path / "out" / "synthetic"
    assert len(list((out / "records").glob("*.json"))) == 5 and not list((out / "records").glob(".*tmp*"))
    first = _executions(tmp_path)
    assert len(first) == 6
    (tmp_path / "die_at").unlink()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "8/8 ok" in r.stdout and "5 already done" in r.stdout
    second = _executions(tmp_path)
    assert sorted(second) == sorted(first + [(1, 1), (1, 2), (1, 3)])  # only the 3 missing units ran


def test_cli_exit_codes(tmp_path, capsys):
    from heatfields.cli import main

    assert "test_sweep" in sys.modules  # the TOML below names this module's task
    spec_file = _toml(tmp_path, f'experiment = "synthetic"\ntask = "test_sweep:synth_task"\nseeds = 2\n'
                                f'metrics = ["mean"]\nretries = 0\n[grid]\nk = [0, 3]\n[fixed]\nscale = 1.0\n'
                                f'count_dir = "{tmp_path / "count"}"\n')
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o"), "--quiet"]) == 1  # k = 3 fails
    import json

    run = json.loads((tmp_path / "o" / "synthetic" / "run.json").read_text())  # the sweep folder's manifest
    assert run["status"] == "failed" and run["exit_code"] == 1 and run["command"] == "sweep"
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    assert main(["reproduce", "fig3.4", "--workers", "2", "--out", str(tmp_path / "o")]) == 2
    assert main(["sweep", str(spec_file), "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    capsys.readouterr()
    assert main(["reproduce", "list"]) == 0
    listing = capsys.readouterr().out.splitlines()
    marked = {line.split()[0] for line in listing if "[sweep]" in line.split()[1:2]}
    assert marked == {"fig3.3", "table4.1", "fig5.9"}


def test_serial_fallback_without_the_extra(tmp_path):
    """With the extra hidden (dask, threadpoolctl), --workers 2 uses a process pool, serial runs
    work and --scheduler is a clear error."""
    code = (
        "import sys, builtins\n"
        "real = builtins.__import__\n"
        "def imp(name, *a, **k):\n"
        "    if name.split('.')[0] in ('distributed', 'dask', 'threadpoolctl'):\n"
        "        raise ImportError('hidden for the test')\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = imp\n"
        "import importlib.util\n"
        "orig = importlib.util.find_spec\n"
        "importlib.util.find_spec = lambda n, *a: None if n.split('.')[0] in ('distributed', 'dask', 'threadpoolctl') else orig(n, *a)\n"
        "from heatfields.sweep import make_executor, run_sweep\n"
        "import test_sweep, pathlib\n"
        "tmp = pathlib.Path(sys.argv[1])\n"
        "spec = test_sweep._spec(tmp, ks=(0,), seeds=2)\n"
        "print(make_executor(2).name, make_executor(1).name)\n"
        "res = run_sweep(spec, tmp / 'o', workers=1, progress=False)\n"
        "print(res.executor, res.ok)\n"
        "try:\n"
        "    make_executor(2, 'tcp://127.0.0.1:1')\n"
        "except Exception as e:\n"
        "    print(type(e).__name__, 'sweep' in str(e))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:3] == ["process serial", "serial 4", "MissingDependencyError True"]


# ----------------------------------------------------------------------------- built-in units
def test_fig3_3_unit_is_the_reproduce_run(tmp_path):
    """Unit (method, target, seed i) draws the same q0 as ``reproduce fig3.3``'s configuration i."""
    from heatfields.experiments import RunContext
    from heatfields.experiments.wholebody import PlanarConfig, planar_setup, planar_targets, run_planar, sweep_fig3_3

    cfg = PlanarConfig(n_steps=50)
    targets = planar_targets(planar_setup(cfg)[0])
    q0 = RunContext(tmp_path, seed=0).rng(2).uniform(-np.pi, np.pi, 3)
    ref = run_planar("smc", targets["fine"], q0, cfg)
    got = sweep_fig3_3({"method": "smc", "target": "fine", "n_steps": 50}, 2)
    assert got["ergodicity"] == ref["ergodicity"] and got["eps_final"] == ref["ergodicity"][-1]
    with pytest.raises(ValueError, match="unknown method"):
        sweep_fig3_3({"method": "nope", "target": "fine"}, 0)


def test_fig5_9_unit_uses_the_reproduce_layout(tmp_path):
    from heatfields.experiments import RunContext
    from heatfields.experiments.imitation import sweep_fig5_9
    from heatfields.imitation import MazeLayout, sample_layouts

    nominal = MazeLayout()
    layouts = sample_layouts(nominal, 6, sigma=0.05, rng=RunContext(tmp_path, seed=0).rng(4, 1))
    got = sweep_fig5_9({"method": "replay", "max_steps": 3, "sigma": 0.05}, 4)
    assert got["displacement"] == layouts[4].displacement(nominal)
    assert got["success"] is False and got["steps"] is None  # 3 steps cannot cross the maze


def test_progress_line_done_rate_eta():
    import io

    from heatfields.sweep.runner import Progress

    buf = io.StringIO()
    p = Progress("sweep x", total=10, done=4, enabled=True, stream=buf)
    p.t0 -= 4.0  # as if 4 s had passed
    p.update(True)
    p.update(False)
    assert p.text() == "sweep x: 6/10 done, 1 failed, 0.50/s, ETA 8s"  # 2 units in 4 s, 4 left
    assert buf.getvalue().startswith("\rsweep x: 5/10 done, 0.25/s, ETA 20s")
    quiet = io.StringIO()
    q = Progress("sweep x", total=3, done=0, enabled=False, stream=quiet)
    q.update(True)
    q.close()
    assert quiet.getvalue() == ""
