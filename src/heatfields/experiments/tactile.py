"""Tactile exploration experiments of Ch. 4 (simulated palpation of the Gaussian-dimple phantom).

* ``table4.1``: effect of the exploration coefficient ``alpha`` (Eq. 4.31) on the ergodic
  metric, the reconstruction RMSE and the convergence time; each run stops when the RMSE falls
  below 2 kPa or after 400 s (Table 4.1).
* ``fig4.5``: effect of the GP update interval (samples per batch) on the ergodic metric and
  the RMSE at the end of a fixed exploration time (Fig. 4.5, boxplots).
* ``fig4.6``: PC-HEDAC against local BO (same GP and batch size) and the SMC baselines
  (Laplacian eigenbasis with polynomial and exponential weights, PCA UV map), RMSE over time
  (Fig. 4.6).

Scales. ``--quick`` (CI): a coarse phantom cloud (800 points, 150 eigenpairs, GP lengthscale
1 cm so that the truncated kernel is resolved, control period 0.2 s) and a few runs per
setting. Full: 3000 points, 500 eigenpairs, the thesis' lengthscale 5 mm (Table A.2), 0.1 s,
and 50 runs per setting. Everything else follows the thesis: update interval 50, time budget
400 s, RMSE threshold 2 kPa, prior mean ``1.1 k_min``. The RMSE is measured against the
asymptotic reconstruction (see :mod:`heatfields.estimation.explore`); the RMSE against the raw
phantom map is reported beside it. Runs are cached one JSON file each, so a sweep resumes.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from ..operators import laplacian
from . import RunContext

if TYPE_CHECKING:
    from ..diffusion.spectral import SpectralBasis
    from ..geometry.pointcloud import PointCloud

__all__ = ["EXPERIMENTS", "phantom_setup"]

_SETUP_CACHE: dict[tuple[str, int, int], tuple[PointCloud, np.ndarray, SpectralBasis]] = {}
_DENSE_CACHE: dict = {}


def gp_basis(kind: str = "gaussian_dimple", n_points: int = 800, n_eigs: int = 150):
    """The full-kernel :class:`~heatfields.estimation.gp.DenseBasis` of :func:`phantom_setup`'s
    cloud (cached per process; ``O(N^3)`` once)."""
    from ..estimation.gp import DenseBasis

    key = (kind, n_points)
    if key not in _DENSE_CACHE:
        cloud = phantom_setup(kind, n_points, n_eigs)[0]
        _DENSE_CACHE[key] = DenseBasis(laplacian(cloud))
    return _DENSE_CACHE[key]


def _finite(v) -> float:
    """``float(v)``, NaN for None (JSON null)."""
    return float("nan") if v is None else float(v)


def _ci(x, level: float = 0.95) -> tuple[float, float, float, float]:
    """``(mean, std, ci_low, ci_high)``: Student-t interval of the mean (``n - 1`` dof)."""
    from scipy.stats import t

    a = np.array([_finite(v) for v in x], dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return (float("nan"),) * 4
    m = float(a.mean())
    if a.size < 2:
        return m, 0.0, float("nan"), float("nan")
    sd = float(a.std(ddof=1))
    h = float(t.ppf(0.5 + level / 2, a.size - 1)) * sd / math.sqrt(a.size)
    return m, sd, m - h, m + h


def _scale(quick: bool) -> dict:
    if quick:
        return dict(n_points=800, n_eigs=150, lengthscale=0.01, dt=0.2, runs=4)
    return dict(n_points=3000, n_eigs=500, lengthscale=0.005, dt=0.1, runs=30)


def phantom_setup(kind: str = "gaussian_dimple", n_points: int = 800,
                  n_eigs: int = 150) -> tuple[PointCloud, np.ndarray, SpectralBasis]:
    """``(cloud, truth [kPa], basis)`` of a phantom (cached per process)."""
    from ..diffusion.spectral import SpectralBasis
    from ..geometry import shapes

    key = (kind, n_points, n_eigs)
    if key not in _SETUP_CACHE:
        if kind in ("gaussian_dimple", "dimple"):
            cloud = shapes.gaussian_dimple(n_points, rng=0, flip_normals=True)
        elif kind in ("hemisphere", "hemi"):
            cloud = shapes.hemisphere(n_points, rng=0)
        else:
            from ..errors import InputError

            raise InputError(f"unknown phantom {kind!r}; choose 'hemisphere' or 'dimple'")
        truth = shapes.phantom_stiffness(cloud)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            basis = SpectralBasis(laplacian(cloud), min(n_eigs, cloud.n_points - 2))
        _SETUP_CACHE[key] = (cloud, truth, basis)
    return _SETUP_CACHE[key]


def _config(sc: dict, **kw):
    from ..estimation.explore import ExplorationConfig

    base = dict(dt=sc["dt"], lengthscale=sc["lengthscale"], n_eigs=sc["n_eigs"], noise_std=1.0)
    base.update(kw)
    return ExplorationConfig(**base)


def _reference(cfg, cloud, truth, basis, dense=None):
    """The asymptotic reconstruction of the GP ``cfg`` selects (full kernel: ``dense``)."""
    from ..estimation.explore import asymptotic_reference
    from ..estimation.gp import HeatKernelGP

    full = cfg.gp_kernel == "full"
    gp = HeatKernelGP(dense if full else basis, lengthscale=cfg.lengthscale, signal_variance=cfg.signal_variance,
                      noise_variance=cfg.noise_std**2, prior_mean=cfg.prior_mean, mean_offset=cfg.mean_offset,
                      form="table" if full else "lowrank", table_max_points=cloud.n_points)
    return asymptotic_reference(gp, truth)


def _one(ctx: RunContext, key: str, cfg, setup, seed_keys, ref, dense=None, maps: bool = False):
    from ..estimation.explore import explore

    cloud, truth, basis = setup

    def work():
        r = explore(cloud, truth, cfg, basis=basis, rng=ctx.rng(*seed_keys), reference=ref, gp_basis=dense,
                    record_maps=maps)
        out = {**r.summary(), "times": r.times, "rmse": r.rmse, "rmse_truth": r.rmse_truth, "metric": r.metric,
               "metric_rel": r.metric_rel}
        if maps:
            out["final_map"] = r.estimate
            i = int(np.searchsorted(r.times, r.plateau_time - 1e-9)) if np.isfinite(r.plateau_time) else r.times.size - 1
            out["stop_map"] = r.maps[min(i, r.times.size - 1)]
        return out

    return ctx.cached(key, work)


def _mean_std(x) -> tuple[float, float]:
    a = np.asarray(x, dtype=float)
    return float(np.mean(a)), float(np.std(a))


def _progress(ctx: RunContext, items, desc: str):
    from .._progress import progress

    return progress(items, desc=desc, enabled=ctx.progress)


# ------------------------------------------------------------------------------ table 4.1
def _thesis41() -> dict:
    return {a: (e, r, t) for a, e, r, t in _THESIS_41}


#: coverage policies of ``table4.1`` (option ``policy``): the library default, and the
#: authors' notebook formulation (normalised residual source, coverage kept across updates)
_TABLE41_POLICIES = {"decay": {}, "residual_keep": {"source": "residual", "coverage_policy": "keep"}}


def table41(ctx: RunContext) -> dict:
    """Table 4.1: alpha sweep (ergodic metric, RMSE, convergence time, share of samples on the
    inclusions), stop at RMSE < 2 kPa or 400 s; mean, std and 95% CI beside the thesis.

    Options: ``runs`` (per alpha; default 4 quick, 30 full), ``policy`` ("decay", the
    library default, or "residual_keep", the notebook's source with coverage kept) and
    ``alphas`` (a subset of the nine; each alpha keeps its own seeds)."""
    from ..viz.figures import pyplot

    sc = _scale(ctx.quick)
    runs = ctx.int_option("runs", sc["runs"], minimum=2)  # CIs need two runs
    policy = str(ctx.option("policy", "decay"))
    if policy not in _TABLE41_POLICIES:
        from ..errors import InputError

        raise InputError(f"policy must be one of {sorted(_TABLE41_POLICIES)}, got {policy!r}")
    pkw = _TABLE41_POLICIES[policy]
    suffix = "" if policy == "decay" else f"_{policy}"
    setup = phantom_setup("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    dense = gp_basis("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    alphas = sorted(round(float(a), 1) for a in ctx.option("alphas", [round(0.1 * i, 1) for i in range(9)]))
    if not alphas or alphas[0] != 0.0 or any(a not in TABLE41_ALPHAS for a in alphas):
        from ..errors import InputError

        raise InputError(f"alphas must be a subset of {TABLE41_ALPHAS} that holds 0.0, got {alphas!r}")
    cfg0 = _config(sc)
    ref = _reference(cfg0, *setup, dense)
    rows = []
    th = _thesis41()
    for a in _progress(ctx, alphas, "alpha"):
        ia = TABLE41_ALPHAS.index(a)  # the generator key of this alpha, whichever subset runs
        cfg = _config(sc, alpha=a, **pkw)
        res = [_one(ctx, f"table41v2_a{a:.1f}_r{r}{suffix}", cfg, setup, (41, ia, r), ref, dense) for r in range(runs)]
        row: dict[str, Any] = dict(alpha=a, runs=len(res), converged=float(np.mean([r["stop_reason"] == "rmse" for r in res])))
        for k, name in [("final_metric", "metric_abs"), ("final_metric_rel", "metric"), ("final_rmse", "rmse"),
                        ("t_stop", "time"), ("share_high", "share"), ("final_rmse_truth", "rmse_truth")]:
            m, sd, lo, hi = _ci([r[k] for r in res])
            row.update({f"{name}_mean": m, f"{name}_std": sd, f"{name}_ci_low": lo, f"{name}_ci_high": hi})
        row["thesis_metric"], row["thesis_rmse"], row["thesis_time"] = th[a]
        rows.append(row)
    # "ergodic metric" is the normalised residual |max(qbar - pbar, 0)| / |qbar| (metric_rel, the
    # notebook's eps and the scale of the thesis's 0.09-0.15); the absolute Eq. 3.14 value is in
    # the JSON as metric_abs
    lines = ["| alpha | time [s] (95% CI) | thesis time | RMSE [kPa] | thesis RMSE | ergodic metric (rel.) | thesis metric "
             "| samples on inclusions | converged |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['alpha']:.1f} | {r['time_mean']:.0f} ± {r['time_std']:.0f} ({r['time_ci_low']:.0f}-"
                     f"{r['time_ci_high']:.0f}) | {r['thesis_time']} | {r['rmse_mean']:.2f} ± {r['rmse_std']:.2f} | "
                     f"{r['thesis_rmse']} | {r['metric_mean']:.4f} ± {r['metric_std']:.4f} | {r['thesis_metric']} | "
                     f"{r['share_mean']:.1%} | {r['converged']:.0%} |")
    times = np.array([r["time_mean"] for r in rows])
    best = int(np.argmin(times))
    flat_excluded = bool(rows[0]["time_ci_low"] > rows[best]["time_ci_high"])
    u_shape = bool(0.2 <= alphas[best] <= 0.5 and times[0] / times[best] >= 1.5 and flat_excluded)
    lines.append("")
    lines.append(f"Minimum at alpha {alphas[best]:.1f} ({times[best]:.0f} s); t(alpha=0) / t_min = "
                 f"{times[0] / times[best]:.2f}; the thesis's U-shape (minimum at 0.2-0.5, ratio >= 1.5, CIs "
                 f"excluding a flat curve) is {'reproduced' if u_shape else 'NOT reproduced'} "
                 f"({runs} runs per alpha, {'quick' if ctx.quick else 'full'} scale, policy {policy}).")
    ctx.save_text("table4.1.md", "\n".join(lines) + "\n")
    ctx.save_json("table4.1.json", rows)
    plt = pyplot()
    fig, ax = plt.subplots(1, 4, figsize=(16, 3.6))
    A = np.array([r["alpha"] for r in rows])
    panels = [("time", "convergence time [s]", 2), ("rmse", "RMSE [kPa]", 1), ("metric", "ergodic metric", 0),
              ("share", "samples on inclusions", None)]
    for axi, (k, lab, ti) in zip(ax, panels):
        means = np.array([r[f"{k}_mean"] for r in rows])
        err = np.array([[r[f"{k}_mean"] - r[f"{k}_ci_low"], r[f"{k}_ci_high"] - r[f"{k}_mean"]] for r in rows]).T
        axi.errorbar(A, means, yerr=np.nan_to_num(err), marker="o", capsize=3, label="this library (95% CI)")
        if ti is not None:
            axi.plot(A, [float(str(th[a][ti]).split("±")[0]) for a in alphas], "x--", color="gray", label="thesis")
            axi.legend(fontsize=8)
        axi.set_xlabel("alpha (Eq. 4.31)")
        axi.set_ylabel(lab)
        axi.grid(alpha=0.3)
    fig.suptitle(f"Table 4.1: alpha sweep ({runs} runs each, {'quick' if ctx.quick else 'full'} scale, {policy})")
    ctx.save_figure("table4.1.png", fig)
    return {"runs_per_alpha": runs, "policy": policy, "best_alpha": alphas[best], "best_time_s": float(times[best]),
            "time_alpha0_s": float(times[0]), f"time_alpha{alphas[-1]}_s": float(times[-1]),
            "ratio_t0_tmin": float(times[0] / times[best]), "u_shape_reproduced": u_shape,
            "share_alpha0": rows[0]["share_mean"], f"share_alpha{alphas[-1]}": rows[-1]["share_mean"], "rows": rows}


# ------------------------------------------------------------------------------ fig 4.5
def fig45(ctx: RunContext) -> dict:
    """Fig. 4.5: update interval vs ergodic metric and RMSE at the end of a fixed exploration time.

    Options: ``runs`` per interval (default 4 quick, 30 full) and ``policy`` (as for
    ``table4.1``)."""
    from ..viz.figures import pyplot

    sc = _scale(ctx.quick)
    runs = ctx.int_option("runs", sc["runs"], minimum=2)  # CIs need two runs
    policy = str(ctx.option("policy", "decay"))
    if policy not in _TABLE41_POLICIES:
        from ..errors import InputError

        raise InputError(f"policy must be one of {sorted(_TABLE41_POLICIES)}, got {policy!r}")
    suffix = "" if policy == "decay" else f"_{policy}"
    setup = phantom_setup("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    intervals = [10, 50, 200] if ctx.quick else [1, 5, 10, 20, 50, 100, 200]
    t_end = 200.0 if ctx.quick else 300.0
    dense = gp_basis("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    ref = _reference(_config(sc), *setup, dense)
    out = {}
    for ii, ui in enumerate(_progress(ctx, intervals, "interval")):
        steps = ui * sc["dt"]
        cfg = _config(sc, alpha=0.6, update_interval=ui, stop_rules=("time",),
                      max_time=math.ceil(t_end / steps) * steps, **_TABLE41_POLICIES[policy])
        res = [_one(ctx, f"fig45v2_u{ui}_r{r}{suffix}", cfg, setup, (45, ii, r), ref, dense) for r in range(runs)]
        out[ui] = {"metric": [r["final_metric"] for r in res], "rmse": [r["final_rmse"] for r in res],
                   "metric_rel": [r["final_metric_rel"] for r in res]}
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for axi, k, lab in [(ax[0], "metric", "ergodic metric"), (ax[1], "rmse", "RMSE [kPa]")]:
        axi.boxplot([out[u][k] for u in intervals], tick_labels=[str(u) for u in intervals])
        axi.set_xlabel("update interval [samples]")
        axi.set_ylabel(lab)
        axi.grid(alpha=0.3)
    fig.suptitle(f"Fig. 4.5: update interval (alpha 0.6, {t_end:.0f} s, {runs} runs each, {policy})")
    ctx.save_figure("fig4.5.png", fig)
    med = {}
    for u in intervals:
        mm, _, mlo, mhi = _ci(out[u]["metric"])
        rm, _, rlo, rhi = _ci(out[u]["rmse"])
        med[str(u)] = {"metric_median": float(np.median(out[u]["metric"])), "rmse_median": float(np.median(out[u]["rmse"])),
                       "metric_mean": mm, "metric_ci": [mlo, mhi], "rmse_mean": rm, "rmse_ci": [rlo, rhi]}
    ctx.save_json("fig4.5.json", {"intervals": intervals, "t_end": t_end,
                                  "results": {str(u): out[u] for u in intervals}, "medians": med})
    return {"runs_per_interval": runs, "policy": policy, "t_end_s": t_end, "medians": med}


# ------------------------------------------------------------------------------ fig 4.6
_FIG46_ALPHAS = (0.0, 0.2, 0.4, 0.6)


def _time_to(res: dict, thr: float = 2.0) -> float:
    r = np.asarray(res["rmse"])
    return float(np.asarray(res["times"])[np.argmax(r < thr)]) if np.any(r < thr) else float("inf")


def fig46(ctx: RunContext) -> dict:
    """Fig. 4.6: PC-HEDAC vs local BO and SMC baselines (Laplacian poly/exp weights, UV map): RMSE
    over time. Each method's alpha is tuned on its own seeds (the smallest mean RMSE at the end,
    over ``_FIG46_ALPHAS``) and evaluated on separate seeds; the same full-kernel GP for all."""
    from ..viz.figures import pyplot

    sc = _scale(ctx.quick)
    setup = phantom_setup("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    dense = gp_basis("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    methods = ["hedac", "bo", "smc_poly", "smc_exp", "uv_smc"]
    ref = _reference(_config(sc), *setup, dense)
    runs = 3 if ctx.quick else sc["runs"]
    tune_runs = 2 if ctx.quick else 5
    tuned, tuning = {}, {}
    for im, m in enumerate(_progress(ctx, methods, "tune")):
        scores: dict[float, float] = {}
        for ia, a in enumerate(_FIG46_ALPHAS):
            cfg = _config(sc, method=m, alpha=a, stop_rules=("time",))
            res = [_one(ctx, f"fig46tune_{m}_a{a:.1f}_r{r}", cfg, setup, (460, im, ia, r), ref, dense)
                   for r in range(tune_runs)]
            scores[a] = float(np.mean([r["final_rmse"] for r in res]))
        tuned[m] = min(scores, key=scores.__getitem__)
        tuning[m] = scores
    curves, finals, tstops = {}, {}, {}
    for im, m in enumerate(_progress(ctx, methods, "method")):
        cfg = _config(sc, method=m, alpha=tuned[m], stop_rules=("time",))
        res = [_one(ctx, f"fig46_{m}_a{tuned[m]:.1f}_r{r}", cfg, setup, (46, im, r), ref, dense) for r in range(runs)]
        T = np.asarray(res[0]["times"])
        R = np.array([r["rmse"] for r in res])
        curves[m] = (T, R)
        finals[m] = [r["final_rmse"] for r in res]
        tstops[m] = [_time_to(r) for r in res]
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for m in methods:
        T, R = curves[m]
        mu, sd = R.mean(axis=0), R.std(axis=0)
        ax[0].plot(T, mu, label=f"{m} (alpha {tuned[m]})")
        ax[0].fill_between(T, mu - sd, mu + sd, alpha=0.2)
    ax[0].axhline(2.0, color="k", lw=0.8, ls="--")
    ax[0].set_xlabel("time [s]")
    ax[0].set_ylabel("RMSE [kPa]")
    ax[0].set_yscale("log")
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3)
    ax[1].boxplot([finals[m] for m in methods], tick_labels=methods)
    ax[1].set_ylabel("final RMSE [kPa] (400 s)")
    ax[1].grid(alpha=0.3)
    fig.suptitle(f"Fig. 4.6: methods ({runs} evaluation runs each, alpha tuned on {tune_runs} other seeds)")
    ctx.save_figure("fig4.6.png", fig)
    summary: dict[str, dict[str, Any]] = {}
    for m in methods:
        fm, fs, flo, fhi = _ci(finals[m])
        summary[m] = {"alpha": tuned[m], "tuning_final_rmse": tuning[m], "final_rmse_mean": fm, "final_rmse_std": fs,
                      "final_rmse_ci": [flo, fhi], "time_to_2kPa_median_s": float(np.median(tstops[m]))}
    lines = ["| method | alpha (tuned) | final RMSE [kPa] (95% CI) | median time to RMSE < 2 kPa [s] |",
             "|---|---|---|---|"]
    for m in methods:
        s_ = summary[m]
        lines.append(f"| {m} | {s_['alpha']} | {s_['final_rmse_mean']:.2f} ± {s_['final_rmse_std']:.2f} "
                     f"({s_['final_rmse_ci'][0]:.2f}-{s_['final_rmse_ci'][1]:.2f}) | {s_['time_to_2kPa_median_s']:.0f} |")
    ctx.save_text("fig4.6.md", "\n".join(lines) + "\n")
    ctx.save_json("fig4.6.json", summary)
    best = min(methods, key=lambda m: summary[m]["final_rmse_mean"])
    return {"runs_per_method": runs, "tuning_runs": tune_runs, "best_method": best, "methods": summary}


# ------------------------------------------------------------------------------ table 4.2
_THESIS_42 = {"hemisphere": ("1.07 ± 0.17", "370 ± 23"), "gaussian_dimple": ("2.26 ± 0.38", "186 ± 42")}


def _median_time(times) -> str:
    """`` (N s)``: the median of the finite times, or nothing when none is finite."""
    t = [v for v in times if not math.isnan(v)]
    return f" ({np.median(t):.0f} s)" if t else ""


def _window_variation(times, metric_rel, window: float) -> float:
    """Median over the second half of a run of the relative metric's range over ``window`` s."""
    t, m = np.asarray(times, dtype=float), np.asarray(metric_rel, dtype=float)
    out = [float(np.ptp(m[(t >= ti - window - 1e-9) & (t <= ti)])) for ti in t if ti >= max(window, t[-1] / 2)]
    return float(np.median(out)) if out else float("nan")


