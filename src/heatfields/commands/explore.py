"""``heatfields explore --phantom hemisphere|dimple``: simulated tactile palpation with a heat-kernel GP.

Builds the procedural phantom (Sec. 4.4.2: a hemisphere with three spherical inclusions, or
the Gaussian-dimple plate with a flat stiff inclusion, a spherical one and a small U-shaped
lesion), probes it with noise along the trajectory of an ergodic controller, updates the GP in
batches and retargets the controller with the expected information density (Eq. 4.31) until
the RMSE threshold, the time budget or the ergodic-metric plateau stops it. Writes into
``--out``: ``view.html`` (ground truth and estimate on the cloud, trajectory), ``progress.png``
(RMSE and metric over time), ``maps.png`` (truth, estimate, posterior std), ``result.npz`` and
``summary.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

__all__ = ["register", "run_explore"]

# heatfields.estimation.explore.METHODS, spelled out so that register() imports no numerics
# (tests/test_package.py checks that the two agree)
METHODS = ("hedac", "smc_poly", "smc_exp", "uv_smc", "bo")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("explore", help="simulated tactile exploration of a stiffness phantom (GP + ergodic control)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--phantom", choices=["hemisphere", "dimple"], default="dimple", help="phantom (default dimple)")
    p.add_argument("--method", choices=list(METHODS), default="hedac", help="controller (default hedac)")
    p.add_argument("--alpha", type=float, default=0.6, help="exploitation weight of Eq. 4.31 (default 0.6)")
    p.add_argument("--points", type=int, default=1500, help="phantom cloud size (default 1500)")
    p.add_argument("--eigs", type=int, default=300, help="eigenpairs (default 300)")
    p.add_argument("--lengthscale", type=float, default=None,
                   help="GP lengthscale [m] (default 0.005 of Table A.2 when the basis resolves it, else 0.01)")
    p.add_argument("--noise", type=float, default=1.0, help="measurement noise std [kPa] (default 1)")
    p.add_argument("--max-time", type=float, default=400.0, help="time budget [s] (default 400)")
    p.add_argument("--rmse", type=float, default=2.0, help="RMSE stopping threshold [kPa] (default 2)")
    p.add_argument("--interval", type=int, default=50, help="samples per GP update (default 50)")
    p.add_argument("--stop", default="rmse,time", help="stopping rules, comma-separated from rmse,time,plateau")
    p.add_argument("--seed", type=int, default=0, help="random seed (start point, noise)")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/explore"), help="output folder")
    p.set_defaults(func=_run)


def _run(args) -> int:
    s = run_explore(args.phantom, method=args.method, alpha=args.alpha, n_points=args.points, n_eigs=args.eigs,
                    lengthscale=args.lengthscale, noise_std=args.noise, max_time=args.max_time,
                    rmse_threshold=args.rmse, update_interval=args.interval,
                    stop_rules=tuple(x.strip() for x in args.stop.split(",") if x.strip()), seed=args.seed,
                    out_dir=args.out)
    print(f"{s['phantom']} / {s['method']}: stopped by {s['stop_reason']} at {s['t_stop']:.0f} s, "
          f"RMSE {s['final_rmse']:.2f} kPa (vs raw map {s['final_rmse_truth']:.2f}), {s['n_samples']} samples; "
          f"wrote {args.out}")
    return 0


def run_explore(phantom: str = "dimple", *, method: str = "hedac", alpha: float = 0.6, n_points: int = 1500,
                n_eigs: int = 300, lengthscale: float | None = None, noise_std: float = 1.0, max_time: float = 400.0,
                rmse_threshold: float = 2.0, update_interval: int = 50, stop_rules=("rmse", "time"), seed: int = 0,
                out_dir="heatfields-out/explore", dt: float = 0.1) -> dict:
    """Run the ``explore`` command's work and return its summary (see the module docstring)."""
    import time

    from .._io import save_figure, save_npz, write_json
    from .._validation import check_int
    from ..estimation.explore import ExplorationConfig, explore
    from ..estimation.gp import HeatKernelGP
    from ..experiments.tactile import phantom_setup
    from ..viz.figures import pyplot
    from ..viz.html import SceneView, write_viewer

    t0 = time.perf_counter()
    kind = "gaussian_dimple" if phantom in ("dimple", "gaussian_dimple") else phantom
    cloud, truth, basis = phantom_setup(kind, check_int(n_points, "points", minimum=50),
                                        check_int(n_eigs, "eigs", minimum=2))
    if lengthscale is None:
        # Table A.2's 5 mm when the truncated kernel resolves it (highest mode weight < 1e-3), else 1 cm
        w = np.exp(-0.5 * 0.005**2 * float(basis.eigenvalues[-1]))
        lengthscale = 0.005 if w < 1e-3 else 0.01
    cfg = ExplorationConfig(method=method, alpha=alpha, lengthscale=lengthscale, noise_std=noise_std,
                            max_time=max_time, rmse_threshold=rmse_threshold, update_interval=update_interval,
                            stop_rules=tuple(stop_rules), n_eigs=basis.k, dt=dt)
    res = explore(cloud, truth, cfg, basis=basis, rng=seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(res.times, res.rmse, label="vs asymptotic reconstruction")
    ax[0].plot(res.times, res.rmse_truth, label="vs raw phantom map", ls="--")
    ax[0].axhline(rmse_threshold, color="k", lw=0.8, ls=":")
    ax[0].set_xlabel("time [s]")
    ax[0].set_ylabel("RMSE [kPa]")
    ax[0].legend()
    ax[1].plot(res.times, res.metric)
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("ergodic metric (Eq. 3.14)")
    for a in ax:
        a.grid(alpha=0.3)
    save_figure(fig, out / "progress.png")
    P = np.asarray(cloud.points)
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for a, (vals, title) in zip(ax, [(truth, "ground truth [kPa]"), (res.estimate, "GP mean [kPa]"),
                                     (np.sqrt(res.variance), "GP std [kPa]")]):
        sc = a.scatter(P[:, 0], P[:, 1], c=vals, s=6, cmap="viridis",
                       vmin=None if "std" in title else truth.min(), vmax=None if "std" in title else truth.max())
        fig.colorbar(sc, ax=a, shrink=0.8)
        a.set_title(title)
        a.set_aspect("equal")
    ax[1].plot(res.trajectory[:, 0], res.trajectory[:, 1], "r-", lw=0.4)
    save_figure(fig, out / "maps.png")
    views = [SceneView(name="ground truth stiffness [kPa]", points=P, color=truth),
             SceneView(name="GP estimate [kPa] and trajectory", points=P, color=res.estimate,
                       trajectories=[("agent", res.trajectory[:: max(1, res.trajectory.shape[0] // 4000)])],
                       info=res.summary())]
    write_viewer(out / "view.html", views, title=f"heatfields explore: {kind}")
    save_npz(out / "result.npz", times=res.times, rmse=res.rmse, rmse_truth=res.rmse_truth, metric=res.metric,
             estimate=res.estimate, variance=res.variance, truth=truth, trajectory=res.trajectory, samples=res.samples)
    gp_trunc = HeatKernelGP(basis, lengthscale=lengthscale, form="lowrank").truncation
    summary = {"phantom": kind, "method": method, "alpha": alpha, "n_points": cloud.n_points, "n_eigs": basis.k,
               "lengthscale": lengthscale, "kernel_truncation": gp_trunc, "noise_std": noise_std, **res.summary(),
               "wall_time_s": time.perf_counter() - t0,
               "files": ["view.html", "progress.png", "maps.png", "result.npz", "summary.json"]}
    write_json(out / "summary.json", summary)
    return summary
