"""Whitespace / comma separated text columns ``x y z [nx ny nz] [r g b]`` (``.xyz``, ``.txt``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..._io import atomic_path
from ._common import GeometryData, _colors_to_uint8, _fail, _read_bytes, _split_columns

__all__ = ["read_xyz", "write_xyz"]


def read_xyz(path: Path, columns: str | None = None) -> GeometryData:
    raw = _read_bytes(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise _fail(path, "XYZ file is not text") from None
    rows = []
    for ln in text.splitlines():
        s = ln.split("#", 1)[0].replace(",", " ").strip()
        if s:
            rows.append(s.split())
    if not rows:
        raise _fail(path, "XYZ file has no data rows")
    lens = {len(r) for r in rows}
    if len(lens) != 1:
        counts = [len(r) for r in rows]
        bad = next(i for i, c in enumerate(counts) if c != counts[0])
        raise _fail(path, f"rows have different numbers of columns ({counts[0]} in the first row, "
                    f"{counts[bad]} in data row {bad + 1}); the file may be truncated")
    try:
        A = np.array(rows, dtype=np.float64)
    except ValueError as exc:
        raise _fail(path, f"malformed number ({exc})") from None
    pts, normals, colors = _split_columns(A, columns, path)
    return GeometryData(pts, normals, colors, None, {}, "xyz", str(path))


def write_xyz(path: Path, d: GeometryData) -> None:
    cols = [d.points]
    fm = ["%.17g"] * 3
    if d.normals is not None:
        cols.append(d.normals)
        fm += ["%.17g"] * 3
    if d.colors is not None:
        cols.append(_colors_to_uint8(d.colors).astype(np.float64))
        fm += ["%d"] * 3
    A = np.concatenate(cols, axis=1)
    with atomic_path(path) as tmp:
        np.savetxt(tmp, A, fmt=fm, header="x y z" + (" nx ny nz" if d.normals is not None else "")
                   + (" r g b" if d.colors is not None else ""))
