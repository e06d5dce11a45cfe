"""Input flags every command that reads a cloud shares: ``--voxel SIZE``, ``--units m|mm|auto``,
keypoints by file row or by position, the cost estimate printed before big jobs, and range
checks of parameters against the cloud (clamps said out loud).

Cost model (printed on stderr before a job of more than :data:`ESTIMATE_MIN_POINTS` points,
or whenever the estimate exceeds 30 s): linear in the number of points ``N`` with, for the
spectral commands, a term per eigenpair. The constants were measured here (2 shared cores,
loaded by other jobs, so they are pessimistic) on noisy random ellipsoids with the script
``calib.py`` described in the report of this change: the orientation field (normals,
Laplacian, factorisation, automatic keypoints, frames) took 0.76 s / 1.9 s / 5.5 s at 5k /
20k / 60k points with peak RSS 0.20 / 0.38 / 0.97 GB (about 90 us and 14 kB per point); a
200-eigenpair spectral basis took 12 s / 24 s at 5k / 20k points (about 0.04 s per
eigenpair plus 4 us per point and eigenpair), 0.18 / 0.36 GB. The estimate is a guide
(factor ~3), not a promise.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from ..errors import ClampedParameterWarning, InputError

__all__ = ["add_input_arguments", "estimate_cost", "preflight", "load_input", "parse_keypoints_spec",
           "resolve_cli_keypoints", "clamp_int", "raw_points", "check_length", "ESTIMATE_MIN_POINTS", "SUGGEST_MIN_POINTS",
           "TARGET_POINTS"]

#: print a cost estimate for clouds above this many points
ESTIMATE_MIN_POINTS = 100_000
#: suggest ``--voxel`` above this many points (the diffusion resolves the object with far fewer)
SUGGEST_MIN_POINTS = 200_000
#: the size ``--voxel`` suggestions aim at: enough to resolve features of ~1/200 of the object
#: with several points across (the thesis' scans have 5k-50k points)
TARGET_POINTS = 50_000

# measured constants (see the module docstring)
_FIELD_S_PER_POINT = 90e-6
_FIELD_BYTES_PER_POINT = 14e3
_BASE_BYTES_PER_POINT = 10e3  # cloud, k-NN, Laplacian of the spectral commands
_EIG_S = 0.04  # per eigenpair
_EIG_S_PER_POINT = 4e-6  # per point and eigenpair
_EIG_BYTES_PER_POINT = 16.0  # per point and eigenpair (the basis and the Lanczos vectors)


def add_input_arguments(p: argparse.ArgumentParser) -> None:
    """``--voxel SIZE`` and ``--units m|mm|auto`` (for every command that reads a cloud)."""
    p.add_argument("--voxel", type=float, default=None, metavar="SIZE",
                   help="down-sample the cloud to one point per cube of SIZE metres (its centroid) before anything "
                        "else; rows in the outputs still refer to the file (default: no down-sampling)")
    p.add_argument("--units", choices=("m", "mm", "auto"), default="auto",
                   help="units of the file's coordinates: m, mm (scaled by 1e-3), or auto (metres, with a warning "
                        "when the object is over 20 m across, i.e. looks like millimetres; default auto)")


def estimate_cost(command: str, n: int, *, n_eigs: int | None = None) -> dict:
    """``{"seconds", "bytes", "model"}``: the rough cost of ``command``'s setup on ``n`` points
    (see the module docstring for the measured constants)."""
    n = int(n)
    if command in ("cover", "explore") and n_eigs:
        k = max(1, min(int(n_eigs), n - 2))
        sec = k * (_EIG_S + _EIG_S_PER_POINT * n) + _FIELD_S_PER_POINT * n
        mem = n * (_BASE_BYTES_PER_POINT + _EIG_BYTES_PER_POINT * k)
        model = f"{k} eigenpairs: k (0.04 s + 4 us N) + 90 us N; N (10 kB + 16 B k)"
    else:
        sec = _FIELD_S_PER_POINT * n
        mem = _FIELD_BYTES_PER_POINT * n
        model = "90 us and 14 kB per point"
    return {"seconds": float(sec), "bytes": float(mem), "model": model}


def _spacing(points: np.ndarray, rng_seed: int = 0) -> float:
    """Mean nearest-neighbour spacing [m] of a surface sample, from at most 20k points: the
    spacing of a subsample of m of N points is ``sqrt(N / m)`` times the full one (2-D)."""
    from ..spatial import KDTree

    N = points.shape[0]
    m = min(N, 20_000)
    sub = points if m == N else points[np.random.default_rng(rng_seed).choice(N, m, replace=False)]
    d, _ = KDTree(sub).query(sub, k=2)
    h = float(np.mean(d[:, 1]))
    return h * math.sqrt(m / N)


def _occupied(P: np.ndarray, size: float) -> int:
    """Number of occupied cubes of side ``size`` [m] (the point count after ``--voxel size``)."""
    cells = np.floor((P - P.min(axis=0)) / size)
    if not np.all(np.isfinite(cells)) or float(cells.max()) >= 2.0**20:
        return int(P.shape[0])  # finer than any useful voxel: as many cells as points
    c = cells.astype(np.int64)
    return int(np.unique((c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]).size)


def _fmt_bytes(b: float) -> str:
    return f"{b / 1e9:.1f} GB" if b >= 1e9 else f"{b / 1e6:.0f} MB"


def _fmt_s(s: float) -> str:
    return f"{s / 60:.0f} min" if s >= 120 else f"{s:.0f} s"


def preflight(points: np.ndarray, command: str, *, voxel: float | None = None, n_eigs: int | None = None,
              label: str = "cloud", out=None) -> dict:
    """Print (stderr) the cost estimate of ``command`` and, for a cloud far denser than the
    diffusion needs, a ``--voxel`` suggestion; returns what was printed as a dict. Runs on
    the raw points before any normals or Laplacian, so it is quick (a k-d tree of <= 20k points)."""
    out = sys.stderr if out is None else out
    P = np.asarray(points)
    P = P[np.all(np.isfinite(P), axis=1)]
    N = int(P.shape[0])
    info: dict = {"n_points": N}
    if N < 2:
        return info
    h = _spacing(P)
    info["spacing_m"] = h
    n_eff = N
    if voxel is not None:
        n_eff = _occupied(P, voxel)  # exact: one sort of the cell keys (~0.3 s at 1M points)
        info["voxel_m"] = voxel
    info["n_points_estimated"] = n_eff
    est = estimate_cost(command, n_eff, n_eigs=n_eigs)
    info["estimate"] = est
    if n_eff >= ESTIMATE_MIN_POINTS or est["seconds"] > 30:
        after = f" (about {n_eff} after --voxel {voxel:g})" if n_eff != N else ""
        print(f"estimate: {label} has {N} points{after}, spacing {h:.3g} m; {command} setup needs about "
              f"{_fmt_bytes(est['bytes'])} and {_fmt_s(est['seconds'])} here ({est['model']})", file=out, flush=True)
        info["printed"] = True
    if voxel is None and N >= SUGGEST_MIN_POINTS:
        # the occupied cells of a surface scale as 1 / size^2: a first guess from the spacing
        # (random sampling: h ~ 0.5 / sqrt(density)), one correction from the exact count
        size = 2.0 * h * math.sqrt(N / TARGET_POINTS)
        size *= math.sqrt(_occupied(P, size) / TARGET_POINTS)
        size = float(f"{size:.2g}")
        n_after = _occupied(P, size)
        est2 = estimate_cost(command, n_after, n_eigs=n_eigs)
        print(f"hint: {label} is far denser than the diffusion needs ({N} points, spacing {h:.3g} m); "
              f"--voxel {size:g} gives {n_after} points (about {_fmt_bytes(est2['bytes'])}, "
              f"{_fmt_s(est2['seconds'])})", file=out, flush=True)
        info["suggested_voxel_m"] = size
        info["suggested_points"] = n_after
    avail = available_memory()
    if avail is not None and est["bytes"] > MEMORY_FRACTION * avail:
        fix = (f"--voxel {info['suggested_voxel_m']:g} (the hint above)" if "suggested_voxel_m" in info
               else "a larger --voxel SIZE" if voxel is not None else "--voxel SIZE")
        raise InputError(f"{label}: {command} would need about {_fmt_bytes(est['bytes'])} of memory and "
                         f"{_fmt_bytes(avail)} is available; down-sample with {fix}")
    return info


#: a job estimated above this share of the available memory is refused before it starts
MEMORY_FRACTION = 0.8


def available_memory() -> int | None:
    """Bytes of memory available to a new job (``MemAvailable`` of ``/proc/meminfo``; None
    where that is not readable, and then no memory check is made)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def load_input(path, args, command: str, *, n_eigs: int | None = None, **cloud_kwargs):
    """Load ``--cloud`` for ``command`` with the shared input flags (``args.units``,
    ``args.voxel``; missing attributes mean the defaults): reads the raw arrays, prints the
    estimate / ``--voxel`` hint, then builds the :class:`~heatfields.PointCloud` (as a cloud
    even for a mesh file). Stages are timestamped on stderr."""
    from .._progress import stage
    from .._validation import check_positive
    from ..geometry.io import from_data, load_data

    p = Path(path)
    voxel = getattr(args, "voxel", None)
    if voxel is not None:
        voxel = check_positive(voxel, "--voxel")
    units = getattr(args, "units", "auto") or "auto"
    with stage("loading", file=p.name):
        d = load_data(p)
    scale = 1e-3 if units == "mm" else 1.0
    info = preflight(d.points * scale if scale != 1.0 else d.points, command, voxel=voxel, n_eigs=n_eigs,
                     label=p.name)
    k = int(cloud_kwargs.get("k", 16))
    if voxel is not None and info.get("n_points_estimated", k + 1) <= k:
        P = d.points[np.all(np.isfinite(d.points), axis=1)] * scale
        D = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) if P.size else 0.0
        raise InputError(f"--voxel {voxel:g} m leaves {info['n_points_estimated']} point(s) of {p.name}, which is "
                         f"{D:.3g} m across; a cloud needs more than {k}: give a size well below {D / 10:.3g} m "
                         f"(the point spacing is {info.get('spacing_m', float('nan')):.3g} m)")
    with stage("building the cloud", points=d.n_points):
        cloud = from_data(d, p, as_cloud=True, units=units, voxel=voxel, **cloud_kwargs)
    if voxel is not None:
        print(f"{p.name}: --voxel {voxel:g} m: {d.n_points} -> {cloud.n_points} points", file=sys.stderr)
    return cloud


