"""``heatfields explore --phantom hemisphere|dimple`` or ``--cloud FILE --stiffness MAP``: simulated tactile palpation with a heat-kernel GP.

``--cloud FILE`` explores a scan of your own (any format of ``heatfields.geometry.load``) with a
stiffness map given either as a ``.npy`` file of ``N`` values [kPa] (``--stiffness map.npy``)
or as a colour channel of the cloud (``--stiffness red|green|blue``, the channel's 0-1 value
mapped linearly onto ``--stiffness-range LO,HI`` [kPa]). Progress goes to stderr while the
basis is built and while exploring.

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
import math
from pathlib import Path

import numpy as np

from ._args import input_file, int_range, nonneg_float, nonneg_int, pos_float, pos_int, probability
from ._runtime import safe_name

__all__ = ["register", "run_explore"]

# heatfields.estimation.explore.METHODS, spelled out so that register() imports no numerics
# (tests/test_package.py checks that the two agree)
METHODS = ("hedac", "smc_poly", "smc_exp", "uv_smc", "bo")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("explore", help="simulated tactile exploration of a stiffness phantom (GP + ergodic control)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--phantom", choices=["hemisphere", "dimple"], default="dimple", help="phantom (default dimple)")
    p.add_argument("--cloud", type=input_file, default=None, help="explore this point-cloud file instead of a phantom")
    p.add_argument("--stiffness", default=None,
                   help="with --cloud: a .npy of N stiffness values [kPa], or a colour channel red|green|blue")
    p.add_argument("--stiffness-range", default=None,
                   help="with a colour channel: LO,HI [kPa] that channel values 0 and 1 map to")
    p.add_argument("--gp-kernel", choices=["auto", "full", "truncated"], default="auto",
                   help="GP kernel: all eigenpairs (full, O(N^3) once) or --eigs of them; auto: full up to 4000 points")
    p.add_argument("--method", choices=list(METHODS), default="hedac", help="controller (default hedac)")
    p.add_argument("--alpha", type=probability, default=0.6, help="exploitation weight of Eq. 4.31, 0..1 (default 0.6)")
    p.add_argument("--points", type=int_range(50), default=1500, help="phantom cloud size (default 1500)")
    p.add_argument("--eigs", type=int_range(2), default=300, help="eigenpairs (default 300)")
    p.add_argument("--lengthscale", type=pos_float, default=None,
                   help="GP lengthscale [m] (default 0.005 of Table A.2 when the basis resolves it, else 0.01)")
    p.add_argument("--noise", type=pos_float, default=1.0, help="measurement noise std [kPa] (default 1)")
    p.add_argument("--max-time", type=pos_float, default=400.0, help="time budget [s] (default 400)")
    p.add_argument("--rmse", type=nonneg_float, default=2.0, help="RMSE stopping threshold [kPa] (default 2)")
    p.add_argument("--interval", type=pos_int, default=50, help="samples per GP update (default 50)")
    p.add_argument("--stop", type=_stop_rules, default="rmse,time",
                   help="stopping rules, comma-separated from rmse,time,plateau")
    p.add_argument("--seed", type=nonneg_int, default=0, help="random seed (start point, noise)")
    p.add_argument("--out", type=Path, default=Path("heatfields-out/explore"),
                   help="parent folder of the run folder, named by the --cloud file stem or the phantom")
    from ._inputs import add_input_arguments

    add_input_arguments(p)
    p.set_defaults(func=_run, run_folder=_run_name, writes_html=True)


def _run_name(args) -> str:
    return safe_name(Path(args.cloud).stem) if args.cloud is not None else safe_name(args.phantom)


def _stop_rules(text: str) -> str:
    rules = [x.strip() for x in str(text).split(",") if x.strip()]
    bad = [r for r in rules if r not in ("rmse", "time", "plateau")]
    if not rules or bad:
        raise argparse.ArgumentTypeError(f"expected comma-separated rules from rmse,time,plateau, got {text!r}")
    return ",".join(rules)



def _run(args) -> int:
    # the options both sources share (phantom or the user's cloud)
    common = dict(method=args.method, alpha=args.alpha, n_eigs=args.eigs, lengthscale=args.lengthscale,
                  noise_std=args.noise, max_time=args.max_time, rmse_threshold=args.rmse,
                  update_interval=args.interval,
                  stop_rules=tuple(x.strip() for x in args.stop.split(",") if x.strip()), seed=args.seed,
                  out_dir=args.out, gp_kernel=args.gp_kernel)
    if args.cloud is not None:
        s = run_explore_cloud(args.cloud, args.stiffness, stiffness_range=args.stiffness_range, units=args.units,
                              voxel=args.voxel, **common)
        print(f"{s['cloud']} / {s['method']}: stopped by {s['stop_reason']} at {s['t_stop']:.0f} s, "
              f"RMSE {s['final_rmse']:.2f} (vs the map {s['final_rmse_truth']:.2f}), {s['n_samples']} samples")
        return 0
    if args.stiffness is not None or args.stiffness_range is not None:
        from ..errors import InputError

        raise InputError("--stiffness and --stiffness-range need --cloud FILE")
    s = run_explore(args.phantom, n_points=args.points, **common)
    print(f"{s['phantom']} / {s['method']}: stopped by {s['stop_reason']} at {s['t_stop']:.0f} s, "
          f"RMSE {s['final_rmse']:.2f} kPa (vs raw map {s['final_rmse_truth']:.2f}), {s['n_samples']} samples")
    return 0


def run_explore(phantom: str = "dimple", *, method: str = "hedac", alpha: float = 0.6, n_points: int = 1500,
                n_eigs: int = 300, lengthscale: float | None = None, noise_std: float = 1.0, max_time: float = 400.0,
                rmse_threshold: float = 2.0, update_interval: int = 50, stop_rules=("rmse", "time"), seed: int = 0,
                out_dir="heatfields-out/explore", dt: float = 0.1, gp_kernel: str = "auto") -> dict:
    """Run the ``explore`` command's work and return its summary (see the module docstring)."""
    from .._validation import check_int
    from ..experiments.tactile import phantom_setup

    kind = "gaussian_dimple" if phantom in ("dimple", "gaussian_dimple") else phantom
    _say(f"building the {kind} phantom and its Laplacian basis ({n_points} points, {n_eigs} eigenpairs)")
    cloud, truth, basis = phantom_setup(kind, check_int(n_points, "points", minimum=50),
                                        check_int(n_eigs, "eigs", minimum=2))
    return _explore_and_write(cloud, truth, basis, {"phantom": kind}, kind, method=method, alpha=alpha,
                              lengthscale=lengthscale, noise_std=noise_std, max_time=max_time,
                              rmse_threshold=rmse_threshold, update_interval=update_interval, stop_rules=stop_rules,
                              seed=seed, out_dir=out_dir, dt=dt, gp_kernel=gp_kernel)


