"""NumPy files: ``.npy`` (an ``(N, 3)`` / ``(N, 6)`` / ``(N, 9)`` array) and ``.npz`` (named arrays)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..._io import atomic_path
from ._common import GeometryData, _check_faces, _fail, _fan, _read_bytes, _split_columns

__all__ = ["read_npy", "write_npy", "read_npz", "write_npz"]


def read_npy(path: Path, columns: str | None = None) -> GeometryData:
    _read_bytes(path)  # existence / readability errors
    try:
        A = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise _fail(path, f"malformed or truncated .npy file ({exc})") from None
    if A.ndim != 2 or A.shape[1] not in (3, 6, 9) or A.dtype.kind not in "fiu":
        raise _fail(path, f".npy must hold a numeric (N, 3) or (N, 6) array, got {A.shape} {A.dtype}")
    pts, normals, colors = _split_columns(A.astype(np.float64), columns, path)
    return GeometryData(pts, normals, colors, None, {}, "npy", str(path))


def read_npz(path: Path) -> GeometryData:
    _read_bytes(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrs = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise _fail(path, f"malformed or truncated .npz file ({type(exc).__name__}: {exc})") from None
    key = next((k for k in ("points", "vertices", "xyz") if k in arrs), None)
    if key is None:
        if len(arrs) == 1:
            (only,) = arrs.values()
            if only.ndim == 2 and only.shape[1] in (3, 6, 9):
                pts, normals, colors = _split_columns(only.astype(np.float64), None, path)
                return GeometryData(pts, normals, colors, None, {}, "npz", str(path))
        raise _fail(path, f".npz has no 'points' (or 'vertices') array; it has {sorted(arrs)}")
    P = arrs.pop(key)
    if P.ndim != 2 or P.shape[1] != 3:
        raise _fail(path, f"'{key}' must be (N, 3), got {P.shape}")
    N = P.shape[0]
    normals = arrs.pop("normals", None)
    colors = arrs.pop("colors", None)
    faces = arrs.pop("faces", None)
    for nm, a, w in (("normals", normals, 3), ("colors", colors, 3)):
        if a is not None and (a.ndim != 2 or a.shape != (N, w)):
            raise _fail(path, f"'{nm}' must be ({N}, {w}), got {a.shape}")
    if faces is not None:
        if faces.ndim != 2 or faces.shape[1] < 3 or faces.dtype.kind not in "iu":
            raise _fail(path, f"'faces' must be an integer (F, 3) array, got {faces.shape} {faces.dtype}")
        faces = _fan(faces.astype(np.int64))
        _check_faces(faces, N, path)
    fields = {k: a for k, a in arrs.items() if a.shape[:1] == (N,)}
    return GeometryData(P.astype(np.float64), None if normals is None else normals.astype(np.float64), colors,
                        faces, fields, "npz", str(path))


def write_npy(path: Path, d: GeometryData) -> None:
    A = d.points if d.normals is None else np.concatenate([d.points, d.normals], axis=1)
    with atomic_path(path, suffix=".npy") as tmp:
        np.save(tmp, A)


def write_npz(path: Path, d: GeometryData) -> None:
    arrs = {"points": d.points}
    if d.normals is not None:
        arrs["normals"] = d.normals
    if d.colors is not None:
        arrs["colors"] = np.asarray(d.colors)
    if d.faces is not None:
        arrs["faces"] = d.faces
    for k, v in d.fields.items():
        if k not in arrs:
            arrs[k] = np.asarray(v)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrs)  # type: ignore[arg-type]  # numpy stubs type **kwds as bool