def raw_points(data, args, label: str = "cloud") -> tuple[np.ndarray, np.ndarray]:
    """``(points (M, 3) [m], rows (M,))`` of raw file arrays (``GeometryData``) for commands
    that use the points only (``explore-arm --cloud``): non-finite rows dropped, ``--units``
    applied (with the millimetre warning of ``auto``), ``--voxel`` cells; ``rows`` are file rows."""
    import warnings

    from .._validation import check_positive
    from ..errors import UnitsWarning
    from ..geometry.voxel import looks_like_millimetres, voxel_downsample

    P = np.asarray(data.points, dtype=np.float64)
    rows = np.flatnonzero(np.all(np.isfinite(P), axis=1))
    if rows.size == 0:
        raise InputError(f"{label}: no point has finite coordinates")
    P = P[rows]
    units = getattr(args, "units", "auto") or "auto"
    if units == "mm":
        P = P * 1e-3
    elif units == "auto":
        suspect, diag = looks_like_millimetres(P)
        if suspect:
            warnings.warn(f"{label}: the points span a {diag:.4g} m bounding-box diagonal, which looks like a millimetre "
                          "scan read as metres; pass --units mm to scale by 1e-3, or --units m if it really is that "
                          "large", UnitsWarning, stacklevel=2)
    voxel = getattr(args, "voxel", None)
    if voxel is not None:
        vr = voxel_downsample(P, check_positive(voxel, "--voxel"))
        P, rows = vr.points, rows[vr.rows]
    return P, rows


