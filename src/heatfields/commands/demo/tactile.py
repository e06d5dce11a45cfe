"""Demo section "tactile": ergodic coverage and GP palpation of an open single-view scan (Ch. 4).

The object is a built-in procedural shape ("bumpy", a star-shaped blob with smooth bumps) seen
once by the library's virtual depth camera (:func:`heatfields.geometry.camera.virtual_scan`:
pinhole camera, z-buffer ray casting, grazing returns dropped, 0.7 mm range noise), so the
cloud is an open partial patch whose normals face the camera (the single-view rule: the
cloud's ``viewpoint`` is the camera centre). On it

1. **coverage**: PC-HEDAC (:class:`heatfields.ergodic.surface.SurfaceErgodicController`, the
   ``cover`` command's controller, source "residual") covers an "X" target drawn on the scan
   as seen from the camera (:func:`heatfields.geometry.shapes.x_target`, restricted to the
   piece holding most of it); the checks are the acceptance figures of
   ``tests/test_surface_scans.py``: the normalised ergodic metric (Eq. 3.14) falls by at least
   30 %, at least 90 % of the target points come within one footprint radius of the path, the
   open-boundary guard acts on fewer than 20 % of the steps and the run does not stall;
2. **GP palpation** (Sec. 4.3.3, 4.4.1): the same controller retargeted by the expected
   information density (Eq. 4.31) of a heat-kernel GP that absorbs noisy stiffness samples in
   batches of 50 (:func:`heatfields.estimation.explore`), on a coarser scan of the same view
   (the full-kernel GP is ``O(N^3)`` once) with a procedural stiffness map: a 35 kPa base and
   two dome-shaped inclusions (+45 and +40 kPa). Expected: the posterior-mean RMSE (Eq. 4.32,
   against the converged reconstruction) falls to at most ``GP_RMSE_FALL`` of its value after
   the first batch; reaching the thesis's 2 kPa threshold within the time budget is reported,
   not required.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .common import Check, SectionResult

__all__ = ["TactileConfig", "run_tactile", "stiffness_map"]

#: acceptance figures (tests/test_surface_scans.py)
METRIC_FALL = 0.3
TARGET_REACHED = 0.9
GUARD_FRACTION = 0.2
#: the GP's RMSE after the run, relative to the RMSE after the first batch
GP_RMSE_FALL = 0.75


@dataclass
class TactileConfig:
    """Sizes of the tactile section (``quick()`` for tests)."""

    shape: str = "bumpy"
    view: str = "oblique"
    n_points: int = 4000
    n_eigs: int = 100
    steps: int = 2000
    metric_every: int = 50
    gp: bool = True
    gp_points: int = 1500
    gp_eigs: int = 100
    gp_max_time: float = 100.0  # [s] of control time (10 steps per second)

    @classmethod
    def quick(cls) -> TactileConfig:
        return cls(n_points=2500, n_eigs=80, steps=2000, gp_points=600, gp_eigs=60, gp_max_time=40.0)


def stiffness_map(points: np.ndarray) -> np.ndarray:
    """Procedural stiffness [kPa] on a scan ``(N, 3)``: 35 kPa plus two domes
    ``delta (1 - (d / r)^2)^2`` (``d < r``) centred at the scan points nearest to the centroid
    shifted by +0.22 and -0.25 of the largest extent along the first principal axis, with radii
    0.12 and 0.08 of that extent and peaks +45 and +40 kPa."""
    P = np.asarray(points, dtype=np.float64)
    c = P.mean(axis=0)
    ext = float(np.ptp(P, axis=0).max())
    axis = np.linalg.svd(P - c, full_matrices=False)[2][0]
    E = np.full(len(P), 35.0)
    for shift, radius, delta in ((0.22, 0.12, 45.0), (-0.25, 0.08, 40.0)):
        centre = P[np.argmin(np.linalg.norm(P - (c + shift * ext * axis), axis=1))]
        d = np.linalg.norm(P - centre, axis=1) / (radius * ext)
        E += delta * np.where(d < 1.0, (1.0 - d**2) ** 2, 0.0)
    return E


def _scan(cfg: TactileConfig, n_points: int, rng: int):
    from ...errors import HeatfieldsWarning
    from ...geometry.camera import virtual_scan

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", HeatfieldsWarning)
        cloud = virtual_scan(cfg.shape, view=cfg.view, n_points=n_points, rng=rng)
        _ = cloud.normals  # estimated now, facing the camera (the cloud's viewpoint)
    return cloud, [str(w.message) for w in caught if issubclass(w.category, HeatfieldsWarning)]


def _facing(cloud) -> float:
    """Share of normals facing the camera, ``n . (viewpoint - p) > 0``."""
    P = np.asarray(cloud.points)
    return float(np.mean(np.sum(np.asarray(cloud.normals) * (np.asarray(cloud.viewpoint) - P), axis=1) > 0))


def run_tactile(out_dir, *, seed: int = 0, config: TactileConfig | None = None, say=None) -> SectionResult:
    """Run the tactile section into ``out_dir`` (created); see the module docstring."""
    from ..._io import save_figure, write_json
    from ...diffusion.spectral import SpectralBasis
    from ...ergodic.surface import SurfaceErgodicController
    from ...errors import HeatfieldsWarning
    from ...geometry import shapes
    from ...operators import laplacian
    from ...viz.figures import field_figure, pyplot
    from ...viz.html import SceneView
    from ...viz.page import PlotView, line_trace
    from ..cover import reach_radius, target_reached

    cfg = config or TactileConfig()
    say = say or (lambda msg: None)
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    # ---------------------------------------------------------------- coverage on the open scan
    say(f"tactile: virtual depth-camera scan of '{cfg.shape}' ({cfg.view} view, ~{cfg.n_points} points)")
    cloud, notes = _scan(cfg, cfg.n_points, seed + 1)
    P = np.asarray(cloud.points)
    v = np.asarray(cloud.viewpoint) - P.mean(axis=0)
    q = shapes.x_target(P, view=v / np.linalg.norm(v))
    n_pieces, lab = cloud.components
    q[lab != np.argmax(np.bincount(lab, weights=q, minlength=n_pieces))] = 0.0
    say(f"tactile: Laplacian basis ({cloud.n_points} points, {cfg.n_eigs} eigenpairs)")
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", HeatfieldsWarning)
        basis = SpectralBasis(laplacian(cloud), min(cfg.n_eigs, cloud.n_points - 2))
    notes += [str(w.message) for w in caught if issubclass(w.category, HeatfieldsWarning)]
    t_basis = time.perf_counter() - t0
    ctrl = SurfaceErgodicController(cloud, q, basis=basis, source="residual")
    m0 = ctrl.metric()
    say(f"tactile: PC-HEDAC coverage, {cfg.steps} steps")
    run = ctrl.run(cfg.steps, metric_every=cfg.metric_every)
    metric = np.r_[m0, run.metric]
    times = np.r_[0.0, run.metric_steps * ctrl.dt]
    radius = reach_radius(ctrl)
    reached = target_reached(P, q, run.positions, radius)
    cover = {
        "shape": cfg.shape, "view": cfg.view, "n_points": cloud.n_points, "pieces": int(n_pieces),
        "camera_m": np.asarray(cloud.viewpoint).tolist(), "normals_facing_camera": _facing(cloud),
        "target_points": int(np.count_nonzero(q > 0)), "n_eigs": basis.k, "steps": cfg.steps, "dt_s": ctrl.dt,
        "basis_time_s": t_basis, "run_time_s": run.wall_time, "steps_per_s": cfg.steps / max(run.wall_time, 1e-12),
        "metric_initial": m0, "metric_final": float(metric[-1]), "metric_fall": 1.0 - float(metric[-1]) / m0,
        "target_reached": reached, "reach_radius_m": radius, "guard_fraction": run.guard_count / cfg.steps,
        "stalled": bool(run.stalled), "stall_step": int(run.stall_step),
        "min_window_path": None if np.isnan(run.min_window_path) else float(run.min_window_path),
        "warnings": notes,
    }
    checks = [
        Check("normals facing the camera (share)", cover["normals_facing_camera"], "= 1 (viewpoint rule)",
              cover["normals_facing_camera"] == 1.0),
        Check("coverage: metric fall 1 - m_end / m_start", cover["metric_fall"], f">= {METRIC_FALL}",
              cover["metric_fall"] >= METRIC_FALL),
        Check("coverage: target reached (share)", reached, f">= {TARGET_REACHED}", reached >= TARGET_REACHED),
        Check("coverage: boundary-guard steps (share)", cover["guard_fraction"], f"< {GUARD_FRACTION}",
              cover["guard_fraction"] < GUARD_FRACTION),
        Check("coverage: stalled", cover["stalled"], "no", run.stalled is False),
    ]
    plt = pyplot()
    figures = []
    tp = P[q > 0][:: max(1, int(np.sum(q > 0)) // 300)]
    fig = field_figure(P, color=np.log1p(ctrl.coverage), keypoints=tp, trajectories=[("agent", run.positions)],
                       keypoint_label="target", title="open scan: coverage log(1 + c) (colour), X target, path")
    save_figure(fig, out / "coverage.png")
    figures.append("coverage.png")
    views: list = [SceneView(
        name=f"open scan of '{cfg.shape}' ({cloud.n_points} points): X target (colour 1) and the PC-HEDAC path",
        points=P, color=q, color_label="target q", trajectories=[("agent path", run.positions)],
        info={"points": cloud.n_points, "steps": cfg.steps, "metric start": round(m0, 5),
              "metric end": round(float(metric[-1]), 5), "target reached": round(reached, 3)},
    )]
    curves = [line_trace(times, metric / m0, "coverage: metric / metric at t=0", color="#1f77b4")]

    # ---------------------------------------------------------------- GP palpation
    gp: dict | None = None
    if cfg.gp:
        from ...estimation.explore import ExplorationConfig, explore

        say(f"tactile: GP palpation on a {cfg.gp_points}-point scan of the same view ({cfg.gp_max_time:g} s budget)")
        t0 = time.perf_counter()
        gcloud, gnotes = _scan(cfg, cfg.gp_points, seed + 2)
        truth = stiffness_map(np.asarray(gcloud.points))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HeatfieldsWarning)
            gbasis = SpectralBasis(laplacian(gcloud), min(cfg.gp_eigs, gcloud.n_points - 2))
        ecfg = ExplorationConfig(max_time=cfg.gp_max_time, lengthscale=max(0.005, 2.0 * float(gcloud.h)),
                                 n_eigs=gbasis.k, noise_std=1.0)
        res = explore(gcloud, truth, ecfg, basis=gbasis, rng=seed)
        s = res.summary()
        gp = {"n_points": gcloud.n_points, "lengthscale_m": ecfg.lengthscale, "alpha": ecfg.alpha,
              "noise_std_kpa": ecfg.noise_std, "batch": ecfg.update_interval, "max_time_s": cfg.gp_max_time,
              "rmse_first_batch_kpa": float(res.rmse[0]), "rmse_final_kpa": s["final_rmse"],
              "rmse_final_vs_map_kpa": s["final_rmse_truth"], "rmse_threshold_kpa": ecfg.rmse_threshold,
              "stop_reason": s["stop_reason"], "t_stop_s": s["t_stop"], "n_samples": s["n_samples"],
              "share_samples_on_inclusions": s["share_high"], "wall_time_s": time.perf_counter() - t0,
              "warnings": gnotes}
        checks += [
            Check("GP: RMSE end / RMSE after the first batch", gp["rmse_final_kpa"] / gp["rmse_first_batch_kpa"],
                  f"<= {GP_RMSE_FALL}", gp["rmse_final_kpa"] <= GP_RMSE_FALL * gp["rmse_first_batch_kpa"]),
            Check("GP: RMSE threshold reached within the budget [kPa]", gp["rmse_final_kpa"],
                  f"<= {ecfg.rmse_threshold:g} (reported only)", s["stop_reason"] == "rmse", required=False),
        ]
        views.append(SceneView(
            name=f"GP palpation: posterior mean stiffness [kPa] after {s['n_samples']} samples, and the path",
            points=np.asarray(gcloud.points), color=res.estimate, color_label="estimate [kPa]",
            trajectories=[("palpation path", res.trajectory)],
            info={"RMSE first batch [kPa]": round(gp["rmse_first_batch_kpa"], 2),
                  "RMSE end [kPa]": round(gp["rmse_final_kpa"], 2), "stopped by": s["stop_reason"]},
        ))
        curves.append(line_trace(res.times, res.rmse / res.rmse[0], "GP: RMSE / RMSE after batch 1",
                                 color="#d62728"))
        fig, axs = plt.subplots(1, 2, figsize=(10, 4))
        axs[0].plot(times, metric, color="#1f77b4")
        axs[0].set_xlabel("time [s]")
        axs[0].set_ylabel("normalised ergodicity (Eq. 3.14)")
        axs[0].set_title("coverage of the X target")
        axs[1].plot(res.times, res.rmse, "o-", color="#d62728", ms=3)
        axs[1].axhline(ecfg.rmse_threshold, color="k", ls=":")
        axs[1].set_xlabel("time [s]")
        axs[1].set_ylabel("posterior-mean RMSE [kPa] (Eq. 4.32)")
        axs[1].set_title("GP palpation")
        for a in axs:
            a.grid(alpha=0.3)
        save_figure(fig, out / "curves.png")
        figures.append("curves.png")
    views.insert(1, PlotView("coverage metric and GP error over control time", curves,
                             layout={"xaxis": {"title": {"text": "control time [s]"}},
                                     "yaxis": {"title": {"text": "relative to the start"}, "rangemode": "tozero"}}))
    summary: dict = {"config": asdict(cfg), "seed": seed, "coverage": cover, "gp": gp,
               "checks": [c.as_dict() for c in checks], "figures": figures,
               "wall_time_s": time.perf_counter() - t_start}
    write_json(out / "summary.json", summary)
    return SectionResult("tactile", "Tactile coverage and palpation of an open scan (Ch. 4)", checks, summary,
                         views=views, figures=figures, text=_text(cover, gp), wall_time_s=summary["wall_time_s"])


def _text(c: dict, gp: dict | None) -> str:
    gp_txt = "" if gp is None else (
        f"<p><b>GP palpation.</b> On a {gp['n_points']}-point scan of the same view, noisy stiffness samples "
        f"(&sigma; = {gp['noise_std_kpa']:g} kPa) update a heat-kernel GP (lengthscale {1e3 * gp['lengthscale_m']:.1f} "
        f"mm, all eigenpairs) every {gp['batch']} samples, and the controller's target becomes the expected information "
        f"density of the posterior (Eq. 4.31, &alpha; = {gp['alpha']:g}). The posterior-mean RMSE (Eq. 4.32, against "
        f"the converged reconstruction) went from {gp['rmse_first_batch_kpa']:.2f} kPa after the first batch to "
        f"{gp['rmse_final_kpa']:.2f} kPa after {gp['n_samples']} samples (stopped by: {gp['stop_reason']}, "
        f"{gp['t_stop_s']:.0f} s); {100 * gp['share_samples_on_inclusions']:.0f}% of the samples lie on the "
        "inclusions (exploitation). The thesis's 2 kPa stopping threshold is reported, not required.</p>")
    return (
        "<p><b>What is shown.</b> A built-in open scan: the procedural shape seen once by the library's virtual "
        f"depth camera ({c['n_points']} points in {c['pieces']} piece(s), 0.7 mm range noise, grazing returns "
        "dropped); its normals face the camera (the single-view rule, "
        f"{100 * c['normals_facing_camera']:.0f}% do). PC-HEDAC (thesis Sec. 4.3, Eq. 4.15-4.30) diffuses the "
        "coverage deficit of an X-shaped target in a Laplacian eigenbasis "
        f"({c['n_eigs']} pairs) and moves a second-order agent along the tangent gradient; an open-boundary guard "
        "keeps it on the sampled surface.</p>"
        f"<p><b>Key numbers.</b> The normalised ergodic metric (Eq. 3.14; 0 = coverage distributed like the "
        f"target) fell from {c['metric_initial']:.4f} to {c['metric_final']:.4f} ({100 * c['metric_fall']:.0f}% "
        f"in {c['steps']} steps, {c['steps_per_s']:.0f} steps/s); {100 * c['target_reached']:.0f}% of the target "
        f"points came within {1e3 * c['reach_radius_m']:.1f} mm (one footprint radius) of the path; the boundary "
        f"guard acted on {100 * c['guard_fraction']:.1f}% of the steps; stalled: {'yes' if c['stalled'] else 'no'}.</p>"
        + gp_txt)
