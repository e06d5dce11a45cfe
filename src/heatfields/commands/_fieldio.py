"""Shared pieces of the ``field``, ``peel``, ``slice`` and ``surface-cover`` commands: loading a
user's cloud, parsing ``--keypoints``, building the field and writing its outputs."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..errors import InputError
from ._args import input_file, nonneg_int, pos_float
from ._runtime import stem_of


def add_field_arguments(p: argparse.ArgumentParser, *, default_keypoints: str = "auto",
                        default_beta: float = 1000.0) -> None:
    p.add_argument("--cloud", type=input_file, required=True,
                   help="point cloud or mesh file (.ply .obj .pcd .xyz .npy .npz), metres")
    p.add_argument("--keypoints", default=default_keypoints,
                   help=f"'i,j' (start and goal rows of the file, counted from 0), 'x,y,z;x,y,z' (start and goal "
                        f"positions [m], snapped to the nearest point), 'auto' (two ends, App. B.1.1) or 'boundary' "
                        f"(open boundary, coverage); default {default_keypoints}")
    p.add_argument("--beta", type=pos_float, default=default_beta,
                   help=f"diffusion time in units of h^2 (tau = beta h^2, Eq. 6.3); default {default_beta:g}")
    p.add_argument("--viewpoint", default=None,
                   help="camera position 'x,y,z' [m] for a single-view scan (normals then face it)")
    p.add_argument("--merge-duplicates", action="store_true", help="merge coincident points instead of refusing them")
    p.add_argument("--fragments", choices=("keep", "refuse"), default="keep",
                   help="a cloud in disconnected pieces: 'keep' (default) builds the field on the piece holding the "
                        "keypoints (the largest for automatic keypoints) and reports the pieces dropped; 'refuse' "
                        "exits 2 naming them")
    p.add_argument("--refuse-fragments", dest="fragments", action="store_const", const="refuse",
                   help="same as --fragments refuse")
    p.add_argument("--keep-piece", dest="fragments", action="store_const", const="keep",
                   help=argparse.SUPPRESS)  # the former opt-in, now the default
    p.add_argument("--out", type=Path, default=None,
                   help="parent folder of the run folder, which is named by the --cloud file stem "
                        "(default heatfields-out/<command>)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="random seed for the walks")
    p.set_defaults(run_folder=stem_of("cloud"), writes_html=True)
    from ._inputs import add_input_arguments

    add_input_arguments(p)


def parse_vector(text: str | None, name: str):
    if text is None:
        return None
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        raise InputError(f"{name} must be three comma-separated numbers 'x,y,z', got {text!r}") from None
    if len(v) != 3 or not all(np.isfinite(v)):
        raise InputError(f"{name} must be three finite comma-separated numbers 'x,y,z', got {text!r}")
    return np.array(v)


def parse_keypoints(text: str):
    """``--keypoints`` text: see :func:`heatfields.commands._inputs.parse_keypoints_spec`."""
    from ._inputs import parse_keypoints_spec

    return parse_keypoints_spec(text)


def load_cloud(args, command: str = "field"):
    """``--cloud`` with ``--viewpoint``, ``--merge-duplicates``, ``--units``, ``--voxel``: the
    cost estimate first, then the cloud and its normals (stages timestamped on stderr)."""
    from .._progress import stage
    from ._inputs import load_input

    # --cloud was checked by type when parsed (commands._args.input_file), and load() checks again
    kw = {}
    vp = parse_vector(args.viewpoint, "--viewpoint")
    if vp is not None:
        kw["viewpoint"] = vp
    if args.merge_duplicates:
        kw["on_duplicates"] = "merge"
    with _printed_warnings():
        cloud = load_input(args.cloud, args, command, **kw)
    with stage("normals", points=cloud.n_points):
        report_normals(cloud)
    return cloud


class _printed_warnings:
    """Catch HeatfieldsWarnings of a block and print each as one 'warning:' line on stderr;
    inside the command line's recorder (``_runtime.Captured``) they are passed on to it, which
    prints them and records them in run.json."""

    def __enter__(self):
        import warnings

        from ..errors import HeatfieldsWarning

        self._cm = warnings.catch_warnings(record=True)
        self.caught = self._cm.__enter__()
        warnings.simplefilter("always", HeatfieldsWarning)
        return self

    def __exit__(self, *exc):
        import sys
        import warnings

        from ..errors import HeatfieldsWarning
        from ._runtime import capturing

        self._cm.__exit__(*exc)
        for w in self.caught:
            if issubclass(w.category, HeatfieldsWarning) and not capturing():
                print(f"warning: {w.message}", file=sys.stderr)
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        return False


def report_normals(cloud) -> dict:
    """Print (stderr) which rule oriented the cloud's normals, and its warning if the camera
    side was a guess; returns the report."""

    with _printed_warnings():
        _ = cloud.normals
    from .._progress import note

    rep = cloud.normals_report
    note(f"{cloud.name or 'cloud'}: normals [{rep['rule']}] {rep['detail']}")
    return rep


def file_rows_to_cloud(cloud, rows, flag: str = "--keypoints"):
    """Map row indices of the input file to rows of ``cloud`` (through ``cloud.file_rows``:
    dropped non-finite rows, merged duplicates, voxel cells); a dropped row is an error."""
    return tuple(np.int64(i) for i in cloud.rows_to_indices(np.asarray([int(r) for r in rows]), flag))


def build_field(args, cloud):
    import sys

    from .._progress import stage
    from ..errors import GeometryError
    from ..fields import OrientationField
    from ._inputs import resolve_cli_keypoints

    with _printed_warnings():
        kp = resolve_cli_keypoints(parse_keypoints(args.keypoints), cloud)
    try:
        with stage("field (Laplacian, factorisation, keypoints, diffusion, frames)", points=cloud.n_points), \
                _printed_warnings():
            # integer keypoints are file rows: the field translates them through cloud.file_rows
            field = OrientationField(cloud, keypoints=kp, beta=args.beta,
                                     disconnected="keypoint_piece" if args.fragments == "keep" else "raise")
    except GeometryError as exc:
        if args.fragments == "refuse" and "disconnected pieces" in str(exc):
            raise InputError(f"--fragments refuse: {exc}") from None
        raise
    field.source_index = np.asarray(cloud.kept_index)
    if field.dropped_sizes:
        d = field.dropped_sizes
        print(f"{cloud.name or 'cloud'}: kept the piece of {field.n_points} points holding the keypoints; dropped "
              f"{len(d)} disconnected piece(s) of {sum(d)} points (sizes {d[:10]}{' ...' if len(d) > 10 else ''}); "
              "--fragments refuse to stop instead", file=sys.stderr)
    return field


def fragments_summary(field) -> dict:
    d = list(field.dropped_sizes)
    return {"policy": "keep", "kept_points": int(field.n_points), "dropped_pieces": len(d),
            "dropped_points": int(sum(d)), "dropped_sizes": d[:100]}


def out_dir(args, command: str) -> Path:
    if args.out is not None:
        return Path(args.out)
    return Path("heatfields-out") / command / Path(args.cloud).stem


def field_summary(field) -> dict:
    from ..fields import orthonormal_check

    err, det = orthonormal_check(field.surface_frames)
    kp = field.keypoints
    src = getattr(field, "source_index", None)
    rows = np.asarray(field.kept_index if src is None else np.asarray(src)[field.kept_index])
    return {
        "n_points": field.n_points,
        "h_m": field.cloud.h,
        "beta": field.beta,
        "tau_m2": field.tau,
        # start / goal: rows of the input file (what --keypoints i,j takes); *_point: indices into field.npz
        "keypoints": {"kind": kp.kind, "start": rows[kp.start].tolist()[:50], "goal": rows[kp.goal].tolist()[:50],
                      "start_point": kp.start.tolist()[:50], "goal_point": kp.goal.tolist()[:50],
                      "n_start": int(kp.start.size), "n_goal": int(kp.goal.size)},
        "singular_points": int(field.singular.sum()),
        "singular_fraction": float(np.mean(field.singular)) if field.singular.size else 0.0,
        "voxel_m": getattr(field.cloud, "voxel_size", None),
        "frames_orthonormality_error": err,
        "frames_min_det": det,
        "preprocessing_s": dict(field.timings),
        "preprocessing_total_s": field.preprocessing_time,
        "kept_points": int(field.kept_index.size),
        "fragments": fragments_summary(field),
        "normals": {k: v for k, v in (field.cloud.normals_report or {}).items() if k != "pieces"},
    }


def write_field_outputs(out: Path, field, title: str, trajectories=(), extra: dict | None = None, rng=None) -> dict:
    """field.npz, summary.json, field.png and index.html in ``out``; returns the summary."""
    from .._io import save_figure, save_npz, write_json
    from ..viz import SceneView, write_viewer
    from ..viz.figures import field_figure

    out.mkdir(parents=True, exist_ok=True)
    kp_pos = field.cloud.points[field.keypoints.indices]
    # kept_index: rows of the input file (through dropped pieces, non-finite rows, merged duplicates)
    src = getattr(field, "source_index", None)
    kept = field.kept_index if src is None else np.asarray(src)[field.kept_index]
    arrays = dict(points=field.cloud.points, frames=field.surface_frames, progress=field.progress,
                  keypoint_indices=field.keypoints.indices, keypoint_values=field.keypoints.values,
                  singular=field.singular, kept_index=kept, keypoint_rows=kept[field.keypoints.indices])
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
    check_field_usable(field)
    return summary


def check_field_usable(field) -> None:
    """Raise :class:`~heatfields.errors.TaskFailedError` (exit 1) when the field is singular on
    more than :data:`~heatfields.fields.surface.SINGULAR_FAIL_FRACTION` of its points (its
    frames are then mostly copied, not computed); the outputs are written first."""
    from ..errors import TaskFailedError
    from ..fields.surface import SINGULAR_FAIL_FRACTION

    frac = float(np.mean(field.singular)) if field.singular.size else 0.0
    if frac > SINGULAR_FAIL_FRACTION:
        raise TaskFailedError(
            f"the field is singular at {int(field.singular.sum())} of {field.singular.size} points ({100 * frac:.1f}% > "
            f"{100 * SINGULAR_FAIL_FRACTION:.0f}%): --beta {field.beta:g} gives tau = {field.tau:.3g} m^2, far from "
            "what this cloud needs; try --beta 10 to 1000 (outputs were written for inspection)")