def check_maze_shift(layout, shift) -> np.ndarray:
    """``imitate --shift DY1 DY2`` [m] checked against the maze: each gap centre must stay inside
    the wall (``[gap_width / 2, height - gap_width / 2]``); outside is an :class:`InputError`
    giving the valid range of each offset (the layout would otherwise clip it silently)."""
    from .._validation import as_finite_array

    off = as_finite_array(shift, "--shift").reshape(-1)
    g = np.asarray(layout.gap_centers, dtype=np.float64)
    if off.size != g.size:
        raise InputError(f"--shift needs {g.size} offsets (one per gap), got {off.size}")
    lo, hi = 0.5 * layout.gap_width - g, layout.height - 0.5 * layout.gap_width - g
    bad = (off < lo - 1e-12) | (off > hi + 1e-12)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        ranges = ", ".join(f"DY{j + 1} in [{lo[j]:.3g}, {hi[j]:.3g}]" for j in range(g.size))
        raise InputError(f"--shift DY{i + 1} = {off[i]:g} m moves gap {i + 1} (centre {g[i]:.3g} m) out of the "
                         f"{layout.height:.3g} m wall; valid offsets: {ranges} m")
    return off


def parse_keypoints_spec(text: str, flag: str = "--keypoints"):
    """``"auto"``, ``"boundary"``, ``("rows", (i, j))`` for ``"i,j"`` (file rows) or
    ``("positions", (2, 3) array)`` for ``"x,y,z;x,y,z"`` [m]."""
    if not isinstance(text, str):
        raise InputError(f"{flag} must be text, got {type(text).__name__}")
    t = text.strip().lower()
    if t in ("auto", "boundary"):
        return t
    if ";" in t:
        parts = [q for q in t.split(";")]
        if len(parts) != 2:
            raise InputError(f"{flag} by position must be two points 'x,y,z;x,y,z' [m] (start; goal), got {text!r}")
        pos = []
        for q in parts:
            v = q.split(",")
            try:
                xyz = [float(x) for x in v]
            except ValueError:
                raise InputError(f"{flag}: {q.strip()!r} is not three numbers 'x,y,z' [m]") from None
            if len(xyz) != 3 or not all(math.isfinite(x) for x in xyz):
                raise InputError(f"{flag}: each position must be three finite numbers 'x,y,z' [m], got {q.strip()!r}")
            pos.append(xyz)
        return ("positions", np.array(pos, dtype=np.float64))
    parts = [q.strip() for q in t.split(",")]
    if len(parts) != 2 or not all(parts):
        raise InputError(f"{flag} must be 'i,j' (start and goal file rows), 'x,y,z;x,y,z' (positions [m]), "
                         f"'auto' or 'boundary', got {text!r}")
    rows = []
    for q in parts:
        try:
            r = int(q)
        except ValueError:
            raise InputError(f"{flag}: {q!r} is not an integer row (give positions as 'x,y,z;x,y,z')") from None
        if not 0 <= r < 2**62:
            raise InputError(f"{flag}: row {q} is out of range (rows count from 0)")
        rows.append(r)
    return ("rows", (np.int64(rows[0]), np.int64(rows[1])))


