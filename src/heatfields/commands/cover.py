"""``heatfields cover --cloud FILE [--steps N] [--out DIR]``: tactile ergodic coverage (PC-HEDAC, Ch. 4).

Reads a point cloud (PLY with colours, OBJ, PCD, XYZ, NPY; see ``heatfields.geometry.load``),
takes the coverage target from its red channel (red = 255 marks the target, as in the scans
of ``shared/data``) or from ``--target FILE.npy`` (one value per point), runs the surface
ergodic controller and writes into ``--out``:

* ``view.html``: interactive 3-D view of the cloud coloured by coverage, with the trajectory
  (one self-contained file: plotly.js inlined, no external URL);
* ``metric.png``: the normalised ergodic metric (Eq. 3.14) over time;
* ``coverage.png``: the cloud coloured by coverage, with the target points and the path;
* ``trajectory.npz``: positions, normals, coverage, target, metric;
* ``summary.json``: sizes, parameters, timings, the metric, the share of target points the
  path came within one footprint radius (``sqrt(2) footprint_sigma``, where the footprint has
  fallen to ``exp(-1)``) of, the boundary-guard share of steps, and ``status``:
  ``"ok"``, ``"stalled"`` (the agent made no progress over ``--stall-window`` steps, see
  :func:`heatfields.ergodic.surface.detect_stall`; ``stall_step`` is the first such step) or
  ``"unchecked"`` (fewer steps than the window).

A stalled run is reported on stdout and exits 1 (the outputs are still written).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ._args import input_file, int_range, nonneg_int, pos_float, pos_int
from ._runtime import stem_of

__all__ = ["register", "run_cover", "target_reached", "reach_radius"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cover", help="tactile ergodic coverage (PC-HEDAC) of a point-cloud file -> HTML, PNG, JSON",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--cloud", type=input_file, required=True, help="point-cloud file (red channel = target)")
    p.add_argument("--target", type=input_file, default=None, help="optional .npy target, one value >= 0 per point")
    p.add_argument("--steps", type=pos_int, default=2000, help="control steps (default 2000)")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/cover"),
                   help="parent folder of the run folder, which is named by the --cloud file stem")
    p.add_argument("--eigs", type=int_range(2), default=200,
                   help="eigenpairs of the spectral basis (default 200; at most the number of points - 2)")
    p.add_argument("--beta", type=pos_float, default=None, help="diffusion time / h^2 (default: automatic)")
    p.add_argument("--start-point", "--start", dest="start", type=nonneg_int, default=None,
                   help="start point index (default: nearest the centroid; --start is the "
                        "former name)")
    p.add_argument("--metric-every", type=pos_int, default=10, help="steps between metric samples (default 10)")
    p.add_argument("--viewpoint", default=None,
                   help="camera position 'x,y,z' [m] for a single-view scan (normals then face it; default: the "
                        "file's viewpoint, else the automatic rule, printed)")
    p.add_argument("--source", choices=("residual", "exp"), default="residual",
                   help="coverage source: 'residual' (normalised deficit, does not saturate; default) or "
                        "'exp' (q exp(-p), thesis Eq. 2.27)")
    p.add_argument("--stall-window", type=pos_int, default=200,
                   help="steps without progress that mark the run as stalled (default 200)")
    from ._inputs import add_input_arguments

    add_input_arguments(p)
    p.set_defaults(func=_run, run_folder=stem_of("cloud"), writes_html=True)


def _run(args) -> int:
    from ..errors import TaskFailedError
    from ._fieldio import parse_vector

    s = run_cover(args.cloud, steps=args.steps, out_dir=args.out, target=args.target, n_eigs=args.eigs,
                  beta=args.beta, start=args.start, metric_every=args.metric_every, source=args.source,
                  stall_window=args.stall_window, viewpoint=parse_vector(args.viewpoint, "--viewpoint"),
                  units=args.units, voxel=args.voxel)
    print(f"covered {s['n_points']} points for {s['steps']} steps ({s['steps_per_s']:.0f} steps/s): "
          f"metric {s['metric_initial']:.4g} -> {s['metric_final']:.4g} (min {s['metric_min']:.4g}); "
          f"target reached {100 * s['target_reached']:.1f}%, guard on {100 * s['guard_fraction']:.1f}% of steps")
    if s["status"] == "stalled":  # the outputs stay: the run folder records why it stopped
        raise TaskFailedError(f"STALLED: the agent made no progress over {s['stall_window']} steps (first at step "
                              f"{s['stall_step']}; slowest window {s['min_window_path']:.3g} of full speed)")
    return 0


def run_cover(cloud_path, *, steps: int = 2000, out_dir="heatfields-out/cover", target=None, n_eigs: int = 200,
              beta: float | None = None, start=None, metric_every: int = 10, source: str = "residual",
              stall_window: int = 200, viewpoint=None, units: str = "auto", voxel: float | None = None) -> dict:
    """Run the ``cover`` command's work and return its summary (see the module docstring).

    ``units`` / ``voxel``: see :func:`heatfields.geometry.load` (``--units``, ``--voxel``); a
    ``--target`` map is per file row, so with ``voxel`` each cell takes its representative's
    value."""
    import warnings

    from .._io import save_figure, save_npz, write_json
    from .._validation import check_int
    from ..diffusion.spectral import SpectralBasis
    from ..ergodic.surface import SurfaceErgodicController, validate_target
    from ..errors import FileFormatError, HeatfieldsWarning, InputError
    from ..geometry import target_weights
    from ..operators import laplacian
    from ..viz.figures import pyplot
    from ..viz.html import SceneView, write_viewer

    out = Path(out_dir)
    steps = check_int(steps, "steps", minimum=1)
    metric_every = check_int(metric_every, "metric_every", minimum=1)
    stall_window = check_int(stall_window, "stall_window", minimum=1)
    t0 = time.perf_counter()
    from types import SimpleNamespace

    from .._progress import stage
    from ._fieldio import _printed_warnings, report_normals
    from ._inputs import clamp_int, load_input

    n_eigs = check_int(n_eigs, "eigs", minimum=2)
    with _printed_warnings():
        cloud = load_input(cloud_path, SimpleNamespace(units=units, voxel=voxel), "cover", n_eigs=n_eigs,
                           **({} if viewpoint is None else {"viewpoint": viewpoint}))
    with stage("normals", points=cloud.n_points):
        normals = report_normals(cloud)
    N = cloud.n_points
    if N < 12:
        raise InputError(f"--cloud {cloud_path}: {N} points; coverage needs at least 12 (the agent's neighbourhood "
                         "is 10 points)")
    if target is not None:
        try:
            q = np.load(Path(target), allow_pickle=False)
        except (OSError, ValueError) as exc:
            why = ("it is not a .npy array file (write one with numpy.save)" if "pickle" in str(exc)
                   or Path(target).suffix.lower() != ".npy" else str(exc))
            raise FileFormatError(f"--target {target}: cannot read the target: {why}") from None
        q = np.asarray(q, dtype=np.float64).ravel()
        rows = cloud.file_rows
        if rows is not None and q.size > int(np.max(rows)) and q.size != N:
            q = q[rows]  # one value per file row -> one per kept point
        q = validate_target(q, N, name=f"target {Path(target).name}")
        target_source = str(target)
    else:
        if cloud.colors is None:
            raise InputError(f"{cloud_path} has no colours, so no red target channel; pass --target FILE.npy")
        q = validate_target(target_weights(cloud), N, name="red-channel target")
        target_source = "red channel"
    with _printed_warnings():
        k = clamp_int(n_eigs, "--eigs", maximum=N - 2,
                      why=f"the cloud has {N} points and a spectral basis at most N - 2 eigenpairs")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", HeatfieldsWarning)
        t1 = time.perf_counter()
        with stage("laplacian and eigenpairs", n=N, k=k):
            basis = SpectralBasis(laplacian(cloud), k)
        t_basis = time.perf_counter() - t1
    notes = [str(w.message) for w in caught]
    for w in caught:  # shown and recorded by the command line too
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if k < n_eigs:
        notes.insert(0, f"--eigs {n_eigs} clamped to {k} (the cloud has {N} points)")
    if start is not None:  # --start-point is a file row, like every point index on the command line
        start = int(cloud.rows_to_indices(np.asarray([check_int(start, "--start-point", minimum=0)]),
                                          "--start-point")[0])
    ctrl = SurfaceErgodicController(cloud, q, basis=basis, beta=beta, start=start, source=source)
    m0 = ctrl.metric()
    with stage("coverage control", steps=steps):
        run = ctrl.run(steps, metric_every=metric_every, stall_window=stall_window)
    t_run = run.wall_time
    out.mkdir(parents=True, exist_ok=True)
    times = np.r_[0.0, run.metric_steps * ctrl.dt]
    metric = np.r_[m0, run.metric]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(times, metric, color="#1f77b4")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normalised ergodicity (Eq. 3.14)")
    ax.set_title(f"PC-HEDAC on {Path(cloud_path).name} ({N} points)")
    ax.grid(alpha=0.3)
    save_figure(fig, out / "metric.png")
    cov = ctrl.coverage
    view = SceneView(
        name=f"{Path(cloud_path).name}: coverage (colour) and trajectory",
        points=np.asarray(cloud.points), color=np.log1p(cov), color_label="log(1 + coverage)",
        trajectories=[("agent", run.positions)],
        info={"points": N, "steps": steps, "target": target_source, "metric start": round(m0, 5),
              "metric end": round(float(metric[-1]), 5), "colour": "log(1 + coverage)"},
        max_points=max(N, 1),
    )
    write_viewer(out / "view.html", [view], title="heatfields cover")
    from ..viz.figures import field_figure

    target_pts = cloud.points[q > 0][:: max(1, int(np.sum(q > 0)) // 300)]
    fig = field_figure(cloud.points, color=np.log1p(cov), keypoints=target_pts,
                       trajectories=[("agent", run.positions)], keypoint_label="target",
                       title=f"{Path(cloud_path).name}: coverage log(1 + c) (colour), target (blue), path")
    save_figure(fig, out / "coverage.png")
    save_npz(out / "trajectory.npz", positions=run.positions, normals=run.normals, coverage=cov, target=q,
             metric_time=times, metric=metric)
    summary = {
        "cloud": str(cloud_path), "n_points": N, "h": cloud.h, "voxel_m": voxel, "units": units,
        "n_eigs_asked": n_eigs, "target_source": target_source,
        "target_points": int(np.count_nonzero(q > 0)), "steps": steps, "dt": ctrl.dt,
        "n_eigs": basis.k, "beta": ctrl.beta, "tau": ctrl.tau, "footprint_sigma": ctrl.footprint_sigma,
        "footprint_neighbors": ctrl.footprint_neighbors, "n_neighbors": ctrl.agent.K,
        "max_speed": ctrl.agent.max_speed, "metric_initial": m0, "metric_final": float(metric[-1]),
        "metric_min": float(metric.min()), "guard_activations": run.guard_count,
        "guard_fraction": run.guard_count / steps, "source": source,
        "target_reached": target_reached(cloud.points, q, run.positions, reach_radius(ctrl)),
        "reach_radius": reach_radius(ctrl),
        "status": {True: "stalled", False: "ok", None: "unchecked"}[run.stalled], "stalled": bool(run.stalled),
        "stall_step": run.stall_step,
        "stall_window": stall_window,
        "min_window_path": None if np.isnan(run.min_window_path) else run.min_window_path,
        "basis_time_s": t_basis, "run_time_s": t_run, "steps_per_s": steps / max(t_run, 1e-12),
        "total_time_s": time.perf_counter() - t0, "warnings": notes,
        "normals": {k: v for k, v in normals.items() if k != "pieces"},
        "files": ["view.html", "metric.png", "coverage.png", "trajectory.npz", "summary.json"],
    }
    write_json(out / "summary.json", summary)
    return summary


def target_reached(points, target, positions, radius: float) -> float:
    """Share of the target points (``target > 0``) within ``radius`` [m] of some path position."""
    from ..spatial import KDTree

    T = np.asarray(points)[np.asarray(target) > 0]
    if T.shape[0] == 0 or len(positions) == 0:
        return 0.0
    d, _ = KDTree(np.asarray(positions, dtype=np.float64)).query(T, k=1)
    return float(np.mean(np.ravel(d) <= radius))


def reach_radius(ctrl) -> float:
    """The footprint radius [m] of the reach figure: ``sqrt(2) footprint_sigma``, where the
    Gaussian footprint has fallen to ``exp(-1)``."""
    return float(np.sqrt(2.0) * ctrl.footprint_sigma)