def _say(msg: str) -> None:
    from .._progress import note

    note(f"[explore] {msg}")


def stiffness_from_cloud(cloud, stiffness, stiffness_range=None) -> np.ndarray:
    """``(N,)`` stiffness [kPa] of ``cloud`` from a ``.npy`` path / array, or a colour channel
    ("red", "green", "blue") mapped linearly from [0, 1] onto ``stiffness_range = (lo, hi)``."""
    from .._validation import as_finite_array
    from ..errors import InputError

    N = cloud.n_points
    channels = {"red": 0, "green": 1, "blue": 2}
    if isinstance(stiffness, str) and stiffness.lower() in channels:
        if cloud.colors is None:
            raise InputError(f"--stiffness {stiffness}: the cloud file has no colours; give a .npy map instead")
        if stiffness_range is None:
            raise InputError("a colour-channel stiffness needs --stiffness-range LO,HI [kPa] (channel 0 -> LO, 1 -> HI)")
        if isinstance(stiffness_range, str):
            try:
                lo, hi = (float(x) for x in stiffness_range.split(","))
            except ValueError as exc:
                raise InputError(f"--stiffness-range must be LO,HI, got {stiffness_range!r}") from exc
        else:
            lo, hi = (float(x) for x in stiffness_range)
        if not hi > lo:
            raise InputError(f"--stiffness-range needs HI > LO, got {lo}, {hi}")
        c = np.asarray(cloud.colors, dtype=float)[:, channels[stiffness.lower()]]
        return lo + (hi - lo) * np.clip(c, 0.0, 1.0)
    if stiffness is None:
        raise InputError("--cloud needs --stiffness: a .npy of N values [kPa] or a colour channel red|green|blue")
    if isinstance(stiffness, (str, Path)):
        path = Path(stiffness)
        if path.suffix != ".npy":
            raise InputError(f"--stiffness must be a .npy file or red|green|blue, got {str(stiffness)!r}")
        if not path.exists():
            raise InputError(f"stiffness map {path} does not exist")
        stiffness = np.load(path)
    q = as_finite_array(stiffness, "stiffness").ravel()
    rows = getattr(cloud, "file_rows", None)
    if rows is not None and q.size != N and q.size > int(np.max(rows)):
        q = q[rows]  # one value per file row -> one per kept point (dropped rows, voxel cells)
    if q.size != N:
        raise InputError(f"the stiffness map has {q.size} values but the cloud {N} points (one per point, same order)")
    return q


