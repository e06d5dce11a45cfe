"""Experiments of Sec. 6.3.3 (Fig. 6.4B-C): uses of the orientation fields by other controllers.

* ``fig6.4b`` teleoperation mapped into local frames: a scripted operator (written to and
  read back from a recorded input file) approaches a bent capsule along z, slides along x and
  along y; distance-tracking errors and the progress drift of the y slide;
* ``fig6.4c`` batch iLQR with costs from the field, cold start (zero controls) versus the
  geodesic-shooting warm start (following local x), iterations to converge over 50 starts
  (``--quick``: 12);
* ``fig6.4d`` PPO in local frames versus a body frame on a 2-D circle (behaviour-cloning
  pretraining on 10 demonstrations, then PPO), zero-shot transfer to a rectangle and a 3-D
  cloud; needs the ``rl`` extra and reports itself skipped without it;
* ``fig6.6d`` a scoop-lift-carry-pour script in one scene of two bowl clouds, a carry plane and a
  lift line, with each phase's goal;
* ``figB.8`` clutter and occlusion (App. B.2.4): a distractor touching a banana (one connected
  cloud) barely moves the x-streamline; an occluder cutting the banana in two splits the
  keypoints onto different pieces, which is reported and refused.
"""

from __future__ import annotations

from typing import Any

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
    from the geodesic-shooting warm start, over 50 starts (quick: 12) on a bent capsule, with
    the field (costs and shooting) at beta = 10 (x follows geodesics, Sec. 6.2.2) and at
    beta = 1000 (x follows the global symmetry); plus the beta = 10 problem with a spherical
    obstacle on the way (Fig. 6.4C ii)."""
    from ..fields import OrientationField
    from ..geometry import shapes
    from ..geometry.primitives import Sphere
    from ..tasks.ilqr import FieldCost, batch_ilqr, follow_warm_start
    from ..tasks.smooth import SmoothedSurface

    B = 12 if ctx.quick else 50
    T, dt = 60, 0.1
    cloud = shapes.bent_capsule(1000 if ctx.quick else 1500)
    cost = FieldCost(d_cmd=0.01, target=0.9)
    runs = {}
    for beta in (10.0, 1000.0):
        f = OrientationField(cloud, keypoints="auto", beta=beta)
        surf = SmoothedSurface(f)
        x0 = _ilqr_starts(f, B, ctx.rng(0))
        U_w = follow_warm_start(f, x0, T, dt=dt, speed=0.03, d_cmd=cost.d_cmd, target=cost.target, rng=ctx.rng(1),
                                surface=surf)
        runs[f"cold b={beta:g}"] = batch_ilqr(surf, x0, np.zeros((B, T, 3)), cost, dt=dt, max_iter=100)
        runs[f"warm b={beta:g}"] = batch_ilqr(surf, x0, U_w, cost, dt=dt, max_iter=100)
        if beta == 10.0:
            f10, surf10, x0_10, U_warm = f, surf, x0, U_w
    f, surf, x0 = f10, surf10, x0_10
    rows = {}
    lines = ["start           median_iter  95%CI_median  iter_to_1%_of_final  converged  stalled  cost0_median  "
             "cost_median  final_progress_median  distance_rmse_mm_median  monotone"]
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
        lines.append(f"{name:14s}  {q['median_iterations']:11.1f}"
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
    ratio = {str(b): rows[f"warm b={b:g}"]["median_iterations"] / max(rows[f"cold b={b:g}"]["median_iterations"], 1e-12)
             for b in (10.0, 1000.0)}
    lines.append(f"warm/cold median iterations: beta=10 {ratio['10.0']:.2f}, beta=1000 {ratio['1000.0']:.2f} "
                 "(thesis: warm typically 1 iteration)")
    ctx.save_text("fig6_4c_table.txt", "\n".join(lines) + "\n")
    ctx.save_npz("fig6_4c_trajectories.npz", cold=runs["cold b=10"].states, warm=runs["warm b=10"].states,
                 obstacle=ro.states,
                 warm_start=np.concatenate([x0[:, None, :], x0[:, None, :] + dt * np.cumsum(U_warm, axis=1)], axis=1))
    return {"n_starts": B, "horizon": T, "dt_s": dt, "runs": rows, "warm_over_cold_median_iterations": ratio,
            "table": lines}


def fig6_4d(ctx: RunContext) -> dict:
    """RL in local frames (Fig. 6.4D): train on a circle, transfer zero-shot."""
    from ..errors import MissingDependencyError
    from ..tasks.rl import Circle, CloudSurface, Polygon, evaluate_policy, require_rl, train_ppo

    try:
        require_rl()
    except MissingDependencyError as e:
        msg = f"fig6.4d skipped: {e}"
        ctx.save_text("fig6_4d_table.txt", msg + "\n")
        return {"skipped": True, "reason": str(e)}
    from ..fields import OrientationField
    from ..geometry import PointCloud, shapes

    steps = 4096 if ctx.quick else 200_000
    n_eval = 20 if ctx.quick else 100
    c = shapes.bent_capsule(1000 if ctx.quick else 2000, rng=ctx.rng(0))
    cloud = PointCloud(10.0 * c.points, normals=c.normals, name="bent_capsule_x10")  # the circle's scale (1 m)
    surfaces: dict[str, Any] = {"circle": Circle(1.0), "rectangle": Polygon.rectangle(2.0, 1.2),
                "cloud_3d": CloudSurface(OrientationField(cloud, keypoints="auto"))}
    rows: dict = {}
    curves = {}
    lines = ["frame  trained_on  eval_on     success  mean_return  mean_steps  mean_|d|_on_surface"]
    for k, frame in enumerate(("local", "body")):
        model, rets = train_ppo(surfaces["circle"], frame, total_timesteps=steps, seed=ctx.seed + k)
        curves[frame] = np.asarray(rets)
        rows[frame] = {"training_returns_first10": float(np.mean(rets[:10])) if rets else None,
                       "training_returns_last10": float(np.mean(rets[-10:])) if rets else None, "eval": {}}
        for name, S in surfaces.items():
            if frame == "body" and S.dim != 2:
                rows[frame]["eval"][name] = None  # the body-frame observation has no 3-D version
                lines.append(f"{frame:5s}  circle      {name:10s}  n/a (body-frame observation is 2-D)")
                continue
            ev = evaluate_policy(model, S, frame, n_episodes=n_eval, seed=ctx.seed + 100)
            rows[frame]["eval"][name] = ev
            lines.append(f"{frame:5s}  circle      {name:10s}  {ev['success_rate']:7.2f}  {ev['mean_return']:11.2f}"
                         f"  {ev['mean_steps']:10.1f}  {ev['mean_abs_distance_on_surface']:19.4f}")
    ctx.save_text("fig6_4d_table.txt", "\n".join(lines) + "\n")
    ctx.save_npz("fig6_4d_training_returns.npz", **curves)
    return {"timesteps_per_policy": steps, "eval_episodes": n_eval, "pretraining_demos": 10, "runs": rows,
            "table": lines}


def fig6_6d(ctx: RunContext) -> dict:
    """Scoop, lift, carry and pour in a scene of two bowls, a plane and a line (Fig. 6.6D)."""
    from ..tasks.scenes import bowl_scene, scoop_lift_carry_pour

    bs = bowl_scene(800 if ctx.quick else 2000, rng=ctx.rng(0))
    run = scoop_lift_carry_pour(bs, rng=ctx.rng(1))
    lines = ["phase  reached  goal"]
    for ph in ("scoop", "lift", "carry", "pour"):
        g = run.goals.get(ph, {})
        goal = ", ".join(f"{k}={v:.4g}" for k, v in g.items())
        lines.append(f"{ph:6s} {str(run.reached.get(ph, False)):7s}  {goal}")
    ctx.save_text("fig6_6d_table.txt", "\n".join(lines) + "\n")
    ctx.save_npz("fig6_6d_run.npz", positions=run.positions, orientations=run.orientations,
                 phases=np.array(run.phases), source=bs.source.points, target=bs.target.points)
    return {"done": run.done, "reached": run.reached, "goals": run.goals, "events": run.events, "table": lines}


def figB_8(ctx: RunContext) -> dict:
    """Clutter and occlusion (App. B.2.4, Fig. B.8A and C) on a banana."""
    import warnings

    from ..errors import GeometryError, HeatfieldsWarning
    from ..fields import OrientationField
    from ..fields.streamline import surface_streamline, trajectory_rmse
    from ..geometry import PointCloud, shapes
    from ..tasks.scenes import piece_report

    base = shapes.banana(1500 if ctx.quick else 3000, rng=ctx.rng(0))
    e = base.ends
    if e is None:  # the banana generator always sets its two ends
        raise GeometryError("the banana cloud has no 'ends' landmarks")
    ref_field = OrientationField(base, keypoints=(e[0], e[1]))
    x0 = base.points[int(np.argmin(np.abs(ref_field.progress - 0.05)))]
    ref = surface_streamline(ref_field, x0, end=0.95, step=0.003)
    P, N = base.points, base.normals
    mid = P[int(np.argmin(np.abs(ref_field.progress - 0.5)))]
    nmid = N[int(np.argmin(np.abs(ref_field.progress - 0.5)))]
    out: dict = {}
    # (A) clutter: a sphere resting against the banana's side, scanned as one cloud
    r = 0.02
    ball = shapes.sphere(600 if ctx.quick else 1200, radius=r, rng=ctx.rng(1))
    side = np.cross(nmid, (e[1] - e[0]) / np.linalg.norm(e[1] - e[0]))
    c = mid + (r + 0.5 * base.h) * side / np.linalg.norm(side)
    bp = ball.points - ball.points.mean(axis=0) + c
    clutter = PointCloud(np.vstack([P, bp]), normals=np.vstack([N, ball.normals]))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        rep_a = piece_report(clutter, (ref_field.keypoints.start, ref_field.keypoints.goal))
    f_a = OrientationField(clutter, keypoints=(e[0], e[1]), disconnected="keypoint_piece")
    tr_a = surface_streamline(f_a, x0, end=0.95, step=0.003)
    warned = [str(x.message) for x in w if issubclass(x.category, HeatfieldsWarning)]
    out["clutter"] = {"pieces": rep_a, "warnings": warned,
                      "streamline_rmse_mm": 1e3 * trajectory_rmse(tr_a, ref),
                      "reached_progress": float(f_a.progress[f_a.nearest_index(tr_a[-1:])][0])}
    # (C) occlusion: a cable across the midsection removes a band of points -> two pieces
    s = ref_field.progress
    keep = np.abs(s - 0.5) > 0.04
    occl = base.subset(np.flatnonzero(keep))
    remap = -np.ones(base.n_points, dtype=np.int64)
    remap[keep] = np.arange(int(keep.sum()))
    kp = (remap[ref_field.keypoints.start], remap[ref_field.keypoints.goal])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        rep_c = piece_report(occl, kp)
    try:
        OrientationField(occl, keypoints=(e[0], e[1]))
        refused = None
    except GeometryError as err:
        refused = str(err)
    warned = [str(x.message) for x in w if issubclass(x.category, HeatfieldsWarning)]
    out["occlusion"] = {"pieces": rep_c, "warnings": warned,
                        "field_refused": refused is not None, "error": refused}
    lines = ["case       pieces  sizes                 split_keypoints  result",
             f"clutter    {rep_a['n_pieces']:6d}  {str(rep_a['sizes'][:3]):20s}"
             f"  {str(rep_a.get('split_keypoints')):15s}"
             f"  streamline RMSE vs clean {out['clutter']['streamline_rmse_mm']:.2f} mm",
             f"occlusion  {rep_c['n_pieces']:6d}  {str(rep_c['sizes'][:3]):20s}"
             f"  {str(rep_c.get('split_keypoints')):15s}"
             f"  field refused: {refused is not None}"]
    ctx.save_text("figB_8_table.txt", "\n".join(lines) + "\n")
    out["table"] = lines
    return out


EXPERIMENTS = {"fig6.4b": fig6_4b, "fig6.4c": fig6_4c, "fig6.4d": fig6_4d, "fig6.6d": fig6_6d, "figB.8": figB_8}
