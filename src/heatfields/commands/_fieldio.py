"""Shared pieces of the ``field``, ``peel``, ``slice`` and ``surface-cover`` commands: loading a
user's cloud, parsing ``--keypoints``, building the field and writing its outputs."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..errors import InputError


def add_field_arguments(p: argparse.ArgumentParser, *, default_keypoints: str = "auto",
                        default_beta: float = 1000.0) -> None:
    p.add_argument("--cloud", type=Path, required=True,
                   help="point cloud or mesh file (.ply .obj .pcd .xyz .npy .npz), metres")
    p.add_argument("--keypoints", default=default_keypoints,
                   help=f"'i,j' (start and goal point indices), 'auto' (two ends, App. B.1.1) or 'boundary' "
                        f"(open boundary, coverage); default {default_keypoints}")
    p.add_argument("--beta", type=float, default=default_beta,
                   help=f"diffusion time in units of h^2 (tau = beta h^2, Eq. 6.3); default {default_beta:g}")
    p.add_argument("--viewpoint", default=None,
                   help="camera position 'x,y,z' [m] for a single-view scan (normals then face it)")
    p.add_argument("--merge-duplicates", action="store_true", help="merge coincident points instead of refusing them")
    p.add_argument("--keep-piece", action="store_true",
                   help="if the cloud has disconnected pieces, build the field on the keypoints' piece only")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default heatfields-out/<command>/<file stem>)")
    p.add_argument("--seed", type=int, default=0, help="random seed for the walks")


def parse_vector(text: str | None, name: str):
    if text is None:
        return None
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        raise InputError(f"{name} must be three comma-separated numbers 'x,y,z', got {text!r}") from None
    if len(v) != 3:
        raise InputError(f"{name} must be three comma-separated numbers 'x,y,z', got {text!r}")
    return np.array(v)


def parse_keypoints(text: str):
    t = text.strip().lower()
    if t in ("auto", "boundary"):
        return t
    parts = [p for p in t.split(",") if p.strip()]
    if len(parts) != 2:
        raise InputError(f"--keypoints must be 'i,j' (two point indices), 'auto' or 'boundary', got {text!r}")
    try:
        i, j = (int(p) for p in parts)
    except ValueError:
        raise InputError(f"--keypoints indices must be integers, got {text!r}") from None
    return (np.int64(i), np.int64(j))


def load_cloud(args):
    from ..geometry.io import load

    if not Path(args.cloud).exists():
        raise InputError(f"--cloud {args.cloud}: no such file")
    kw = {}
    vp = parse_vector(args.viewpoint, "--viewpoint")
    if vp is not None:
        kw["viewpoint"] = vp
    if args.merge_duplicates:
        kw["on_duplicates"] = "merge"
    return load(args.cloud, as_cloud=True, **kw)


def build_field(args, cloud):
    from ..fields import OrientationField

    return OrientationField(cloud, keypoints=parse_keypoints(args.keypoints), beta=args.beta,
                            disconnected="keypoint_piece" if args.keep_piece else "raise")


def out_dir(args, command: str) -> Path:
    if args.out is not None:
        return Path(args.out)
    return Path("heatfields-out") / command / Path(args.cloud).stem


def field_summary(field) -> dict:
    from ..fields import orthonormal_check

    err, det = orthonormal_check(field.surface_frames)
    kp = field.keypoints
    return {
        "n_points": field.n_points,
        "h_m": field.cloud.h,
        "beta": field.beta,
        "tau_m2": field.tau,
        "keypoints": {"kind": kp.kind, "start": kp.start.tolist()[:50], "goal": kp.goal.tolist()[:50],
                      "n_start": int(kp.start.size), "n_goal": int(kp.goal.size)},
        "singular_points": int(field.singular.sum()),
        "frames_orthonormality_error": err,
        "frames_min_det": det,
        "preprocessing_s": dict(field.timings),
        "preprocessing_total_s": field.preprocessing_time,
        "kept_points": int(field.kept_index.size),
    }


def write_field_outputs(out: Path, field, title: str, trajectories=(), extra: dict | None = None, rng=None) -> dict:
    """field.npz, summary.json, field.png and index.html in ``out``; returns the summary."""
    from .._io import save_figure, save_npz, write_json
    from ..viz import SceneView, write_viewer
    from ..viz.figures import field_figure

    out.mkdir(parents=True, exist_ok=True)
    kp_pos = field.cloud.points[field.keypoints.indices]
    arrays = dict(points=field.cloud.points, frames=field.surface_frames, progress=field.progress,
                  keypoint_indices=field.keypoints.indices, keypoint_values=field.keypoints.values,
                  singular=field.singular, kept_index=field.kept_index)
    if field.u is not None:
        arrays["u"] = field.u
    for name, tr in trajectories:
        arrays[f"{name}_positions"] = tr.positions
        arrays[f"{name}_actions"] = tr.actions
        arrays[f"{name}_frames"] = tr.frames
    save_npz(out / "field.npz", **arrays)
    paths = [(name, tr.positions) for name, tr in trajectories]
    save_figure(field_figure(field.cloud.points, field.surface_frames, color=field.progress, keypoints=kp_pos[:200],
                             trajectories=paths, title=title), out / "field.png")
    sub = np.linspace(0, field.n_points - 1, min(field.n_points, 400)).astype(int)
    O, F = [field.cloud.points[sub]], [field.surface_frames[sub]]
    for _, T in paths:
        pts = T[:: max(1, T.shape[0] // 40)]
        O.append(pts)
        F.append(field.frames(pts, n_walks=128, rng=rng))
    view = SceneView(name=title, points=field.cloud.points, color=field.progress, keypoints=kp_pos[:200],
                     frame_origins=np.vstack(O), frames=np.vstack(F), trajectories=paths,
                     info={"points": field.n_points, "beta": field.beta})
    write_viewer(out / "index.html", [view], title=title)
    summary = {"field": field_summary(field), **(extra or {}),
               "files": ["field.npz", "field.png", "index.html", "summary.json"]}
    write_json(out / "summary.json", summary)
    return summary
