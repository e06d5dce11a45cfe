"""Experiments of Sec. 6.3.3 (Fig. 6.4B-C): uses of the orientation fields by other controllers.

* ``fig6.4b`` teleoperation mapped into local frames: a scripted operator (written to and
  read back from a recorded input file) approaches a bent capsule along z, slides along x and
  along y; distance-tracking errors and the progress drift of the y slide;
* ``fig6.4c`` batch iLQR with costs from the field, cold start (zero controls) versus the
  geodesic-shooting warm start (following local x), iterations to converge over 50 starts
  (``--quick``: 12).
"""

from __future__ import annotations

import numpy as np

from . import RunContext

__all__ = ["EXPERIMENTS", "scripted_operator"]


def scripted_operator(speed: float = 0.03, dt: float = 0.02, approach_s: float = 0.5, slide_s: float = 1.5,
                      side_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(t, twists)`` of a scripted operator: approach (-z) for ``approach_s`` seconds, slide
    along +x for ``slide_s``, then along +y for ``side_s`` (one sample per switch, held)."""
    t = np.array([0.0, approach_s, approach_s + slide_s, approach_s + slide_s + side_s - dt])
    V = np.zeros((4, 6))
    V[0, 2] = -speed
    V[1, 0] = speed
    V[2, 1] = speed
    return t, V


def _bootstrap_median_ci(v, rng, n: int = 2000) -> list[float]:
    v = np.asarray(v, dtype=np.float64)
    m = np.median(rng.choice(v, size=(n, v.size), replace=True), axis=1)
    return [float(np.percentile(m, 2.5)), float(np.percentile(m, 97.5))]


def fig6_4b(ctx: RunContext) -> dict:
    """Teleoperation in local frames (Fig. 6.4B) on a sphere and a bent capsule."""
    from ..fields import OrientationField
    from ..geometry import shapes
    from ..tasks.controller import start_position
    from ..tasks.teleop import load_twists, resample_twists, save_twists, teleoperate

    dt = 0.02
    t, V = scripted_operator(dt=dt)
    path = ctx.out_dir / "operator.csv"
    save_twists(path, t, V)
    ctx.files.append(path.name)
    t2, V2 = load_twists(path)
    U = resample_twists(t2, V2, dt)
    n = 800 if ctx.quick else 2000
    R = 0.05
    objs = {
        "sphere": OrientationField(shapes.sphere(n, radius=R), keypoints=(np.array([0, 0, -R]), np.array([0, 0, R]))),
        "bent_capsule": OrientationField(shapes.bent_capsule(n), keypoints="auto"),
    }
    rows = {}
    lines = ["object  steps  x_max_err_mm  x_rmse_mm  y_max_err_mm  y_rmse_mm  y_progress_drift  path_m"]
    for i, (name, f) in enumerate(objs.items()):
        x0 = start_position(f, 0.3, 0.03)
        tr = teleoperate(f, x0, U, dt=dt, rng=ctx.rng(i))
        s = tr.summary()
        rows[name] = s
        ctx.save_npz(f"fig6_4b_{name}.npz", positions=tr.positions, frames=tr.frames, distance=tr.distance,
                     commanded=tr.commanded_distance, inputs=tr.inputs)
        lines.append(f"{name:12s} {s['n_steps']:5d}  {1e3 * s['x_distance_max_abs_m']:12.3f}"
                     f"  {1e3 * s['x_distance_rmse_m']:9.3f}"
                     f"  {1e3 * s['y_distance_max_abs_m']:12.3f}  {1e3 * s['y_distance_rmse_m']:9.3f}"
                     f"  {s['y_progress_drift_max']:16.4f}  {s['path_length_m']:6.3f}")
    ctx.save_text("fig6_4b_table.txt", "\n".join(lines) + "\n")
    return {"dt_s": dt, "input_file": path.name, "objects": rows, "table": lines}


def _ilqr_starts(field, n: int, rng) -> np.ndarray:
    p = field.progress
    cand = np.flatnonzero((p > 0.05) & (p < 0.3))
    i = rng.choice(cand, n, replace=cand.size < n)
    h = rng.uniform(0.005, 0.02, n)
    return field.cloud.points[i] + field.cloud.normals[i] * h[:, None]


def fig6_4c(ctx: RunContext) -> dict:
    """Batch iLQR (Fig. 6.4C v): iterations to converge from a cold start (zero controls) and
    from the geodesic-shooting warm start, over 50 starts (quick: 12) on a bent capsule; plus
    the same problem with a spherical obstacle on the way (Fig. 6.4C ii)."""
    from ..fields import OrientationField
    from ..geometry import shapes
    from ..geometry.primitives import Sphere
    from ..tasks.ilqr import FieldCost, batch_ilqr, follow_warm_start
    from ..tasks.smooth import SmoothedSurface

    B = 12 if ctx.quick else 50
    T, dt = 60, 0.1
    f = OrientationField(shapes.bent_capsule(1000 if ctx.quick else 1500), keypoints="auto")
    surf = SmoothedSurface(f)
    x0 = _ilqr_starts(f, B, ctx.rng(0))
    cost = FieldCost(d_cmd=0.01, target=0.9)
    U_warm = follow_warm_start(f, x0, T, dt=dt, speed=0.03, d_cmd=cost.d_cmd, target=cost.target, rng=ctx.rng(1),
                               surface=surf)
    runs = {"cold": batch_ilqr(surf, x0, np.zeros((B, T, 3)), cost, dt=dt, max_iter=100),
            "warm": batch_ilqr(surf, x0, U_warm, cost, dt=dt, max_iter=100)}
    rows = {}
    lines = ["start  median_iter  95%CI_median  iter_to_1%_of_final  converged  stalled  cost0_median  cost_median  "
             "final_progress_median  distance_rmse_mm_median  monotone"]
    for i, (name, r) in enumerate(runs.items()):
        hist = r.cost_history
        within = hist <= 1.01 * r.cost[:, None]
        to1 = np.argmax(within, axis=1)  # a-posteriori: first iteration within 1% of the final cost
        mono = bool(np.all(np.diff(hist, axis=1) <= 1e-12 * np.abs(hist[:, :-1]) + 1e-15))
        drms = np.sqrt(np.mean((r.distance[:, 1:] - cost.d_cmd) ** 2, axis=1))
        rows[name] = {
            "iterations": r.iterations.tolist(), "median_iterations": float(np.median(r.iterations)),
            "median_ci95": _bootstrap_median_ci(r.iterations, ctx.rng(10 + i)),
            "median_iterations_to_1pct_of_final_cost": float(np.median(to1)),
            "converged": int(r.converged.sum()), "stalled": int(r.stalled.sum()),
            "median_initial_cost": float(np.median(hist[:, 0])), "median_final_cost": float(np.median(r.cost)),
            "median_final_progress": float(np.median(r.progress[:, -1])),
            "median_distance_rmse_mm": 1e3 * float(np.median(drms)), "costs_monotone": mono,
        }
        q = rows[name]
        lines.append(f"{name:5s}  {q['median_iterations']:11.1f}"
                     f"  [{q['median_ci95'][0]:4.1f}, {q['median_ci95'][1]:4.1f}]"
                     f"  {q['median_iterations_to_1pct_of_final_cost']:19.1f}  {q['converged']:4d}/{B:<4d}"
                     f"  {q['stalled']:7d}  {q['median_initial_cost']:12.3f}  {q['median_final_cost']:11.3f}"
                     f"  {q['median_final_progress']:21.3f}"
                     f"  {q['median_distance_rmse_mm']:23.3f}  {mono}")
    # obstacle (Fig. 6.4C ii): a sphere on the mid-section, 1 cm clearance
    mid = f.cloud.points[int(np.argmin(np.abs(f.progress - 0.6)))]
    obst = Sphere(mid, 0.012)
    cost_o = FieldCost(d_cmd=0.01, target=0.9, obstacles=[obst], margin=0.005)
    ro = batch_ilqr(surf, x0, U_warm, cost_o, dt=dt, max_iter=100)
    clear = obst.signed_distance(ro.states.reshape(-1, 3)).reshape(B, T + 1).min(axis=1)
    rows["warm_with_obstacle"] = {
        "median_iterations": float(np.median(ro.iterations)), "converged": int(ro.converged.sum()),
        "min_clearance_mm": 1e3 * float(clear.min()), "median_min_clearance_mm": 1e3 * float(np.median(clear)),
        "median_final_progress": float(np.median(ro.progress[:, -1])),
    }
    lines.append(f"obstacle (warm): median_iter {rows['warm_with_obstacle']['median_iterations']:.1f}, converged "
                 f"{ro.converged.sum()}/{B}, min clearance {1e3 * clear.min():.2f} mm (margin 5 mm)")
    ratio = rows["warm"]["median_iterations"] / max(rows["cold"]["median_iterations"], 1e-12)
    lines.append(f"warm/cold median iterations: {ratio:.2f} (thesis: warm typically 1 iteration)")
    ctx.save_text("fig6_4c_table.txt", "\n".join(lines) + "\n")
    ctx.save_npz("fig6_4c_trajectories.npz", cold=runs["cold"].states, warm=runs["warm"].states, obstacle=ro.states,
                 warm_start=np.concatenate([x0[:, None, :], x0[:, None, :] + dt * np.cumsum(U_warm, axis=1)], axis=1))
    return {"n_starts": B, "horizon": T, "dt_s": dt, "runs": rows, "warm_over_cold_median_iterations": ratio,
            "table": lines}


EXPERIMENTS = {"fig6.4b": fig6_4b, "fig6.4c": fig6_4c}