def run_explore_cloud(cloud_path, stiffness, *, stiffness_range=None, method: str = "hedac", alpha: float = 0.6,
                      n_eigs: int = 300, lengthscale: float | None = None, noise_std: float = 1.0,
                      max_time: float = 400.0, rmse_threshold: float = 2.0, update_interval: int = 50,
                      stop_rules=("rmse", "time"), seed: int = 0, out_dir="heatfields-out/explore", dt: float = 0.1,
                      gp_kernel: str = "auto", units: str = "auto", voxel: float | None = None) -> dict:
    """``explore --cloud FILE --stiffness MAP``: the same simulated palpation on a user's scan
    (``units`` / ``voxel``: see :func:`heatfields.geometry.load`; a ``.npy`` map is per file row)."""
    import warnings
    from types import SimpleNamespace

    from .._validation import check_int
    from ..diffusion.spectral import SpectralBasis
    from ..operators import laplacian
    from ._fieldio import _printed_warnings, report_normals
    from ._inputs import clamp_int, load_input

    path = Path(cloud_path)
    _say(f"reading {path}")
    n_eigs = check_int(n_eigs, "eigs", minimum=2)
    with _printed_warnings():
        cloud = load_input(path, SimpleNamespace(units=units, voxel=voxel), "explore", n_eigs=n_eigs)
    report_normals(cloud)  # prints which rule oriented the normals (and the warning if it guessed)
    truth = stiffness_from_cloud(cloud, stiffness, stiffness_range)
    with _printed_warnings():
        k = clamp_int(n_eigs, "--eigs", maximum=cloud.n_points - 2,
                      why=f"the cloud has {cloud.n_points} points and a spectral basis at most N - 2 eigenpairs")
    _say(f"building the Laplacian basis ({cloud.n_points} points, {k} eigenpairs)")
    from ..errors import HeatfieldsWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        warnings.simplefilter("always", HeatfieldsWarning)  # ours are shown (and recorded in run.json)
        basis = SpectralBasis(laplacian(cloud), k)
    return _explore_and_write(cloud, truth, basis, {"cloud": str(path)}, path.name, method=method, alpha=alpha,
                              lengthscale=lengthscale, noise_std=noise_std, max_time=max_time,
                              rmse_threshold=rmse_threshold, update_interval=update_interval, stop_rules=stop_rules,
                              seed=seed, out_dir=out_dir, dt=dt, gp_kernel=gp_kernel)