def table42(ctx: RunContext) -> dict:
    """Table 4.2 (simulated): leave-one-out reconstruction RMSE (Eq. 4.33-4.34) and stopping time
    on both phantoms.

    Each run explores (alpha 0.6, the thesis's choice) well beyond convergence, to
    ``t_f = 2 x 400 s`` (quick: 400 s); the plateau time ``t_stop`` is the first update at
    which the plateau rule (20 s, 1e-3, 0.3 on the relative metric, see
    :mod:`heatfields.estimation.explore`) holds. The reference of run ``k`` is the mean of the other runs' final maps (Eq. 4.33), and
    ``RMSE_k`` compares run ``k``'s map at ``t_stop`` (its final map when the rule never held)
    with it (Eq. 4.34). The RMSE against the simulated ground truth is reported beside it.

    Options: ``runs`` per phantom (4 quick, 8 full), ``t_f`` [s] and ``policy`` (as for
    ``table4.1``).
    """
    from ..estimation.explore import leave_one_out_rmse, plateau_time

    sc = _scale(ctx.quick)
    runs = ctx.int_option("runs", 4 if ctx.quick else 8, minimum=2)  # mean +- std over runs
    t_f = float(ctx.option("t_f", 400.0 if ctx.quick else 800.0))
    policy = str(ctx.option("policy", "decay"))
    if policy not in _TABLE41_POLICIES:
        from ..errors import InputError

        raise InputError(f"policy must be one of {sorted(_TABLE41_POLICIES)}, got {policy!r}")
    suffix = "" if policy == "decay" else f"_{policy}"
    out, lines = {}, ["| phantom | LOO RMSE [kPa] (95% CI) | thesis RMSE_el [kPa] | t_stop [s] | thesis t_stop [s] | "
                      "plateau reached | RMSE vs truth at t_stop [kPa] | final metric_rel | 20 s variation "
                      "(2nd half, median) | reached with tol 1e-2 (median time) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for ip, kind in enumerate(["hemisphere", "gaussian_dimple"]):
        setup = phantom_setup(kind, sc["n_points"], sc["n_eigs"])
        cloud, truth, _ = setup
        dense = gp_basis(kind, sc["n_points"], sc["n_eigs"])
        cfg = _config(sc, alpha=0.6, stop_rules=("time",), max_time=t_f, reference="truth", **_TABLE41_POLICIES[policy])
        res = [_one(ctx, f"table42_{kind}_r{r}{suffix}", cfg, setup, (42, ip, r), truth, dense, maps=True)
               for r in range(runs)]
        # why the rule holds or not: the metric's level and its 20 s variation late in the run
        final_rel = [float(np.asarray(r["metric_rel"])[-1]) for r in res]
        var20 = [_window_variation(r["times"], r["metric_rel"], cfg.plateau_window) for r in res]
        loose = [plateau_time(r["times"], r["metric_rel"], cfg.plateau_window, 1e-2, cfg.plateau_max) for r in res]
        F = np.array([r["final_map"] for r in res])
        S = np.array([r["stop_map"] for r in res])
        loo = leave_one_out_rmse(F, S)
        pt = [_finite(r["plateau_time"]) for r in res]  # a cached NaN reads back as None
        tstop = np.array([t_f if math.isnan(v) else v for v in pt])
        reached = float(np.mean([not math.isnan(v) for v in pt]))
        err_truth = np.sqrt(np.mean((S - truth[None, :]) ** 2, axis=1))
        lm, ls, llo, lhi = _ci(loo)
        tm, ts, tlo, thi = _ci(tstop)
        out[kind] = {"loo_rmse": loo.tolist(), "loo_mean": lm, "loo_std": ls, "loo_ci": [llo, lhi],
                     "t_stop": tstop.tolist(), "t_stop_mean": tm, "t_stop_std": ts, "t_stop_ci": [tlo, thi],
                     "plateau_reached": reached, "rmse_truth_mean": float(err_truth.mean()), "runs": runs,
                     "baseline_kPa": float(truth.min()), "relative_error": lm / float(truth.min()),
                     "final_metric_rel": final_rel, "window_variation_median": var20,
                     "plateau_time_tol_1e-2": loose, "policy": policy}
        th = _THESIS_42[kind]
        lines.append(f"| {kind} | {lm:.2f} ± {ls:.2f} ({llo:.2f}-{lhi:.2f}) | {th[0]} | {tm:.0f} ± {ts:.0f} | {th[1]} | "
                     f"{reached:.0%} | {err_truth.mean():.2f} | {np.median(final_rel):.3f} | {np.median(var20):.4f} | "
                     f"{np.mean([not math.isnan(v) for v in loose]):.0%}{_median_time(loose)} |")
    lines.append("")
    lines.append(f"{runs} simulated runs per phantom ({'quick' if ctx.quick else 'full'} scale), explored to "
                 f"{t_f:.0f} s, policy {policy}; t_stop = first time the plateau rule held (20 s, 1e-3, 0.3 on "
                 f"the relative metric; {t_f:.0f} s where it never held). The rule needs the relative metric below "
                 "0.3 and steady within 1e-3 over 20 s; the last columns show its level and variation. The "
                 "thesis's numbers are from 8 real palpations per silicone phantom.")
    ctx.save_text("table4.2.md", "\n".join(lines) + "\n")
    ctx.save_json("table4.2.json", out)
    return out


EXPERIMENTS = {"table4.1": table41, "fig4.5": fig45, "fig4.6": fig46, "table4.2": table42}


# ------------------------------------------------------------------------------ sweep (Table 4.1)
from . import SweepDef  # noqa: E402

#: The alphas of Table 4.1 (the index of alpha keys its runs' generators, as in ``table41``).
TABLE41_ALPHAS = tuple(round(0.1 * i, 1) for i in range(9))
_SWEEP_REFERENCE: dict = {}


def sweep_table41(params: dict, seed: int) -> dict:
    """One Table 4.1 unit: run ``seed`` of the exploration with ``params["alpha"]`` at
    ``params["scale"]`` ("quick" or "full"); the same generator as ``reproduce table4.1``."""
    from ..estimation.explore import explore

    alpha = params["alpha"]
    if alpha not in TABLE41_ALPHAS:
        raise ValueError(f"alpha {alpha!r} is not one of Table 4.1's {TABLE41_ALPHAS}")
    if params["scale"] not in ("quick", "full"):
        raise ValueError(f"scale must be 'quick' or 'full', got {params['scale']!r}")
    sc = _scale(params["scale"] == "quick")
    cloud, truth, basis = phantom_setup("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    dense = gp_basis("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    if params["scale"] not in _SWEEP_REFERENCE:  # once per worker process, like table41 does once
        _SWEEP_REFERENCE[params["scale"]] = _reference(_config(sc), cloud, truth, basis, dense)
    rng = np.random.default_rng(np.random.SeedSequence([0, 41, TABLE41_ALPHAS.index(alpha), int(seed)]))
    r = explore(cloud, truth, _config(sc, alpha=alpha), basis=basis, rng=rng, reference=_SWEEP_REFERENCE[params["scale"]],
                gp_basis=dense)
    s = r.summary()
    return {"final_metric": s["final_metric"], "final_rmse": s["final_rmse"], "t_stop": s["t_stop"],
            "converged": s["stop_reason"] == "rmse", "final_rmse_truth": s["final_rmse_truth"],
            "share_high": s["share_high"], "n_samples": s["n_samples"]}


def _sweep_table41_figure(rows, records, out_dir):
    """Convergence time, RMSE and ergodic metric against alpha: mean with 95% CI bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._io import save_figure

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    for axi, (k, lab) in zip(ax, [("t_stop", "convergence time [s]"), ("final_rmse", "RMSE [kPa]"),
                                  ("final_metric", "ergodic metric")]):
        sel = [r for r in rows if r["metric"] == k and r["mean"] is not None]
        a = np.array([r["alpha"] for r in sel])
        m = np.array([r["mean"] for r in sel])
        lo = np.array([r["mean"] - r["ci_low"] if r["ci_low"] is not None else 0.0 for r in sel])
        axi.errorbar(a, m, yerr=lo, marker="o", capsize=3, label="sweep (95% CI)")
        th = [(r["alpha"], float(str(r["thesis"]).split("±")[0])) for r in sel if r["thesis"] is not None]
        if th:
            axi.plot(*zip(*th), "x--", color="gray", label="thesis")
        axi.set_xlabel("alpha (Eq. 4.31)")
        axi.set_ylabel(lab)
        axi.grid(alpha=0.3)
        axi.legend(fontsize=8)
    n = max((r["n"] for r in rows), default=0)
    fig.suptitle(f"Table 4.1 sweep: up to {n} runs per alpha")
    return [save_figure(fig, out_dir / "table4.1_sweep.png")]


_THESIS_41 = [  # Table 4.1 of the thesis: mean ± std over 50 runs
    (0.0, "0.094 ± 0.009", "2.02 ± 0.28", "344 ± 42"), (0.1, "0.112 ± 0.012", "1.91 ± 0.09", "243 ± 51"),
    (0.2, "0.141 ± 0.036", "1.90 ± 0.10", "136 ± 55"), (0.3, "0.148 ± 0.028", "1.93 ± 0.04", "112 ± 29"),
    (0.4, "0.145 ± 0.019", "1.89 ± 0.07", "108 ± 16"), (0.5, "0.134 ± 0.014", "1.92 ± 0.06", "134 ± 17"),
    (0.6, "0.124 ± 0.019", "1.93 ± 0.06", "182 ± 27"), (0.7, "0.115 ± 0.017", "1.98 ± 0.02", "249 ± 32"),
    (0.8, "0.115 ± 0.026", "3.14 ± 1.92", "384 ± 21"),
]

SWEEPS = {
    "table4.1": SweepDef(
        task=sweep_table41,
        grid={"alpha": list(TABLE41_ALPHAS)},
        seeds=tuple(range(_scale(False)["runs"])),
        metrics=("final_metric", "final_rmse", "t_stop", "converged", "share_high"),
        fixed={"scale": "full"},
        quick={"seeds": tuple(range(_scale(True)["runs"])), "fixed": {"scale": "quick"}},
        thesis=tuple({"alpha": a, "final_metric": e, "final_rmse": r, "t_stop": t} for a, e, r, t in _THESIS_41),
        figure=_sweep_table41_figure,
        doc="alpha sweep of the tactile exploration, 30 runs x 9 alphas (Table 4.1)",
    ),
}
