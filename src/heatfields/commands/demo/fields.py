"""Demo section "fields": diffused orientation fields on built-in objects (thesis Ch. 6).

For a banana-like shape, a bent capsule and a pear-like shape with noise and half its
surface missing (a single-view scan), it finds the end keypoints automatically (App. B.1.1),
builds the diffused orientation fields (Ch. 6) and runs slicing and peeling in their local
frames (Sec. 6.2.4); on a bowl it runs coverage from boundary keypoints; it compares workspace
diffusion with its alternatives and the nearest-frame baseline on a slice (Table B.1, Fig. B.5).
Writes PNG figures (one per object, the slice deviation maps) and ``summary.json`` into its
folder; its 3-D views go into the demo page.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from .common import Check, SectionResult

__all__ = ["run_fields"]

#: tolerances of the section's checks
ORTHONORMAL_TOL = 1e-9
KEYPOINT_TOL_M = 0.02


def _objects(n: int, rng: np.random.Generator):
    """The demo objects: (name, cloud, true ends (2, 3) or None, tasks)."""
    from ...geometry import shapes
    from ...geometry.noise import gaussian_noise, remove_half
    from ...geometry.pointcloud import PointCloud

    banana = shapes.banana(n, rng=rng)
    capsule = shapes.bent_capsule(n, rng=rng)
    pear = shapes.pear(int(n * 1.6), rng=rng)
    noisy = gaussian_noise(pear, 0.0005, rng)  # 0.5 mm position noise, normals re-estimated
    view = np.array([1.0, 0.35, 0.0]) / np.linalg.norm([1.0, 0.35, 0.0])
    half = remove_half(noisy, normal=view)  # what one camera sees
    camera = half.points.mean(axis=0) + 0.4 * view
    scan = PointCloud(half.points, viewpoint=camera, name="pear scan")  # normals towards the camera
    return [
        ("banana", banana, banana.ends, ("slice", "peel")),
        ("bent capsule", capsule, capsule.ends, ("peel", "slice")),
        ("pear scan (noise, half missing)", scan, pear.ends, ("peel",)),
        ("bowl (inside)", shapes.bowl(n, flip_normals=True, rng=rng), None, ("cover",)),
    ]


def run_fields(out_dir, *, seed: int = 0, n_points: int = 3000, quick: bool = False, say=None) -> SectionResult:
    """Run the orientation-field section into ``out_dir`` (created); ``say(msg)`` reports progress."""
    from ..._io import save_figure, write_json
    from ...errors import InputError
    from ...fields import OrientationField, compare_on_slice, orthonormal_check, surface_smoothness
    from ...tasks import Cover, LocalPrimitive, Peel, Slice, rollout, start_position, trajectory_stats
    from ...viz import SceneView
    from ...viz.figures import deviation_maps_figure, field_figure

    say = say or (lambda msg: None)
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    n = 800 if quick else int(n_points)
    grid_n = 10 if quick else 28
    n_peels = 2 if quick else 3
    summary: dict = {"seed": seed, "quick": quick, "n_points": n, "objects": {}, "figures": []}
    views = []
    for name, cloud, ends, tasks in _objects(n, rng):
        t_obj = time.perf_counter()
        say(f"fields: {name}, {cloud.n_points} points")
        if ends is not None:  # elongated object: automatic end keypoints, long diffusion
            field = OrientationField(cloud, keypoints="auto", beta=1000.0)
            auto: Any = field.auto  # keypoints='auto' always records how they were found
            kp = cloud.points[[auto.start, auto.goal]]
            d_end = np.linalg.norm(kp[:, None, :] - ends[None, :, :], axis=2).min(axis=1)
            kp_info = {"kind": "auto", "start": auto.start, "goal": auto.goal,
                       "elongation": auto.elongation, "distance_to_true_ends_m": d_end.tolist()}
        else:  # open surface: its boundary is the start set, short diffusion (Table B.4)
            field = OrientationField(cloud, keypoints="boundary", beta=10.0)
            kp = cloud.points[field.keypoints.indices]
            d_end = None
            kp_info = {"kind": "boundary", "n_boundary_points": int(field.keypoints.indices.size)}
        err, det = orthonormal_check(field.surface_frames)
        info = {
            "n_points": cloud.n_points,
            "h_m": cloud.h,
            "beta": field.beta,
            "keypoints": kp_info,
            "preprocessing_s": dict(field.timings),
            "preprocessing_total_s": field.preprocessing_time,
            "singular_points": int(field.singular.sum()),
            "frames_orthonormality_error": err,
            "frames_min_det": det,
            "surface_smoothness_deg": surface_smoothness(cloud.points, field.surface_frames[:, :, 0],
                                                         cloud.normals).as_dict(),
            "trajectories": {},
        }
        trajs = []
        side = 0.012 if ends is None else 0.25 * float(np.linalg.norm(ends[0] - ends[1])) / max(n_peels, 1)
        for task in tasks:
            pol: LocalPrimitive
            if task == "peel":
                pol = Peel(n_peels, bidirectional=True, start=0.15, end=0.82, distance=0.0, lift_height=0.008,
                           side_step=min(0.012, side))
                x0 = start_position(field, 0.15, 0.015)
                tr = rollout(field, pol, x0, step=0.002, max_steps=4000, rng=rng)
            elif task == "slice":
                pol = Slice(3 if quick else 5, start=0.2, end=0.8, hover=0.01, depth=0.012)
                x0 = start_position(field, 0.15, 0.02)
                tr = rollout(field, pol, x0, step=0.002, max_steps=4000, rng=rng)
            else:  # coverage: loops along local y, moving inward along x (boundary keypoints)
                pol = Cover(spacing=0.008, start=0.08, end=0.85, distance=0.0, max_loops=4 if quick else 10)
                x0 = start_position(field, 0.08, 0.01)
                tr = rollout(field, pol, x0, step=0.002, max_steps=2000 if quick else 5000, rng=rng)
            st = trajectory_stats(tr, policy=pol)
            info["trajectories"][task] = st
            trajs.append((task, tr.positions))
            say(f"fields:   {task}: {st['n_steps']} steps, done={st['done']}, {st['rate_hz']:.0f} Hz")
        # figure
        safe = name.split(" ")[0].replace("(", "")
        fig = field_figure(cloud.points, field.surface_frames, color=field.progress, keypoints=kp,
                           trajectories=trajs, title=f"{name}: local x-axes (red) and tool paths", max_frames=250)
        fname = f"{safe}_field.png"
        save_figure(fig, out / fname)
        summary["figures"].append(fname)
        # HTML view: surface frames (subsampled) + workspace frames along the paths
        sub = np.linspace(0, cloud.n_points - 1, min(cloud.n_points, 300)).astype(int)
        origins = [cloud.points[sub]]
        frames = [field.surface_frames[sub]]
        for _, T in trajs:
            pts = T[:: max(1, T.shape[0] // 40)]
            origins.append(pts)
            frames.append(field.frames(pts, n_walks=128, rng=rng))
        views.append(SceneView(
            name=name, points=cloud.points, color=field.progress, keypoints=kp,
            frame_origins=np.vstack(origins), frames=np.vstack(frames), trajectories=trajs,
            info={"points": cloud.n_points, "preprocessing [s]": round(field.preprocessing_time, 3),
                  **({} if d_end is None else {"keypoint error to true ends [mm]": [round(1e3 * v, 1) for v in d_end]}),
                  **{f"{k} steps": v["n_steps"] for k, v in info["trajectories"].items()}},
        ))
        info["wall_time_s"] = time.perf_counter() - t_obj
        summary["objects"][name] = info
        if name == "banana":
            banana_field = field

    # workspace slice through the banana's plane of symmetry (x-z): Table B.1 / Fig. B.5
    say(f"fields: workspace slice ({grid_n}x{grid_n} grid, 256 walks)")
    P = banana_field.cloud.points
    c = 0.5 * (P.max(axis=0) + P.min(axis=0))
    ext = 0.5 * float((P.max(axis=0) - P.min(axis=0))[[0, 2]].max()) + 0.03
    try:
        cmp = compare_on_slice(banana_field, c, [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], ext, grid_n, n_walks=256, rng=seed)
    except InputError as exc:  # pragma: no cover - the banana slice always has free points
        say(f"fields: slice skipped: {exc}")
        cmp = None
    if cmp is not None:
        table = cmp.table()
        summary["workspace_slice"] = {
            "grid": [grid_n, grid_n], "valid_points": int(cmp.mask.sum()), "table_B1_deg": table,
            "nearest_frame_over_ours_mean_angle": cmp.ratio("nearest frame"),
            "svd_over_ours_mean_angle": cmp.ratio("vector diffusion (SVD)"),
        }
        fig = deviation_maps_figure(cmp.maps, title="banana symmetry plane: neighbour angle of local x-axes")
        save_figure(fig, out / "slice_deviation.png")
        summary["figures"].append("slice_deviation.png")
        m = cmp.mask
        step = max(1, grid_n // 14)
        sel = np.zeros_like(m)
        sel[::step, ::step] = True
        sel &= m
        v0_origins: Any = views[0].frame_origins  # set above for this view
        v0_frames: Any = views[0].frames
        views[0].frame_origins = np.vstack([v0_origins, cmp.points[sel]])
        views[0].frames = np.vstack([v0_frames, cmp.frames["orientation diffusion"][sel]])
        views[0].info["slice: nearest-frame / ours (mean neighbour angle)"] = round(cmp.ratio("nearest frame"), 2)

    checks = _checks(summary)
    summary["checks"] = [c.as_dict() for c in checks]
    summary["wall_time_s"] = time.perf_counter() - t_start
    write_json(out / "summary.json", summary)
    return SectionResult("fields", "Orientation fields, slicing, peeling and coverage (Ch. 6)", checks, summary,
                         views=views, figures=list(summary["figures"]), text=_text(summary),
                         wall_time_s=summary["wall_time_s"])


def _checks(summary: dict) -> list[Check]:
    """Expected outcomes: orthonormal right-handed frames on every object, every primitive
    done, automatic keypoints within 2 cm of the true ends, and diffusion smoother than the
    nearest-frame baseline on the workspace slice (Table B.1)."""
    objs = summary["objects"]
    err = max(o["frames_orthonormality_error"] for o in objs.values())
    det = min(o["frames_min_det"] for o in objs.values())
    not_done = [f"{name}/{task}" for name, o in objs.items() for task, st in o["trajectories"].items() if not st["done"]]
    kp = [max(o["keypoints"]["distance_to_true_ends_m"]) for o in objs.values() if "distance_to_true_ends_m" in
          o["keypoints"]]
    out = [
        Check("frames orthonormality error (max over objects)", err, f"< {ORTHONORMAL_TOL:g}", err < ORTHONORMAL_TOL),
        Check("frames det (min over objects)", det, "within 1e-9 of 1", abs(det - 1.0) < ORTHONORMAL_TOL),
        Check("primitives not done", ", ".join(not_done) or "none", "none", not not_done),
        Check("automatic keypoints: largest distance to the true ends [m]", max(kp), f"< {KEYPOINT_TOL_M}",
              max(kp) < KEYPOINT_TOL_M),
    ]
    ws = summary.get("workspace_slice")
    ratio = float("nan") if ws is None else ws["nearest_frame_over_ours_mean_angle"]
    out.append(Check("slice: nearest-frame / diffusion mean neighbour angle", ratio, "> 1 (diffusion smoother)",
                     bool(ratio > 1.0)))
    return out


def _text(summary: dict) -> str:
    objs = summary["objects"]
    rows = "".join(
        f"<li><b>{name}</b>: {o['n_points']} points, preprocessing {o['preprocessing_total_s']:.2f} s, "
        + ", ".join(f"{t} {st['n_steps']} steps ({'done' if st['done'] else 'NOT done'})"
                    for t, st in o["trajectories"].items())
        + (f"; keypoints {1e3 * max(o['keypoints']['distance_to_true_ends_m']):.1f} mm from the true ends"
           if "distance_to_true_ends_m" in o["keypoints"] else "")
        + "</li>" for name, o in objs.items())
    ws = summary.get("workspace_slice")
    slice_txt = "" if ws is None else (
        f"<p>On a slice through the banana's symmetry plane ({ws['grid'][0]}&times;{ws['grid'][1]} grid) the mean "
        f"angle between neighbouring local x-axes of the nearest-surface-frame baseline is "
        f"{ws['nearest_frame_over_ours_mean_angle']:.2f}&times; that of the diffused field (Table B.1, Fig. B.5): "
        "the workspace field is smooth where the nearest frame jumps.</p>")
    return ("<p><b>What is shown.</b> Diffused orientation fields (thesis Ch. 6) on procedural objects: point colour "
            "= geodesic progress from the start keypoint (0) to the goal (1); red/green/blue segments = local "
            "x/y/z axes on the surface and, along the tool paths, from Walk on Spheres in the workspace; lines = "
            "closed-loop slicing, peeling and coverage trajectories expressed in the local frames (Eq. 6.7, Sec. "
            "6.2.4). Elongated objects get their end keypoints automatically (App. B.1.1); the bowl starts from "
            f"its boundary (Table B.4).</p><ul>{rows}</ul>{slice_txt}")
