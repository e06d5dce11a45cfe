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

import numpy as np

from ..operators import laplacian
from . import RunContext

__all__ = ["EXPERIMENTS", "phantom_setup"]

_SETUP_CACHE: dict = {}


def _scale(quick: bool) -> dict:
    if quick:
        return dict(n_points=800, n_eigs=150, lengthscale=0.01, dt=0.2, runs=4)
    return dict(n_points=3000, n_eigs=500, lengthscale=0.005, dt=0.1, runs=50)


def phantom_setup(kind: str = "gaussian_dimple", n_points: int = 800, n_eigs: int = 150):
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


def _reference(cfg, cloud, truth, basis):
    from ..estimation.explore import asymptotic_reference
    from ..estimation.gp import HeatKernelGP

    gp = HeatKernelGP(basis, lengthscale=cfg.lengthscale, signal_variance=cfg.signal_variance,
                      noise_variance=cfg.noise_std**2, prior_mean=cfg.prior_mean, mean_offset=cfg.mean_offset,
                      form="lowrank")
    return asymptotic_reference(gp, truth)


def _one(ctx: RunContext, key: str, cfg, setup, seed_keys, ref):
    from ..estimation.explore import explore

    cloud, truth, basis = setup

    def work():
        r = explore(cloud, truth, cfg, basis=basis, rng=ctx.rng(*seed_keys), reference=ref)
        return {**r.summary(), "times": r.times, "rmse": r.rmse, "rmse_truth": r.rmse_truth, "metric": r.metric}

    return ctx.cached(key, work)


def _mean_std(x) -> tuple[float, float]:
    a = np.asarray(x, dtype=float)
    return float(np.mean(a)), float(np.std(a))


def _progress(ctx: RunContext, items, desc: str):
    from .._progress import progress

    return progress(items, desc=desc, enabled=ctx.progress)