def _explore_and_write(cloud, truth, basis, head: dict, label: str, *, method, alpha, lengthscale, noise_std, max_time,
                       rmse_threshold, update_interval, stop_rules, seed, out_dir, dt, gp_kernel) -> dict:
    import time

    from .._io import save_figure, save_npz, write_json
    from ..errors import InputError
    from ..estimation.explore import ExplorationConfig, explore
    from ..estimation.gp import DenseBasis, HeatKernelGP
    from ..operators import laplacian
    from ..viz.figures import pyplot
    from ..viz.html import SceneView, write_viewer

    t0 = time.perf_counter()
    if gp_kernel not in ("auto", "full", "truncated"):
        raise InputError(f"gp_kernel must be 'auto', 'full' or 'truncated', got {gp_kernel!r}")
    kern = ("full" if cloud.n_points <= 4000 else "truncated") if gp_kernel == "auto" else gp_kernel
    if lengthscale is None:
        if kern == "full":  # Table A.2's 5 mm, but at least two point spacings
            lengthscale = max(0.005, 2.0 * float(cloud.h))
        else:  # 5 mm when the truncated kernel resolves it (highest mode weight < 1e-3), else 1 cm
            w = np.exp(-0.5 * 0.005**2 * float(basis.eigenvalues[-1]))
            lengthscale = 0.005 if w < 1e-3 else 0.01
    dense = None
    if kern == "full":
        _say(f"building the full heat-kernel GP basis ({cloud.n_points} eigenpairs, dense)")
        dense = DenseBasis(laplacian(cloud))
    cfg = ExplorationConfig(method=method, alpha=alpha, lengthscale=lengthscale, noise_std=noise_std,
                            max_time=max_time, rmse_threshold=rmse_threshold, update_interval=update_interval,
                            stop_rules=tuple(stop_rules), n_eigs=basis.k, dt=dt, gp_kernel=kern)
    marks = {"next": 0.1}

    def report(t, err):
        if t >= marks["next"] * max_time - 1e-9:
            _say(f"t = {t:.0f} / {max_time:.0f} s, RMSE {err:.2f}")
            marks["next"] = math.floor(t / max_time * 10 + 1) / 10

    _say(f"exploring ({method}, alpha {alpha}, up to {max_time:.0f} s)")
    res = explore(cloud, truth, cfg, basis=basis, rng=seed, gp_basis=dense, on_update=report)
    _say(f"stopped by {res.stop_reason} at {res.t_stop:.0f} s")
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
    views = [SceneView(name="ground truth stiffness [kPa]", points=P, color=truth, color_label="stiffness [kPa]"),
             SceneView(name="GP estimate [kPa] and trajectory", points=P, color=res.estimate,
                       color_label="GP mean [kPa]",
                       trajectories=[("agent", res.trajectory[:: max(1, res.trajectory.shape[0] // 4000)])],
                       info=res.summary())]
    write_viewer(out / "view.html", views, title=f"heatfields explore: {label}")
    save_npz(out / "result.npz", times=res.times, rmse=res.rmse, rmse_truth=res.rmse_truth, metric=res.metric,
             estimate=res.estimate, variance=res.variance, truth=truth, trajectory=res.trajectory, samples=res.samples)
    gp_trunc = HeatKernelGP(basis, lengthscale=lengthscale, form="lowrank").truncation
    summary = {**head, "method": method, "alpha": alpha, "n_points": cloud.n_points, "n_eigs": basis.k,
               "lengthscale": lengthscale, "gp_kernel": kern, "kernel_truncation": gp_trunc if kern == "truncated" else 0.0, "noise_std": noise_std, **res.summary(),
               "wall_time_s": time.perf_counter() - t0,
               "files": ["view.html", "progress.png", "maps.png", "result.npz", "summary.json"]}
    write_json(out / "summary.json", summary)
    return summary
