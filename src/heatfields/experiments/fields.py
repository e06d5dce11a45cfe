"""Experiments of Ch. 6 / App. B: diffused orientation fields.

* ``fig6.3``  peeling transferred to randomly deformed pears, action statistics in Cartesian,
  cylindrical, spherical, K body-fixed and local frames;
* ``figB.4``  kinematic peeling of a progressively bent capsule: peeled / over-peeled area
  versus number of peels, ours against the axis-symmetric plane-intersection baseline;
* ``fig6.5``  robustness of trajectories to topological, geometric and keypoint noise versus
  diffusion time;
* ``figB.5``  nearest-frame baseline versus workspace diffusion (neighbour angles on a slice);
* ``figB.6``  vector-projection baseline: spurious sources / sinks;
* ``figB.7``  Euclidean-diffusion baseline on a T-shape;
* ``tableB.1`` orientation diffusion versus orthonormalised vector diffusion (SVD, Z-fixed);
* ``tableB.3`` computation times at 3k / 6k / 12k points.

``ctx.quick`` runs a CI-sized version of each (fewer objects, trials and grid points).
(Figures come from :mod:`heatfields.viz.figures`, which depends only on numpy and
matplotlib, so importing it here adds no cycle between the layers.)
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from ..operators import surface_gradient_operator
from . import RunContext

__all__ = ["EXPERIMENTS"]


# ====================================================================== helpers
def _body_frames(points: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """A body-fixed Cartesian frame (3, 3): z along the keypoint axis, x along the cloud's
    largest spread perpendicular to it (sign fixed by the third moment)."""
    z = axis / np.linalg.norm(axis)
    c = points - points.mean(axis=0)
    cp = c - np.outer(c @ z, z)
    w, V = np.linalg.eigh(cp.T @ cp)
    x = V[:, -1]
    if np.sum((cp @ x) ** 3) < 0:
        x = -x
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _cylindrical(X: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(T, 3, 3) cylindrical frames (radial, tangential, axial) about the keypoint axis."""
    z = axis / np.linalg.norm(axis)
    r = (X - origin) - np.outer((X - origin) @ z, z)
    r /= np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
    t = np.cross(np.broadcast_to(z, r.shape), r)
    return np.stack([r, t, np.broadcast_to(z, r.shape)], axis=2)