def resolve_cli_keypoints(spec, cloud, flag: str = "--keypoints", far: float = 3.0):
    """The keypoints argument for :class:`~heatfields.fields.OrientationField`: strings pass
    through; rows stay file rows (the field translates them through ``cloud.file_rows``, so a
    dropped row is an error naming it); positions snap to the nearest point, the distance is
    printed, and a :class:`~heatfields.errors.HeatfieldsWarning` says when it is more than
    ``far`` point spacings."""
    import warnings

    from ..errors import HeatfieldsWarning

    if isinstance(spec, str):
        return spec
    kind, val = spec
    if kind == "rows":
        cloud.rows_to_indices(np.asarray(val), flag)  # checked here for a message naming the flag
        return val
    d, i = cloud.nearest(val)
    d, i = np.atleast_1d(d), np.atleast_1d(i)
    rows = np.asarray(cloud.file_rows if cloud.file_rows is not None else np.arange(cloud.n_points))[i]
    for name, p, dist, r in zip(("start", "goal"), val, d, rows):
        print(f"{flag}: {name} {np.round(p, 6).tolist()} -> file row {int(r)} at {dist:.3g} m", file=sys.stderr)
        if dist > far * cloud.h:
            warnings.warn(f"{flag}: the {name} position {np.round(p, 6).tolist()} is {dist:.3g} m from the nearest "
                          f"point, {dist / cloud.h:.1f} point spacings (h = {cloud.h:.3g} m): check units and frame",
                          HeatfieldsWarning, stacklevel=2)
    if int(i[0]) == int(i[1]):
        raise InputError(f"{flag}: start and goal positions snap to the same point (file row {int(rows[0])}); "
                         "give points farther apart")
    return (np.int64(rows[0]), np.int64(rows[1]))


def clamp_int(value: int, flag: str, *, maximum: int, why: str) -> int:
    """``min(value, maximum)``, with a :class:`~heatfields.errors.ClampedParameterWarning`
    giving the value asked for and the one used when it clamps."""
    import warnings

    if value > maximum:
        warnings.warn(f"{flag} {value} clamped to {maximum} ({why})", ClampedParameterWarning, stacklevel=2)
        return int(maximum)
    return int(value)


def check_length(value: float | None, flag: str, *, minimum: float, maximum: float | None = None,
                 what: str = "") -> float | None:
    """A length flag [m] within ``[minimum, maximum]`` (None passes through): outside is an
    :class:`InputError` giving the valid range and why (``what``)."""
    from .._validation import check_positive

    if value is None:
        return None
    v = check_positive(value, flag)
    if v < minimum or (maximum is not None and v > maximum):
        hi = f"{maximum:.3g}" if maximum is not None else "inf"
        raise InputError(f"{flag} {value:g} m is outside [{minimum:.3g}, {hi}] m{f' ({what})' if what else ''}")
    return v