# ------------------------------------------------------------------------------ table 4.1
def table41(ctx: RunContext) -> dict:
    """Table 4.1: alpha sweep (ergodic metric, RMSE, convergence time), stop at RMSE < 2 kPa or 400 s."""
    from ..viz.figures import pyplot

    sc = _scale(ctx.quick)
    setup = phantom_setup("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    alphas = [round(0.1 * i, 1) for i in range(9)]
    cfg0 = _config(sc)
    ref = _reference(cfg0, *setup)
    rows = []
    for ia, a in enumerate(_progress(ctx, alphas, "alpha")):
        cfg = _config(sc, alpha=a)
        res = [_one(ctx, f"table41_a{a:.1f}_r{r}", cfg, setup, (41, ia, r), ref) for r in range(sc["runs"])]
        em, es = _mean_std([r["final_metric"] for r in res])
        rm, rs = _mean_std([r["final_rmse"] for r in res])
        tm, ts = _mean_std([r["t_stop"] for r in res])
        conv = float(np.mean([r["stop_reason"] == "rmse" for r in res]))
        rows.append(dict(alpha=a, metric_mean=em, metric_std=es, rmse_mean=rm, rmse_std=rs, time_mean=tm, time_std=ts,
                         converged=conv, rmse_truth_mean=_mean_std([r["final_rmse_truth"] for r in res])[0]))
    lines = ["| alpha | ergodic metric | RMSE [kPa] | time [s] | converged | RMSE vs raw map [kPa] |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['alpha']:.1f} | {r['metric_mean']:.4f} ± {r['metric_std']:.4f} | "
                     f"{r['rmse_mean']:.2f} ± {r['rmse_std']:.2f} | {r['time_mean']:.0f} ± {r['time_std']:.0f} | "
                     f"{r['converged']:.0%} | {r['rmse_truth_mean']:.2f} |")
    ctx.save_text("table4.1.md", "\n".join(lines) + "\n")
    ctx.save_json("table4.1.json", rows)
    plt = pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    A = np.array([r["alpha"] for r in rows])
    panels = [("time", "convergence time [s]"), ("rmse", "RMSE [kPa]"), ("metric", "ergodic metric")]
    for axi, (k, lab) in zip(ax, panels):
        axi.errorbar(A, [r[f"{k}_mean"] for r in rows], yerr=[r[f"{k}_std"] for r in rows], marker="o", capsize=3)
        axi.set_xlabel("alpha (Eq. 4.31)")
        axi.set_ylabel(lab)
        axi.grid(alpha=0.3)
    fig.suptitle(f"Table 4.1: alpha sweep ({sc['runs']} runs each, {'quick' if ctx.quick else 'full'} scale)")
    ctx.save_figure("table4.1.png", fig)
    times = np.array([r["time_mean"] for r in rows])
    best = int(np.argmin(times))
    return {"runs_per_alpha": sc["runs"], "best_alpha": alphas[best], "best_time_s": float(times[best]),
            "time_alpha0_s": float(times[0]), "time_alpha0.8_s": float(times[-1]), "rows": rows}


# ------------------------------------------------------------------------------ fig 4.5
def fig45(ctx: RunContext) -> dict:
    """Fig. 4.5: update interval vs ergodic metric and RMSE at the end of a fixed exploration time."""
    from ..viz.figures import pyplot

    sc = _scale(ctx.quick)
    setup = phantom_setup("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    intervals = [10, 50, 200] if ctx.quick else [1, 5, 10, 20, 50, 100, 200]
    t_end = 200.0 if ctx.quick else 300.0
    ref = _reference(_config(sc), *setup)
    out = {}
    for ii, ui in enumerate(_progress(ctx, intervals, "interval")):
        steps = ui * sc["dt"]
        cfg = _config(sc, alpha=0.6, update_interval=ui, stop_rules=("time",),
                      max_time=math.ceil(t_end / steps) * steps)
        res = [_one(ctx, f"fig45_u{ui}_r{r}", cfg, setup, (45, ii, r), ref) for r in range(sc["runs"])]
        out[ui] = {"metric": [r["final_metric"] for r in res], "rmse": [r["final_rmse"] for r in res]}
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for axi, k, lab in [(ax[0], "metric", "ergodic metric"), (ax[1], "rmse", "RMSE [kPa]")]:
        axi.boxplot([out[u][k] for u in intervals], tick_labels=[str(u) for u in intervals])
        axi.set_xlabel("update interval [samples]")
        axi.set_ylabel(lab)
        axi.grid(alpha=0.3)
    fig.suptitle(f"Fig. 4.5: update interval (alpha 0.6, {t_end:.0f} s, {sc['runs']} runs each)")
    ctx.save_figure("fig4.5.png", fig)
    med = {str(u): {"metric_median": float(np.median(out[u]["metric"])),
                    "rmse_median": float(np.median(out[u]["rmse"]))}
           for u in intervals}
    ctx.save_json("fig4.5.json", {"intervals": intervals, "t_end": t_end,
                                  "results": {str(u): out[u] for u in intervals}, "medians": med})
    return {"runs_per_interval": sc["runs"], "t_end_s": t_end, "medians": med}


# ------------------------------------------------------------------------------ fig 4.6
_FIG46_ALPHA = {"hedac": 0.2, "bo": 0.2, "smc_poly": 0.2, "smc_exp": 0.2, "uv_smc": 0.2}


def fig46(ctx: RunContext) -> dict:
    """Fig. 4.6: PC-HEDAC vs local BO and SMC baselines (Laplacian poly/exp weights, UV map): RMSE over time."""
    from ..viz.figures import pyplot

    sc = _scale(ctx.quick)
    setup = phantom_setup("gaussian_dimple", sc["n_points"], sc["n_eigs"])
    methods = ["hedac", "bo", "smc_poly", "smc_exp", "uv_smc"]
    ref = _reference(_config(sc), *setup)
    runs = 3 if ctx.quick else sc["runs"]  # five methods: keep the quick run under two minutes
    curves, finals, tstops = {}, {}, {}
    for im, m in enumerate(_progress(ctx, methods, "method")):
        cfg = _config(sc, method=m, alpha=_FIG46_ALPHA[m], stop_rules=("time",))
        res = [_one(ctx, f"fig46_{m}_r{r}", cfg, setup, (46, im, r), ref) for r in range(runs)]
        T = np.asarray(res[0]["times"])
        R = np.array([r["rmse"] for r in res])
        curves[m] = (T, R)
        finals[m] = [r["final_rmse"] for r in res]
        tstops[m] = [float(T[np.argmax(np.asarray(r["rmse"]) < 2.0)]) if np.any(np.asarray(r["rmse"]) < 2.0)
                     else float("inf") for r in res]
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for m in methods:
        T, R = curves[m]
        mu, sd = R.mean(axis=0), R.std(axis=0)
        ax[0].plot(T, mu, label=m)
        ax[0].fill_between(T, mu - sd, mu + sd, alpha=0.2)
    ax[0].axhline(2.0, color="k", lw=0.8, ls="--")
    ax[0].set_xlabel("time [s]")
    ax[0].set_ylabel("RMSE [kPa]")
    ax[0].set_yscale("log")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    ax[1].boxplot([finals[m] for m in methods], tick_labels=methods)
    ax[1].set_ylabel("final RMSE [kPa] (400 s)")
    ax[1].grid(alpha=0.3)
    fig.suptitle(f"Fig. 4.6: methods ({runs} runs each, {'quick' if ctx.quick else 'full'} scale)")
    ctx.save_figure("fig4.6.png", fig)
    summary = {m: {"final_rmse_mean": float(np.mean(finals[m])), "final_rmse_std": float(np.std(finals[m])),
                   "time_to_2kPa_median_s": float(np.median(tstops[m]))} for m in methods}
    lines = ["| method | alpha | final RMSE [kPa] | median time to RMSE < 2 kPa [s] |", "|---|---|---|---|"]
    for m in methods:
        s = summary[m]
        lines.append(f"| {m} | {_FIG46_ALPHA[m]} | {s['final_rmse_mean']:.2f} ± {s['final_rmse_std']:.2f} | "
                     f"{s['time_to_2kPa_median_s']:.0f} |")
    ctx.save_text("fig4.6.md", "\n".join(lines) + "\n")
    ctx.save_json("fig4.6.json", summary)
    best = min(methods, key=lambda m: summary[m]["final_rmse_mean"])
    return {"runs_per_method": runs, "best_method": best, "methods": summary}


EXPERIMENTS = {"table4.1": table41, "fig4.5": fig45, "fig4.6": fig46}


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
    if params["scale"] not in _SWEEP_REFERENCE:  # once per worker process, like table41 does once
        _SWEEP_REFERENCE[params["scale"]] = _reference(_config(sc), cloud, truth, basis)
    rng = np.random.default_rng(np.random.SeedSequence([0, 41, TABLE41_ALPHAS.index(alpha), int(seed)]))
    r = explore(cloud, truth, _config(sc, alpha=alpha), basis=basis, rng=rng, reference=_SWEEP_REFERENCE[params["scale"]])
    s = r.summary()
    return {"final_metric": s["final_metric"], "final_rmse": s["final_rmse"], "t_stop": s["t_stop"],
            "converged": s["stop_reason"] == "rmse", "final_rmse_truth": s["final_rmse_truth"],
            "n_samples": s["n_samples"]}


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
        metrics=("final_metric", "final_rmse", "t_stop", "converged"),
        fixed={"scale": "full"},
        quick={"seeds": tuple(range(_scale(True)["runs"])), "fixed": {"scale": "quick"}},
        thesis=tuple({"alpha": a, "final_metric": e, "final_rmse": r, "t_stop": t} for a, e, r, t in _THESIS_41),
        figure=_sweep_table41_figure,
        doc="alpha sweep of the tactile exploration, 50 runs x 9 alphas (Table 4.1)",
    ),
}