def _spherical(X: np.ndarray, centre: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(T, 3, 3) spherical frames (r, theta, phi) about the centroid, polar axis = keypoint axis."""
    z = axis / np.linalg.norm(axis)
    r = X - centre
    r /= np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
    phi = np.cross(np.broadcast_to(z, r.shape), r)
    phi /= np.maximum(np.linalg.norm(phi, axis=1, keepdims=True), 1e-12)
    th = np.cross(phi, r)
    return np.stack([r, th, phi], axis=2)


def _resample(V: np.ndarray, n: int) -> np.ndarray:
    t = np.linspace(0, 1, V.shape[0])
    u = np.linspace(0, 1, n)
    return np.stack([np.interp(u, t, V[:, k]) for k in range(V.shape[1])], axis=1)


def _stroke_slices(tr) -> list[np.ndarray]:
    m = tr.mask("peel")
    idx = np.flatnonzero(m)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def _ci95(values) -> tuple[float, float]:
    """``(mean, half-width of the two-sided 95% Student-t confidence interval)``."""
    from scipy import stats

    v = np.asarray(values, dtype=np.float64)
    if v.size < 2:
        return float(v.mean()), float("nan")
    return float(v.mean()), float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))


# ====================================================================== fig 6.3
def fig6_3(ctx: RunContext) -> dict:
    """Peeling transferred to deformed pears (Fig. 6.3): variation of the action trajectories
    expressed in body-fixed Cartesian, cylindrical, spherical, K body-fixed and local frames."""
    from ..fields import OrientationField
    from ..geometry import shapes
    from ..geometry.deform import random_deformation
    from ..geometry.shapes import farthest_point_sampling
    from ..tasks import Peel, express_in_frames, rollout, start_position
    from ..viz.figures import action_stats_figure, errorbar_figure

    n_obj = 8 if ctx.quick else 50
    n_pts = 1500 if ctx.quick else 2500
    Ks = (1, 2, 5, 10, 20) if ctx.quick else (1, 2, 5, 10, 20, 50)
    T_len = 300
    base = shapes.pear(n_pts)
    reps: dict[str, list] = {"cartesian": [], "cylindrical": [], "spherical": [], "local (ours)": []}
    kreps: dict[tuple[str, int], list] = {(mode, K): [] for mode in ("nearest", "softmax") for K in Ks}
    strokes: dict[str, list] = {k: [] for k in reps}
    done = 0
    t0 = time.perf_counter()
    for i in range(n_obj):
        cloud = random_deformation(ctx.rng(i))(base)
        e = cloud.ends
        field = OrientationField(cloud, keypoints=(e[0], e[1]), beta=1000.0)
        pol = Peel(3, bidirectional=True, start=0.15, end=0.85, lift_height=0.008, side_step=0.008)
        tr = rollout(field, pol, start_position(field, 0.15, 0.015), step=0.0015, max_steps=4000, n_walks=256,
                     rng=ctx.rng(1000 + i))
        done += tr.done
        V = tr.velocities
        X = tr.positions[:-1]
        axis = e[1] - e[0]
        Rb = _body_frames(cloud.points, axis)
        per = {
            "cartesian": express_in_frames(V, Rb),
            "cylindrical": express_in_frames(V, _cylindrical(X, e[0], axis)),
            "spherical": express_in_frames(V, _spherical(X, cloud.points.mean(axis=0), axis)),
            "local (ours)": express_in_frames(V, tr.frames),
        }
        for k, A in per.items():
            reps[k].append(_resample(A, T_len))
            for s in _stroke_slices(tr):  # period-aligned statistics over the forward strokes
                if tr.progress[s[-1]] > tr.progress[s[0]]:
                    strokes[k].append(_resample(A[s], 100))
        # K body-fixed frames (the oracle discrete version of our field: our surface frames at
        # K farthest-point samples), nearest assignment and softmax blending (Eq. 6.10)
        for K in Ks:
            sel = farthest_point_sampling(cloud.points, K)
            Pk = cloud.points[sel]
            Fk = field.surface_frames[sel]
            d = np.linalg.norm(X[:, None, :] - Pk[None, :, :], axis=2)
            near = np.argmin(d, axis=1)
            kreps[("nearest", K)].append(_resample(express_in_frames(V, Fk[near]), T_len))
            Tmp = 0.1 * float(np.linalg.norm(axis))
            w = np.exp(-(d - d.min(axis=1, keepdims=True)) / Tmp)
            w /= w.sum(axis=1, keepdims=True)
            blended = np.einsum("tk,kji,tj->ti", w, Fk, V)  # sum_k w_k R_k^T v
            kreps[("softmax", K)].append(_resample(blended, T_len))
    elapsed = time.perf_counter() - t0

    def avg_std(lst):
        A = np.stack(lst)  # (n_obj, T, 3)
        return float(A.std(axis=0).mean())

    table = {k: avg_std(v) for k, v in reps.items()}
    stroke_table = {k: avg_std(v) for k, v in strokes.items() if v}
    ktable = {f"{mode} K={K}": avg_std(v) for (mode, K), v in kreps.items()}
    tnorm = np.linspace(0, 1, T_len)
    ctx.save_figure("fig6_3_actions.png", action_stats_figure(
        tnorm, {k: (np.stack(v).mean(axis=0), np.stack(v).std(axis=0)) for k, v in reps.items()},
        title=f"peeling actions over {n_obj} deformed pears"))
    ctx.save_figure("fig6_3_bodyframes.png", errorbar_figure(
        np.array(Ks, dtype=float),
        {mode: (np.array([ktable[f"{mode} K={K}"] for K in Ks]), np.zeros(len(Ks))) for mode in ("nearest", "softmax")},
        xlabel="number of body-fixed frames K", ylabel="average std of actions",
        title=f"ours (continuous field): {table['local (ours)']:.3f}"))
    ctx.save_json("fig6_3_table.json", {"full": table, "per_stroke": stroke_table, "body_frames": ktable})
    return {"n_objects": n_obj, "n_done": int(done), "avg_std": table, "avg_std_per_stroke": stroke_table,
            "avg_std_body_frames": ktable, "elapsed_s": elapsed,
            "ours_lowest": bool(table["local (ours)"] <= min(table.values()))}


# ====================================================================== fig B.4
def figB_4(ctx: RunContext) -> dict:
    """Peeling a progressively bent capsule (Fig. B.4, App. B.2.1): peeled and over-peeled area
    versus the number of peels, ours (x-axis streamlines of the diffused field, beta = 1000)
    against the axis-symmetric baseline (half-planes about the tip-to-tip axis intersected with
    the surface, every intersection point counted as peeled). Tool width = circumference / 8,
    so 8 peels can cover the tube exactly; the area is measured on the tube body (the
    centreline's middle 84 %) with 30k area-uniform samples; 95 % confidence intervals over
    random samplings and start angles."""
    from ..fields import OrientationField
    from ..geometry import shapes
    from ..spatial import KDTree
    from ..tasks.peel_area import axis_symmetric_peel_paths, field_peel_paths, peel_coverage
    from ..viz.figures import errorbar_figure

    r, L = 0.02, 0.15
    width = 2.0 * np.pi * r / 8.0
    curvatures = (0.0, 10.0, 30.0) if ctx.quick else (0.0, 5.0, 10.0, 20.0, 30.0)
    n_peels = (2, 4, 6, 8, 10, 12) if ctx.quick else tuple(range(1, 13))
    n_seeds = 3 if ctx.quick else 6
    n_field = 2500 if ctx.quick else 4000
    n_dense = 15000 if ctx.quick else 30000
    raw: dict[str, dict] = {}
    for k in curvatures:
        per: dict[str, dict[str, dict[int, list[float]]]] = {
            m: {q: {n: [] for n in n_peels} for q in ("peeled", "overpeeled")} for m in ("ours", "baseline")}
        for seed in range(n_seeds):
            def run(k=k, seed=seed):
                g = ctx.rng(seed, int(round(10 * k)))
                c = shapes.bent_capsule(n_field, radius=r, length=L, curvature=k, rng=g)
                dense = shapes.bent_capsule(n_dense, radius=r, length=L, curvature=k, rng=g)
                cl = dense.landmarks["centerline"]  # 65 samples over the arc
                _, j = KDTree(cl).query(dense.points, k=1)
                region = (np.asarray(j) >= 5) & (np.asarray(j) <= cl.shape[0] - 6)
                e = c.ends
                f = OrientationField(c, keypoints=(e[0], e[1]), beta=1000.0)
                theta0 = float(g.uniform(0.0, 2.0 * np.pi))
                out = {}
                for n in n_peels:
                    ours = peel_coverage(field_peel_paths(f, n, theta0=theta0, step=0.001), dense.points, width,
                                         region=region)
                    base = peel_coverage(axis_symmetric_peel_paths(dense.points, e[0], e[1], n, theta0=theta0),
                                         dense.points, width, region=region, polyline=False)
                    out[n] = (ours.peeled, ours.overpeeled, base.peeled, base.overpeeled)
                return out

            res = ctx.cached(f"figB4_k{k:g}_s{seed}_n{n_field}", run)
            for n in n_peels:
                a, b, c_, d = res[n] if n in res else res[str(n)]
                per["ours"]["peeled"][n].append(a)
                per["ours"]["overpeeled"][n].append(b)
                per["baseline"]["peeled"][n].append(c_)
                per["baseline"]["overpeeled"][n].append(d)
        raw[f"{k:g}"] = per
        series = {}
        for m in ("ours", "baseline"):
            for q in ("peeled", "overpeeled"):
                ms = np.array([_ci95(per[m][q][n]) for n in n_peels])
                series[f"{m} {q}"] = (100 * ms[:, 0], 100 * np.nan_to_num(ms[:, 1]))
        ctx.save_figure(f"figB_4_curvature_{k:g}.png", errorbar_figure(
            np.array(n_peels, dtype=float), series, xlabel="number of peels", ylabel="area of the tube body [%]",
            title=f"capsule bent to curvature {k:g} /m (r k = {r * k:.2f})", logx=False))
    table = {kk: {m: {q: {str(n): dict(zip(("mean", "ci95"), _ci95(by_n[n]))) for n in n_peels}
                      for q, by_n in by_q.items()}
                  for m, by_q in perk.items()} for kk, perk in raw.items()}
    # the checks of the issue: straight capsule, ours = baseline; highest curvature, ours = straight
    straight, bent = f"{curvatures[0]:g}", f"{curvatures[-1]:g}"

    def mean(kk, m, n):
        return float(np.mean(raw[kk][m]["peeled"][n]))

    full = [n for n in n_peels if n * width <= 2.0 * np.pi * r + 1e-12]  # peels that do not have to overlap
    straight_gap = max(abs(mean(straight, "ours", n) - mean(straight, "baseline", n)) / mean(straight, "baseline", n)
                       for n in n_peels)
    # A single peel's area depends on where round the bent tube it runs (a strip at angle phi
    # from the outer side has length L (1 + r k cos phi)); only its average over the random
    # start angle equals the straight one. From two evenly spaced peels on the cos terms cancel,
    # so the comparison with the straight capsule is made for n >= 2 (n = 1 is reported apart).
    multi = [n for n in n_peels if n >= 2]
    ours_drop = max(1.0 - mean(bent, "ours", n) / mean(straight, "ours", n) for n in multi)
    base_drop = max(1.0 - mean(bent, "baseline", n) / mean(straight, "baseline", n) for n in multi)
    single = {m: {kk: dict(zip(("mean", "ci95"), _ci95(raw[kk][m]["peeled"][1]))) for kk in raw}
              for m in ("ours", "baseline")} if 1 in n_peels else None
    ctx.save_json("figB_4_table.json", {"width_m": width, "radius_m": r, "length_m": L, "n_seeds": n_seeds,
                                        "area_fraction": table})
    lines = ["curvature [1/m]\tpeels\tours peeled [%]\tours over-peeled [%]\tbaseline peeled [%]\tbaseline over-peeled [%]"]
    for kk in raw:
        for n in n_peels:
            cells = []
            for m in ("ours", "baseline"):
                for q in ("peeled", "overpeeled"):
                    mu, ci = _ci95(raw[kk][m][q][n])
                    cells.append(f"{100 * mu:.1f} +- {100 * ci:.1f}")
            lines.append(f"{kk}\t{n}\t" + "\t".join(cells))
    ctx.save_text("figB_4_table.tsv", "\n".join(lines) + "\n")
    return {"curvatures_per_m": list(curvatures), "n_peels": list(n_peels), "n_seeds": n_seeds, "width_m": width,
            "peels_without_forced_overlap": full,
            "straight_max_relative_gap_ours_vs_baseline": straight_gap,
            "ours_max_relative_drop_at_highest_curvature": ours_drop,
            "single_peel_area": single,
            "baseline_max_relative_drop_at_highest_curvature": base_drop,
            "straight_equal_within_2pct": bool(straight_gap <= 0.02),
            "ours_within_5pct_of_straight": bool(ours_drop <= 0.05),
            "baseline_drops": bool(base_drop > 0.05)}


# ====================================================================== fig 6.5
def fig6_5(ctx: RunContext) -> dict:
    """Robustness to topological, geometric and keypoint noise versus diffusion time (Fig. 6.5):
    RMSE of x-axis streamlines against the noise-free reference **at the same beta** (so that a
    small beta is not penalised for differing from the long-time field; the noise-free fields
    alone differ by a few mm between beta = 1 and 1000).

    The trend over all betas is the Theil-Sen slope of the RMSE against log10(beta) over every
    trial, with its 95 % confidence interval (robust to the rare lost streamline); "falls" /
    "rises" means the interval excludes zero, otherwise "flat". Per beta: mean, std, 95 %
    Student-t interval and median.

    Topological noise keeps the half of the cloud that the camera sees *around the worked
    side*: the cutting plane's normal is flipped so that the start point lies on the kept side
    of the tube (measured about its nearest centreline point; the earlier test against the
    global centroid was dominated by the banana's bend and often left the start point at the
    cut edge). The old rule is kept as one more noise kind, "half only, side by centroid (old
    rule)": there the start point often lies near the cut edge, and the longer the diffusion the
    more the streamline drifts round the tube towards the middle of the kept half (the long-time
    field follows the global shape of what is left, not of the whole banana), so its RMSE rises
    with beta — missing geometry that smoothing cannot restore (Sec. 6.3.4).

    The azimuth of the trajectory about the centreline, relative to the kept half's centre
    direction, is recorded per kind and beta as ``azimuth_drift_deg``: the angle between the
    radial direction at the middle of the trajectory and the kept half's centre direction, minus
    the same angle for the reference (negative: the path moved towards the middle of the kept
    half)."""
    from scipy import stats

    from ..fields import OrientationField
    from ..fields.streamline import surface_streamline, trajectory_rmse
    from ..geometry import shapes
    from ..geometry.noise import gaussian_noise, perturb_keypoints, random_holes, remove_half
    from ..spatial import KDTree
    from ..viz.figures import errorbar_figure

    n_trials = 5 if ctx.quick else 50
    betas = (1.0, 10.0, 100.0, 1000.0)
    base = shapes.banana(2000 if ctx.quick else 3000)
    e: Any = base.ends  # a banana always has its two ends
    ref_fields = {b: OrientationField(base, keypoints=(e[0], e[1]), beta=b) for b in betas}
    x0 = base.points[int(np.argmin(np.abs(ref_fields[1000.0].progress - 0.05)))]
    refs = {b: surface_streamline(ref_fields[b], x0, end=0.95, step=0.003) for b in betas}
    ref_spread = {str(b): 1e3 * trajectory_rmse(refs[b], refs[1000.0]) for b in betas}
    cl = base.landmarks["centerline"]
    x0_radial = x0 - cl[int(KDTree(cl).query(x0[None, :], k=1)[1][0])]
    axis = (e[1] - e[0]) / np.linalg.norm(e[1] - e[0])
    kinds = ("topological (half + 10 holes)", "half only", "half only, side by centroid (old rule)",
             "holes only (10 x 5 mm)", "geometric (3 mm)", "keypoints (20 mm)")
    results: dict[str, dict[float, list]] = {k: {b: [] for b in betas} for k in kinds}
    angles: dict[float, list] = {b: [] for b in betas}
    drift: dict[str, dict[float, list]] = {k: {b: [] for b in betas} for k in kinds if "half" in k}
    cl_tree = KDTree(cl)

    def azimuth(T, v):
        _, j = cl_tree.query(T, k=1)
        rad = T - cl[np.asarray(j)]  # normal to the local centreline tangent on the tube body
        return np.degrees(np.arccos(np.clip((rad @ v) / np.linalg.norm(rad, axis=1), -1.0, 1.0)))

    for trial in range(n_trials):
        for kind in kinds:
            rng = ctx.rng(trial, kinds.index(kind))
            kp = (e[0], e[1])
            if kind.startswith("topological") or kind.startswith("half"):
                v = rng.normal(size=3)
                v -= (v @ axis) * axis  # a side view: both ends stay visible
                v /= np.linalg.norm(v)
                side = (x0 - base.points.mean(axis=0)) if "old rule" in kind else x0_radial
                if v @ side < 0:
                    v = -v  # the camera sees the side being worked on
                cloud = remove_half(base, normal=v)
                if kind.startswith("topological"):
                    cloud = random_holes(cloud, 10, 0.005, rng)
            elif kind.startswith("holes"):
                cloud = random_holes(base, 10, 0.005, rng)
            elif kind.startswith("geometric"):
                cloud = gaussian_noise(base, 0.003, rng)
            else:
                idx = perturb_keypoints(base, e, 0.02, rng)
                cloud, kp = base, (int(idx[0]), int(idx[1]))
            for b in betas:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    f = OrientationField(cloud, keypoints=kp, beta=b, disconnected="keypoint_piece",
                                         snap_tolerance=0.05)
                T = surface_streamline(f, x0, end=0.95, step=0.003)
                results[kind][b].append(trajectory_rmse(T, refs[b]))
                if kind in drift:  # angle from the kept half's centre at mid-trajectory, minus the reference's
                    a, ar = azimuth(T, v), azimuth(refs[b], v)
                    drift[kind][b].append(float(a[a.size // 2] - ar[ar.size // 2]))
                if kind.startswith("geometric"):
                    x = f.surface_frames[:, :, 0]
                    angles[b].append(float(np.degrees(np.arccos(np.clip(
                        np.einsum("ij,ij->i", x, ref_fields[b].surface_frames[:, :, 0]), -1, 1))).mean()))

    def row(v):
        mu, ci = _ci95(v)
        return {"mean_mm": 1e3 * mu, "std_mm": 1e3 * float(np.std(v)), "ci95_mm": 1e3 * ci,
                "median_mm": 1e3 * float(np.median(v))}

    table = {k: {str(b): row(v) for b, v in r.items()} for k, r in results.items()}
    trend: dict[str, dict[str, Any]] = {}
    for k, r in results.items():
        xs = np.concatenate([np.full(len(r[b]), np.log10(b)) for b in betas])
        ys = 1e3 * np.concatenate([np.asarray(r[b]) for b in betas])
        slope, _, lo, hi = stats.theilslopes(ys, xs, alpha=0.95)
        verdict = "falls" if hi < 0 else "rises" if lo > 0 else "flat"
        trend[k] = {"slope_mm_per_decade": float(slope), "ci95": [float(lo), float(hi)], "trend": verdict,
                    "thesis": "falls", "holds": verdict == "falls"}
    ang_tab = {str(b): dict(zip(("mean_deg", "ci95_deg"), _ci95(a))) for b, a in angles.items()}
    xs = np.concatenate([np.full(len(angles[b]), np.log10(b)) for b in betas])
    sl, _, lo, hi = stats.theilslopes(np.concatenate([angles[b] for b in betas]), xs, alpha=0.95)
    ang_trend = {"slope_deg_per_decade": float(sl), "ci95": [float(lo), float(hi)],
                 "trend": "falls" if hi < 0 else "rises" if lo > 0 else "flat"}
    ctx.save_figure("fig6_5_rmse.png", errorbar_figure(
        np.array(betas), {k: (1e3 * np.array([np.mean(r[b]) for b in betas]),
                              np.nan_to_num(1e3 * np.array([_ci95(r[b])[1] for b in betas])))
                          for k, r in results.items()},
        xlabel="diffusion time beta (tau = beta h^2)", ylabel="trajectory RMSE [mm] (mean, 95% CI)",
        title=f"banana, {n_trials} trials; reference = clean field at the same beta"))
    out = {"n_trials": n_trials, "reference": "noise-free field at the same beta", "rmse": table,
           "trend": trend, "falls_with_beta": {k: t["trend"] == "falls" for k, t in trend.items()},
           "reference_spread_vs_beta1000_mm": ref_spread,
           "geometric_noise_x_angle_deg": ang_tab, "geometric_noise_x_angle_trend": ang_trend,
           "azimuth_drift_deg": {k: {str(b): dict(zip(("mean", "ci95"), _ci95(v))) for b, v in r.items()}
                                 for k, r in drift.items()}}
    ctx.save_json("fig6_5_table.json", out)
    lines = ["noise\tbeta\tmean [mm]\t95% CI [mm]\tmedian [mm]"]
    for k, rows_k in table.items():
        for b_s, cell in rows_k.items():
            lines.append(f"{k}\t{b_s}\t{cell['mean_mm']:.2f}\t{cell['ci95_mm']:.2f}\t{cell['median_mm']:.2f}")
        tk = trend[k]
        lo_hi = tk["ci95"]
        lines.append(f"{k}\ttrend\t{tk['slope_mm_per_decade']:+.2f} mm/decade\t[{lo_hi[0]:+.2f}, "
                     f"{lo_hi[1]:+.2f}]\t{tk['trend']} (thesis: falls)")
    ctx.save_text("fig6_5_table.tsv", "\n".join(lines) + "\n")
    return out


# ====================================================================== App. B.2.3
def _banana_field(quick: bool):
    from ..fields import OrientationField
    from ..geometry import shapes

    return OrientationField(shapes.banana(2000 if quick else 6000), keypoints="auto", beta=1000.0)


def _slice(field, n: int, methods, seed: int):
    from ..fields import compare_on_slice

    P = field.cloud.points
    c = 0.5 * (P.max(axis=0) + P.min(axis=0))
    ext = 0.5 * float((P.max(axis=0) - P.min(axis=0))[[0, 2]].max()) + 0.03
    return compare_on_slice(field, c, [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], ext, n, n_walks=256, rng=seed, methods=methods)


def figB_5(ctx: RunContext) -> dict:
    """Nearest-frame baseline vs workspace diffusion (Fig. B.5): neighbour angles of the local
    x-axes on the banana's plane of symmetry (thesis: ~1.5x rougher)."""
    from ..viz.figures import deviation_maps_figure

    field = _banana_field(ctx.quick)
    cmp = _slice(field, 20 if ctx.quick else 60, ("orientation diffusion", "nearest frame"), ctx.seed)
    ctx.save_figure("figB_5_deviation.png", deviation_maps_figure(cmp.maps, title="neighbour angle of local x-axes"))
    return {"table_deg": cmp.table(), "nearest_over_ours": cmp.ratio("nearest frame"), "grid": int(cmp.points.shape[0])}


def figB_6(ctx: RunContext) -> dict:
    """Vector-projection baseline (Fig. B.6): spurious sources / sinks (Poincare index away from
    the keypoints) against the diffused field, on shapes where the straight-line direction to
    the keypoints becomes normal to the surface."""
    from ..fields import OrientationField, find_singularities, vector_projection_frames
    from ..geometry import shapes

    n = 2500 if ctx.quick else 6000
    cases = {
        "T-shape (left tip -> bottom tip)": (lambda: shapes.t_shape(n),
                                             lambda c: (c.landmarks["tips"][0], c.landmarks["tips"][2])),
        "bent capsule (curvature 30 /m)": (lambda: shapes.bent_capsule(n, curvature=30.0, rng=1),
                                           lambda c: (c.ends[0], c.ends[1])),
        "banana": (lambda: shapes.banana(n), lambda c: (c.ends[0], c.ends[1])),
        "pear": (lambda: shapes.pear(n), lambda c: (c.ends[0], c.ends[1])),
    }
    out = {}
    for name, (make, kp) in cases.items():
        c = make()
        f = OrientationField(c, keypoints=kp(c), beta=1000.0)
        ours = find_singularities(c.points, f.surface_frames[:, :, 0], c.normals, keypoints=f.keypoint_positions)
        Fv, _ = vector_projection_frames(f)
        vp = find_singularities(c.points, Fv[:, :, 0], c.normals, keypoints=f.keypoint_positions)
        out[name] = {"ours_spurious": ours.n_spurious, "ours_total": ours.n_total,
                     "vector_projection_spurious": vp.n_spurious, "vector_projection_total": vp.n_total}
    return {"singularities": out}


def figB_7(ctx: RunContext) -> dict:
    """Euclidean-diffusion baseline on a T-shape (Fig. B.7): alignment of the x-axes with the
    geodesic direction to the goal, overall and in the concave crease."""
    from ..diffusion.geodesic import GeodesicSolver
    from ..fields import OrientationField, euclidean_diffusion_frames
    from ..geometry import shapes
    from ..viz.figures import field_figure

    c = shapes.t_shape(2500 if ctx.quick else 6000)
    tips = c.landmarks["tips"]
    f = OrientationField(c, keypoints=(tips[0], tips[2]), beta=1000.0)
    Fe, _ = euclidean_diffusion_frames(f)
    d = GeodesicSolver(c).distance(f.keypoints.goal)
    g = -surface_gradient_operator(c).apply(d)
    g -= np.einsum("ij,ij->i", g, c.normals)[:, None] * c.normals
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
    crease = np.linalg.norm(c.points, axis=1) < 0.035
    res = {}
    for name, F in (("ours", f.surface_frames), ("euclidean diffusion", Fe)):
        cs = np.einsum("ij,ij->i", F[:, :, 0], g)
        res[name] = {"mean_cos_all": float(cs.mean()), "mean_cos_crease": float(cs[crease].mean()),
                     "fraction_against_geodesic": float(np.mean(cs < 0))}
        ctx.save_figure(f"figB_7_{name.split()[0]}.png", field_figure(
            c.points, F, keypoints=f.keypoint_positions, title=f"T-shape: {name}", view=(10, -90)))
    return {"alignment": res}


def tableB_1(ctx: RunContext) -> dict:
    """Table B.1: smoothness (mean / std / max neighbour angle of the x-axes on a slice) of
    orientation diffusion and orthonormalised vector diffusion (SVD, Z-fixed)."""
    from ..viz.figures import deviation_maps_figure

    field = _banana_field(ctx.quick)
    cmp = _slice(field, 16 if ctx.quick else 60,
                 ("orientation diffusion", "vector diffusion (SVD)", "vector diffusion (Z-fixed)"), ctx.seed)
    rows = ["method\tmean [deg]\tstd [deg]\tmax [deg]"]
    for k, s in cmp.stats.items():
        rows.append(f"{k}\t{s.mean:.2f}\t{s.std:.2f}\t{s.max:.2f}")
    ctx.save_text("tableB_1.tsv", "\n".join(rows) + "\n")
    ctx.save_figure("tableB_1_deviation.png", deviation_maps_figure(cmp.maps))
    return {"table_deg": cmp.table(), "thesis_deg": {"orientation diffusion": 6.25, "vector diffusion (SVD)": 7.12,
                                                     "vector diffusion (Z-fixed)": 9.80}}


def tableB_3(ctx: RunContext) -> dict:
    """Table B.3: computation times at 3k / 6k / 12k points (Laplacian, factorisation, surface
    diffusion, WoS per query at 256 walks), on this machine."""
    from .timing import banana_points, preprocessing_timings, timeit

    rows = {}
    for n in ((3000, 6000) if ctx.quick else (3000, 6000, 12000)):
        P = banana_points(n)
        t, field = preprocessing_timings(P)
        u0 = field.keypoints.initial_condition(field.n_points)
        solve = timeit(lambda: field.solver.solve(u0), repeat=20)
        rng = np.random.default_rng(0)
        sel = rng.choice(n, 50, replace=False)
        X = field.cloud.points[sel] + 0.02 * field.cloud.normals[sel]
        field.scene.query(X[:2], rng=0)
        wos = timeit(lambda: field.scene.query(X, n_walks=256, rng=1), repeat=3) / 50
        rows[str(n)] = {"laplacian_ms": 1e3 * t["laplacian"], "factorisation_ms": 1e3 * t["factorisation"],
                        "surface_diffusion_ms": 1e3 * solve, "wos_ms_per_query": 1e3 * wos,
                        "normals_ms": 1e3 * t["normals"], "boundary_ms": 1e3 * t["boundary"],
                        "keypoints_ms": 1e3 * t["keypoints"], "surface_frames_ms": 1e3 * t["surface_frames"],
                        "total_preprocessing_ms": 1e3 * sum(t.values())}
    lines = ["points\tLaplacian\tFactorization\tSurface diffusion\tWoS (256 walks)"]
    for size, r in rows.items():
        lines.append(f"{size}\t{r['laplacian_ms']:.0f} ms\t{r['factorisation_ms']:.0f} ms"
                     f"\t{r['surface_diffusion_ms']:.2f} ms\t{r['wos_ms_per_query']:.2f} ms")
    ctx.save_text("tableB_3.tsv", "\n".join(lines) + "\n")
    return {"rows": rows, "thesis": {"3000": [58, 10, 0.3, 4], "6000": [133, 27, 0.6, 7], "12000": [244, 44, 1.1, 26]}}


EXPERIMENTS = {
    "fig6.3": fig6_3,
    "figB.4": figB_4,
    "fig6.5": fig6_5,
    "figB.5": figB_5,
    "figB.6": figB_6,
    "figB.7": figB_7,
    "tableB.1": tableB_1,
    "tableB.3": tableB_3,
}
