"""Tactile ergodic control (Ch. 4): PC-HEDAC steps/s vs a naive full-cloud spectral step, and GP batch updates.

Records (all baselines measured in this process):

* ``pc_hedac_steps_per_s[<cloud>]``: control steps per second of the incremental PC-HEDAC step
  (one compiled loop over 500-step runs, median of repeats) against the *naive* step, the same
  compiled dynamics with the full ``Phi (exp(-lam tau) * Phi^T M s)`` every step
  (``higher_is_better``: ratio = ours / naive).
* ``pc_hedac_steps_per_s_vs_strongest_naive[<cloud>]``: the same rate against the strongest
  naive variant, ``strongest_naive``: the full projection ``c = Phi^T M s`` recomputed every
  step (the controller's public ``resync()``) but the field reconstructed only at the ``K``
  points the gradient fit uses (the compiled step). This ratio is the algorithmic gain of the
  incremental projection alone; it includes one Python call per step on the baseline's side.
* ``naive_full_cloud_steps_per_s[<cloud>]``, ``strongest_naive_steps_per_s[<cloud>]``: the two
  baselines' own rates, recorded under their names.
* ``pc_hedac_python_step_per_s[<cloud>]``: the same, one ``step()`` Python call per step.
* ``pc_hedac_numpy_reference_steps_per_s[<cloud>]``: the pure-numpy reference step (k-d tree,
  ``lstsq``, full diffusion), for comparison with interpreted implementations.
* ``pc_hedac_metric_500[<cloud>]``: normalised ergodicity (Eq. 3.14) after 500 steps, ours vs
  naive from the same start (same dynamics: equal up to round-off; ratio = naive / ours).
* ``gp_batch_update_50_onto_500[<form>]``: seconds to add 50 samples to a heat-kernel GP that
  holds 500, posterior mean and variance refreshed on all ~6k points, against a dense refit
  from scratch (Cholesky of the 550 x 550 Gram matrix and the posterior on all points).

* ``blas_threads``: the BLAS/OpenMP threads the suite ran with. The suite pins them to 1
  through ``threadpoolctl`` when it is installed (dense baselines change by 4x with the thread
  count on an oversubscribed machine); the record names carry ``blas=<n>``.

* ``notebook_*`` (the plate only): a numpy transcription of the authors' notebook loop
  (:mod:`heatfields.bench._notebook`, with its defects) on the notebook's own 6,228-point
  voxelisation of ``plate_shapes.ply`` (3 mm voxels; the same count as the notebook prints),
  200 eigenpairs, 500 steps from each of ``n_starts`` random start points (10; quick: 3):

  - ``notebook_steps_per_s``: its rate (median over the starts);
  - ``pc_hedac_steps_per_s_vs_notebook``: PC-HEDAC's rate on the same cloud and target against it;
  - ``notebook_eps_l2_500_own``: the notebook's residual ``|max(g - c / sum c, 0)| / |g|`` with
    its own coverage after 500 steps (mean; ``..._std``: the standard deviation over starts) -
    the quantity ``../shared/SPEC.md`` reports as 0.505 +- 0.052;
  - ``eps_l2_equal_path[<method>]`` (+ ``_std``) for notebook, pc_hedac, naive and
    strongest_naive: the same residual with one common footprint (the notebook's 7.5 mm disk,
    deposited every 1.5 mm of arc length) after the same path length, the notebook's 500-step
    path from the same start (its agent moves up to 6 mm per step, PC-HEDAC's ``0.5 h``, so
    PC-HEDAC runs as many steps as it takes to travel as far).

Clouds: ``plate_shapes.ply`` (7,876 points, 200 eigenpairs) and ``bun270_X.ply`` voxel-
sub-sampled to about 8k points (largest connected piece), both from ``data_dir``; a procedural
hemisphere when the scans are absent.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from ..operators import laplacian
from . import BenchRecord

SUITE = "tactile"


def _clouds(data_dir: Path | None, quick: bool):
    from ..geometry import load, shapes, target_weights
    from ..geometry.noise import voxel_downsample

    out = []
    if data_dir is not None and (Path(data_dir) / "plate_shapes.ply").exists():
        pc = load(Path(data_dir) / "plate_shapes.ply")
        out.append(("plate_shapes", pc, target_weights(pc)))
    if data_dir is not None and (Path(data_dir) / "bun270_X.ply").exists():
        full = load(Path(data_dir) / "bun270_X.ply")
        voxel = 0.0016 if not quick else 0.0025
        pc = voxel_downsample(full, voxel)
        n_comp, labels = pc.components
        if n_comp > 1:
            keep = np.flatnonzero(labels == np.argmax(np.bincount(labels)))
            pc = pc.subset(keep, name="bun270_X")
        q = target_weights(pc)
        if np.any(q > 0.5):
            q = (q > 0.5).astype(float)
        out.append(("bun270_X_sub", pc, q))
    if not out:
        pc = shapes.hemisphere(3000 if quick else 6000)
        P = np.asarray(pc.points)
        out.append(("hemisphere", pc, (P[:, 0] > 0.02).astype(float) + 0.05))
    return out


def _median_rate(ctrl, n_steps: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        ctrl.reset()
        r = ctrl.run(n_steps)
        rates.append(n_steps / r.wall_time)
    return float(np.median(rates))


def _strongest_naive_rate(ctrl, n_steps: int, repeats: int) -> float:
    """Steps/s with the full projection every step (``resync``) and the local reconstruction."""
    rates = []
    for _ in range(repeats):
        ctrl.reset()
        t0 = time.perf_counter()
        for _ in range(n_steps):
            ctrl.resync()
            ctrl.run(1)
        rates.append(n_steps / (time.perf_counter() - t0))
    return float(np.median(rates))


def _hedac_records(name, pc, q, n_eigs, quick, blas: str = "blas=?") -> list[BenchRecord]:
    from ..diffusion.spectral import SpectralBasis
    from ..ergodic.surface import SurfaceErgodicController

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        basis = SpectralBasis(laplacian(pc), n_eigs)
    N = pc.n_points
    ours = SurfaceErgodicController(pc, q, basis=basis)
    naive = SurfaceErgodicController(pc, q, basis=basis, method="naive", footprint_sigma=ours.footprint_sigma)
    ref = SurfaceErgodicController(pc, q, basis=basis, method="numpy", footprint_sigma=ours.footprint_sigma)
    for c in (ours, naive):  # compile / warm up
        c.run(5)
    n500 = 500
    reps = 3 if quick else 7
    rate_ours = _median_rate(ours, n500, reps)
    rate_naive = _median_rate(naive, n500, 1 if quick else 3)
    strongest = SurfaceErgodicController(pc, q, basis=basis, footprint_sigma=ours.footprint_sigma)
    strongest.run(5)
    rate_strong = _strongest_naive_rate(strongest, 100 if quick else n500, 1 if quick else 3)
    ref.reset()
    n_ref = 20 if quick else 100
    rate_ref = n_ref / ref.run(n_ref).wall_time
    # per-call Python stepping
    ours.reset()
    n_py = 500 if quick else 2000
    t0 = time.perf_counter()
    for _ in range(n_py):
        ours.step()
    rate_py = n_py / (time.perf_counter() - t0)
    ours.reset()
    ours.run(n500)
    naive.reset()
    naive.run(n500)
    m_ours, m_naive = ours.metric(), naive.metric()
    strongest.reset()
    for _ in range(n500):
        strongest.resync()
        strongest.run(1)
    m_strong = strongest.metric()
    tag = f"[{name}, {n_eigs} eigs, K={ours.agent.K}, K_f={ours.footprint_neighbors}, {blas}]"
    return [
        BenchRecord(SUITE, f"pc_hedac_steps_per_s{tag}", N, rate_ours, "steps/s", baseline=rate_naive,
                    higher_is_better=True),
        BenchRecord(SUITE, f"pc_hedac_steps_per_s_vs_strongest_naive{tag}", N, rate_ours, "steps/s",
                    baseline=rate_strong, higher_is_better=True),
        BenchRecord(SUITE, f"naive_full_cloud_steps_per_s{tag}", N, rate_naive, "steps/s"),
        BenchRecord(SUITE, f"strongest_naive_steps_per_s{tag}", N, rate_strong, "steps/s"),
        BenchRecord(SUITE, f"strongest_naive_metric_500{tag}", N, m_strong, "eps (Eq. 3.14)", baseline=m_ours,
                    higher_is_better=False),
        BenchRecord(SUITE, f"pc_hedac_python_step_per_s{tag}", N, rate_py, "steps/s", baseline=rate_naive,
                    higher_is_better=True),
        BenchRecord(SUITE, f"pc_hedac_numpy_reference_steps_per_s{tag}", N, rate_ref, "steps/s"),
        BenchRecord(SUITE, f"pc_hedac_metric_500{tag}", N, m_ours, "eps (Eq. 3.14)", baseline=m_naive,
                    higher_is_better=False),
    ]


def _run_to_length(ctrl, start: int, length: float, chunk: int, strongest: bool = False,
                   max_steps: int = 20000) -> np.ndarray:
    """Positions of ``ctrl`` reset to ``start`` and stepped until its path is at least ``length`` [m]."""
    from ._notebook import path_length

    ctrl.reset(start=start)
    runs = []
    total = 0
    while total < max_steps:
        if strongest:
            pos = []
            for _ in range(chunk):
                ctrl.resync()
                pos.append(ctrl.run(1).positions)
            runs.append(np.vstack(pos))
        else:
            runs.append(ctrl.run(chunk).positions)
        total += chunk
        if path_length(np.vstack(runs)) >= length:
            break
    return np.vstack(runs)


def _notebook_records(path: Path, quick: bool, blas: str) -> list[BenchRecord]:
    """The ``notebook`` records on the notebook's own voxelisation of the plate (module docstring)."""
    from ..diffusion.spectral import SpectralBasis
    from ..ergodic.surface import SurfaceErgodicController
    from ..geometry.pointcloud import PointCloud
    from ._notebook import NotebookLoop, disk_coverage, eps_l2, notebook_cloud, path_length

    P, goal = notebook_cloud(path)
    pc = PointCloud(P)
    n_eigs = 200
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        L = laplacian(pc)
        basis = SpectralBasis(L, n_eigs)
    N = pc.n_points
    loop = NotebookLoop(P, goal, basis.eigenvalues, basis.eigenvectors, np.asarray(L.mass))
    n_starts = 3 if quick else 10
    n_steps = 500
    starts = np.random.default_rng(2024).choice(np.flatnonzero(np.ones(N)), n_starts, replace=False)
    ours = SurfaceErgodicController(pc, goal, basis=basis, start=int(starts[0]))
    fs = ours.footprint_sigma
    naive = SurfaceErgodicController(pc, goal, basis=basis, method="naive", footprint_sigma=fs, start=int(starts[0]))
    strong = SurfaceErgodicController(pc, goal, basis=basis, footprint_sigma=fs, start=int(starts[0]))
    for c in (ours, naive, strong):
        c.run(5)
    nb_time, nb_own = 0.0, []
    eps: dict[str, list[float]] = {"notebook": [], "pc_hedac": [], "naive": [], "strongest_naive": []}
    rates = []
    for i, st in enumerate(starts):
        traj, cov, wall = loop.run(P[st], n_steps)
        nb_time += wall
        nb_own.append(eps_l2(goal, cov))
        length = path_length(np.vstack([P[st], traj]))
        eps["notebook"].append(eps_l2(goal, disk_coverage(loop.tree, N, np.vstack([P[st], traj]), length)))
        for name, ctrl in (("pc_hedac", ours), ("naive", naive), ("strongest_naive", strong)):
            if name != "pc_hedac" and quick and i > 0:
                continue  # quick: the baselines follow PC-HEDAC's path; check it from one start
            pos = _run_to_length(ctrl, int(st), length, 250, strongest=name == "strongest_naive")
            eps[name].append(eps_l2(goal, disk_coverage(loop.tree, N, pos, length)))
        rates.append(_median_rate(ours, n_steps, 1))
    rate_nb = n_starts * n_steps / nb_time
    rate_ours = float(np.median(rates))
    tag = f"[plate_shapes voxel 3 mm, {N} pts, {n_eigs} eigs, {n_starts} starts, {blas}]"
    out = [
        BenchRecord(SUITE, f"notebook_steps_per_s{tag}", N, rate_nb, "steps/s"),
        BenchRecord(SUITE, f"pc_hedac_steps_per_s_vs_notebook{tag}", N, rate_ours, "steps/s", baseline=rate_nb,
                    higher_is_better=True),
        BenchRecord(SUITE, f"notebook_eps_l2_500_own{tag}", N, float(np.mean(nb_own)), "eps_l2"),
        BenchRecord(SUITE, f"notebook_eps_l2_500_own_std{tag}", N, float(np.std(nb_own, ddof=1)), "eps_l2"),
    ]
    for name, vals in eps.items():
        ref = float(np.mean(eps["notebook"]))
        out.append(BenchRecord(SUITE, f"eps_l2_equal_path[{name}]{tag}", N, float(np.mean(vals)), "eps_l2",
                               baseline=None if name == "notebook" else ref, higher_is_better=False))
        if len(vals) > 1:
            out.append(BenchRecord(SUITE, f"eps_l2_equal_path_std[{name}]{tag}", N, float(np.std(vals, ddof=1)),
                                   "eps_l2"))
    return out


