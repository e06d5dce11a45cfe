"""Wavefront OBJ: ``v`` (with optional colours), ``vn``, ``f`` in every index form; polygons fan-triangulated."""

from __future__ import annotations

from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from ..._io import atomic_path
from ._common import GeometryData, _check_faces, _colors_to_float, _fail, _fan, _read_bytes

__all__ = ["read_obj", "write_obj"]


def _parse_floats(rows: list[list[str]], what: str, path, min_cols: int) -> np.ndarray:
    lens = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    if lens.size and lens.min() < min_cols:
        bad = int(np.argmin(lens))
        raise _fail(path, f"an OBJ '{what}' line has {lens[bad]} values, needs {min_cols}: {' '.join(rows[bad])!r}")
    try:
        if lens.size and lens.min() == lens.max():
            return np.array(list(map(float, chain.from_iterable(rows))), dtype=np.float64).reshape(len(rows), -1)
        out = np.full((len(rows), int(lens.max())), np.nan)
        for i, r in enumerate(rows):
            out[i, : len(r)] = np.array(r, dtype=np.float64)
        return out
    except ValueError as exc:
        raise _fail(path, f"malformed number in an OBJ '{what}' line ({exc})") from None


def _obj_indices(tokens: list[str], counts_before: np.ndarray, path, what: str) -> np.ndarray:
    """1-based / negative OBJ indices -> 0-based (``counts_before``: elements defined so far)."""
    try:
        a = np.array(list(map(int, tokens)), dtype=np.int64)
    except ValueError as exc:
        raise _fail(path, f"malformed OBJ face {what} index ({exc})") from None
    if np.any(a == 0):
        raise _fail(path, f"OBJ face {what} index 0 found (OBJ indices are 1-based)")
    return np.where(a > 0, a - 1, counts_before + a)


def read_obj(path: Path) -> GeometryData:
    raw = _read_bytes(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise _fail(path, "OBJ file is not UTF-8 text (binary or corrupt)") from None
    lines = text.splitlines()
    if "\n " in text or "\n\t" in text or text[:1] in (" ", "\t"):
        lines = [ln.lstrip() for ln in lines]
    vl = [ln[2:] for ln in lines if ln[:2] == "v " or ln[:2] == "v\t"]
    nl = [ln[3:] for ln in lines if ln[:3] == "vn " or ln[:3] == "vn\t"]
    fl = [ln[2:] for ln in lines if ln[:2] == "f " or ln[:2] == "f\t"]
    for i, ln in enumerate(lines):
        if ln.rstrip() in ("v", "vn", "f"):
            raise _fail(path, f"empty OBJ '{ln.rstrip()}' line (line {i + 1}; file truncated?)")
    if "#" in text:
        vl = [q.split("#", 1)[0] for q in vl]
        nl = [q.split("#", 1)[0] for q in nl]
        fl = [q.split("#", 1)[0] for q in fl]
    if not vl:
        raise _fail(path, "OBJ file has no vertices ('v' lines)")
    V = _parse_floats([q.split() for q in vl], "v", path, 3)
    pts = V[:, :3]
    colors = None
    if V.shape[1] >= 6 and not np.any(np.isnan(V[:, 3:6])):
        colors = V[:, 3:6]
    vn = _parse_floats([q.split() for q in nl], "vn", path, 3)[:, :3] if nl else None
    faces = None
    normals = None
    if fl:
        rows = [s.split() for s in fl]
        lens = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
        if lens.min() < 3:
            bad = int(np.argmin(lens))
            raise _fail(path, f"an OBJ face has {lens[bad]} vertices, needs at least 3: 'f {fl[bad]}' (file truncated?)")
        flat = [t for r in rows for t in r]
        body = " ".join(fl)
        if "/" in body:
            parts = [t.split("/") for t in flat]
            vtok = [q[0] for q in parts]
            ntok: Any = [q[2] if len(q) >= 3 else "" for q in parts]
            has_n = all(ntok)
            ntok = ntok if has_n else None
        else:
            vtok = flat
            ntok, has_n = None, False
        # counts of v / vn lines before each face (only needed for negative indices)
        line_of = np.repeat(np.arange(len(fl)), lens)
        nv_before = np.full(len(vtok), len(vl))
        nn_before = np.full(len(vtok), len(nl))
        if "-" in body:
            kind = np.array([1 if ln[:2] in ("v ", "v\t") else 2 if ln[:3] in ("vn ", "vn\t")
                             else 3 if ln[:2] in ("f ", "f\t") else 0 for ln in lines])
            cv, cn = np.cumsum(kind == 1), np.cumsum(kind == 2)
            fidx = np.flatnonzero(kind == 3)[line_of]
            nv_before, nn_before = cv[fidx], cn[fidx]
        vi = _obj_indices(vtok, nv_before, path, "vertex")
        ni: Any = _obj_indices(ntok, nn_before, path, "normal") if has_n else None
        # fan triangulation, grouped by polygon size, then restored to file order
        starts = np.r_[0, np.cumsum(lens)[:-1]]
        tris, order = [], []
        for k in np.unique(lens).tolist():
            sel = np.flatnonzero(lens == k)
            blk = vi[(starts[sel][:, None] + np.arange(k)[None, :])]
            tris.append(_fan(blk))
            order.append(np.repeat(sel, k - 2) * 1000003 + np.tile(np.arange(k - 2), sel.size))
        faces = np.concatenate(tris)[np.argsort(np.concatenate(order), kind="stable")]
        _check_faces(faces, pts.shape[0], path)
        if vn is not None and has_n:
            if ni.min() >= 0 and ni.max() < vn.shape[0]:
                owner = np.full(pts.shape[0], -1, dtype=np.int64)
                owner[vi] = ni
                if np.all(owner[vi] == ni) and np.all(owner >= 0):
                    normals = vn[owner]  # every corner of a vertex uses the same vn
        elif vn is not None and vn.shape[0] == pts.shape[0]:
            normals = vn  # no per-corner normal indices: vn i belongs to v i
    elif vn is not None and vn.shape[0] == pts.shape[0]:
        normals = vn
    return GeometryData(pts, normals, colors, faces, {}, "obj", str(path))


def write_obj(path: Path, d: GeometryData) -> None:
    out = ["# written by heatfields"]
    P = d.points
    if d.colors is not None:
        C: Any = _colors_to_float(d.colors)
        out += [f"v {x!r} {y!r} {z!r} {r!r} {g!r} {b!r}" for (x, y, z), (r, g, b) in zip(P.tolist(), C.tolist())]
    else:
        out += [f"v {x!r} {y!r} {z!r}" for x, y, z in P.tolist()]
    if d.normals is not None:
        out += [f"vn {x!r} {y!r} {z!r}" for x, y, z in d.normals.tolist()]
    if d.faces is not None:
        F = d.faces + 1
        if d.normals is not None:
            out += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in F.tolist()]
        else:
            out += [f"f {a} {b} {c}" for a, b, c in F.tolist()]
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(out) + "\n")