def _gp_records(quick: bool) -> list[BenchRecord]:
    from ..diffusion.spectral import SpectralBasis
    from ..estimation.gp import HeatKernelGP
    from ..geometry import shapes

    n_pts = 3000 if quick else 6000
    pc = shapes.hemisphere(n_pts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        basis = SpectralBasis(laplacian(pc), 100 if quick else 200)
    rng = np.random.default_rng(0)
    truth = np.sin(40 * np.asarray(pc.points)[:, 0]) * 5 + 35
    idx0 = rng.integers(0, n_pts, 500)
    idx1 = rng.integers(0, n_pts, 50)
    y0 = truth[idx0] + rng.normal(0, 0.5, 500)
    y1 = truth[idx1] + rng.normal(0, 0.5, 50)
    out = []
    reps = 3 if quick else 5
    for form in ("table", "lowrank"):
        gp = HeatKernelGP(basis, form=form, noise_variance=0.25, table_max_points=10**9)
        times = []
        for _ in range(reps):
            gp.reset()
            gp.add(idx0, y0)
            t0 = time.perf_counter()
            gp.add(idx1, y1)
            gp.predict()
            times.append(time.perf_counter() - t0)
        t_inc = float(np.median(times))
        dense = []
        for _ in range(reps):
            t0 = time.perf_counter()
            gp.dense_posterior()
            dense.append(time.perf_counter() - t0)
        out.append(BenchRecord(SUITE, f"gp_batch_update_50_onto_500[{form}, {basis.k} eigs]", n_pts, t_inc, "s",
                               baseline=float(np.median(dense))))
    return out


def _blas_limits():
    """``(context, threads)``: one BLAS/OpenMP thread through threadpoolctl when installed."""
    from contextlib import nullcontext

    try:
        from threadpoolctl import threadpool_info, threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl ships with the test and sweep extras
        return nullcontext(), lambda: -1
    return threadpool_limits(limits=1), lambda: max((d.get("num_threads", 1) for d in threadpool_info()), default=1)


def run(quick: bool = False, data_dir: Path | None = None) -> list[BenchRecord]:
    records: list[BenchRecord] = []
    n_eigs = 200
    limits, threads = _blas_limits()
    with limits:
        n_thr = threads()
        blas = f"blas={n_thr}" if n_thr > 0 else "blas=unpinned"
        for name, pc, q in _clouds(data_dir, quick):
            records += _hedac_records(name, pc, q, n_eigs if not quick else 100, quick, blas)
        if data_dir is not None and (Path(data_dir) / "plate_shapes.ply").exists():
            records += _notebook_records(Path(data_dir) / "plate_shapes.ply", quick, blas)
        records += _gp_records(quick)
    records.append(BenchRecord(SUITE, "blas_threads", 0, float(n_thr), "threads"))
    return records
