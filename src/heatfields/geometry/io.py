"""Reading and writing point clouds and meshes: PLY, OBJ, PCD, XYZ, NPY / NPZ.

``load(path)`` returns a :class:`~heatfields.PointCloud`, or a :class:`~heatfields.geometry.Mesh`
when the file has faces (``as_cloud=True`` gives its vertices as a cloud); ``save(path, geom)``
writes one (atomically: a temporary file renamed into place). ``load_data(path)`` returns the
raw arrays (:class:`GeometryData`), e.g. the uint8 colours exactly as stored.

Supported (the extension selects the format; pass ``format=`` to override):

========  ==============================================================================
``.ply``  ascii, binary little / big endian; any scalar property types; ``x y z``,
          ``nx ny nz``, ``red green blue`` (uint8 or float); faces as
          ``list <n> <i> vertex_indices`` (polygons fan-triangulated); a ``camera`` element
          (range-scan tools: ``view_px view_py view_pz`` ...) gives the sensor position;
          other elements skipped.
``.obj``  ``v x y z [r g b]``, ``vn``, ``f`` with ``a``, ``a/b``, ``a//c``, ``a/b/c`` forms,
          1-based and negative (relative) indices, polygons fan-triangulated.
``.pcd``  ``DATA ascii`` and ``binary`` (``binary_compressed`` is refused); fields ``x y z``,
          optional ``normal_x normal_y normal_z``, ``rgb`` / ``rgba`` (packed float or uint);
          ``VIEWPOINT`` gives the sensor position (its default identity pose, which PCL
          and Open3D write for every cloud, is taken as unknown).
``.xyz``  whitespace (or comma) columns ``x y z [nx ny nz] [r g b]``; ``#`` comments.
          (``.txt`` too.)
``.npy``  an ``(N, 3)`` array, or ``(N, 6)`` with normals (or colours, when not unit).
``.npz``  arrays ``points`` (or ``vertices``), optional ``normals``, ``colors``, ``faces``.
========  ==============================================================================

A loaded :class:`~heatfields.PointCloud` carries the file's sensor position as ``viewpoint``
(``viewpoint_source = "file"``), so its normals face the camera; ``save`` writes a cloud's
viewpoint back (PLY ``camera`` element, PCD ``VIEWPOINT``).

Every failure to read (missing, unreadable, unknown extension, truncated, malformed) raises
:class:`~heatfields.errors.FileFormatError` naming the file and what is wrong. Rows whose
coordinates are not finite (PCD "organised" clouds mark missing depth with NaN) are dropped
from point clouds with a :class:`~heatfields.errors.HeatfieldsWarning`.
"""

from __future__ import annotations

import os
import re
import warnings
import zipfile
from itertools import chain
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._io import atomic_path
from ..errors import FileFormatError, HeatfieldsWarning, InputError
from .mesh import Mesh
from .pointcloud import PointCloud

__all__ = [
    "GeometryData",
    "load",
    "load_data",
    "save",
    "target_weights",
    "target_mask",
    "SUPPORTED_FORMATS",
]

SUPPORTED_FORMATS = {
    ".ply": "ply",
    ".obj": "obj",
    ".pcd": "pcd",
    ".xyz": "xyz",
    ".txt": "xyz",
    ".npy": "npy",
    ".npz": "npz",
}


@dataclass
class GeometryData:
    """Raw arrays read from (or to be written to) a geometry file.

    Attributes:
        points: ``(N, 3)`` float64 positions [m].
        normals: ``(N, 3)`` float64 or None.
        colors: ``(N, 3)`` as stored: uint8 (0-255), uint16, or float (0-1); or None.
        faces: ``(F, 3)`` int64 triangles (0-based), or None for a vertex-only file.
        fields: other per-point arrays by name (e.g. PLY ``intensity``, PCD ``curvature``).
        format: "ply", "obj", "pcd", "xyz", "npy" or "npz".
        path: the file.
        viewpoint: ``(3,)`` sensor position [m] stored in the file (PCD ``VIEWPOINT``
            translation, PLY ``camera`` element ``view_px view_py view_pz``), or None.
        viewpoint_note: why a stored viewpoint was not used (e.g. PCL's default pose), or "".
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    faces: np.ndarray | None = None
    fields: dict = field(default_factory=dict)
    format: str = ""
    path: str = ""
    viewpoint: np.ndarray | None = None
    viewpoint_note: str = ""

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    def colors_float(self) -> np.ndarray | None:
        """Colours as float in [0, 1] (uint8 / 255, uint16 / 65535, floats as stored)."""
        return _colors_to_float(self.colors)


# ====================================================================== helpers
def _fail(path, msg: str) -> FileFormatError:
    return FileFormatError(f"{path}: {msg}")


def _colors_to_float(c) -> np.ndarray | None:
    if c is None:
        return None
    c = np.asarray(c)
    if c.dtype == np.uint8:
        return c.astype(np.float64) / 255.0
    if c.dtype == np.uint16:
        return c.astype(np.float64) / 65535.0
    if c.dtype.kind in "iu":
        return np.clip(c.astype(np.float64) / 255.0, 0.0, 1.0)
    c = c.astype(np.float64)
    if c.size and np.nanmax(c) > 1.0:
        c = c / 255.0
    return np.clip(c, 0.0, 1.0)


def _colors_to_uint8(c) -> np.ndarray:
    c = np.asarray(c)
    if c.dtype == np.uint8:
        return c
    f = _colors_to_float(c)
    return np.round(f * 255.0).astype(np.uint8)


def _format_of(path: Path, fmt: str | None) -> str:
    if fmt is not None:
        f = str(fmt).lower().lstrip(".")
        if f not in set(SUPPORTED_FORMATS.values()):
            raise FileFormatError(
                f"{path}: unknown format {fmt!r}; supported: {sorted(set(SUPPORTED_FORMATS.values()))}"
            )
        return f
    ext = path.suffix.lower()
    if ext not in SUPPORTED_FORMATS:
        raise FileFormatError(
            f"{path}: unknown file extension {ext or '(none)'!r}; supported: {', '.join(SUPPORTED_FORMATS)} "
            "(or pass format=...)"
        )
    return SUPPORTED_FORMATS[ext]


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FileFormatError(f"{path}: is a directory, not a file") from None
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _triangulate(polys: list, path) -> np.ndarray:
    """Fan-triangulate a list of index sequences (each of length >= 3)."""
    tris = []
    for p in polys:
        if len(p) < 3:
            raise _fail(path, f"a face has {len(p)} vertices; faces need at least 3")
        for i in range(1, len(p) - 1):
            tris.append((p[0], p[i], p[i + 1]))
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def _fan(arr: np.ndarray) -> np.ndarray:
    """Fan-triangulate an ``(F, k)`` array of k-gons (k >= 3) into ``(F (k - 2), 3)``."""
    k = arr.shape[1]
    if k == 3:
        return arr.astype(np.int64)
    parts = [np.stack([arr[:, 0], arr[:, i], arr[:, i + 1]], axis=1) for i in range(1, k - 1)]
    return np.stack(parts, axis=1).reshape(-1, 3).astype(np.int64)


def _check_faces(faces, n_points: int, path) -> None:
    if faces is None:
        return
    if faces.size and (faces.min() < 0 or faces.max() >= n_points):
        bad = faces[(faces < 0) | (faces >= n_points)]
        raise _fail(path, f"face indices out of range: {bad[:5].tolist()} (the file has {n_points} vertices)")


# ====================================================================== PLY
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def _ply_header(raw: bytes, path):
    if not raw.startswith(b"ply"):
        raise _fail(path, "not a PLY file (missing the 'ply' magic line)")
    m = re.search(rb"end_header[ \t]*\r?\n", raw)
    if m is None:
        raise _fail(path, "PLY header has no 'end_header' line (file truncated or not PLY)")
    try:
        header = raw[: m.start()].decode("ascii")
    except UnicodeDecodeError:
        raise _fail(path, "PLY header is not ASCII text") from None
    fmt = None
    elements = []  # [name, count, [(prop, kind, dtype, count_dtype)]]
    for ln, line in enumerate(header.splitlines()[1:], start=2):
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) < 2 or tok[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise _fail(path, f"unknown PLY format line {line!r} (line {ln})")
            fmt = tok[1]
        elif tok[0] == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise _fail(path, f"malformed PLY element line {line!r} (line {ln})")
            elements.append([tok[1], int(tok[2]), []])
        elif tok[0] == "property":
            if not elements:
                raise _fail(path, f"PLY property before any element (line {ln})")
            if len(tok) == 5 and tok[1] == "list":
                if tok[2] not in _PLY_TYPES or tok[3] not in _PLY_TYPES:
                    raise _fail(path, f"unknown PLY list types in {line!r} (line {ln})")
                elements[-1][2].append((tok[4], "list", _PLY_TYPES[tok[3]], _PLY_TYPES[tok[2]]))
            elif len(tok) == 3 and tok[1] in _PLY_TYPES:
                elements[-1][2].append((tok[2], "scalar", _PLY_TYPES[tok[1]], None))
            else:
                raise _fail(path, f"malformed or unknown PLY property {line!r} (line {ln})")
        else:
            raise _fail(path, f"unexpected PLY header line {line!r} (line {ln})")
    if fmt is None:
        raise _fail(path, "PLY header has no 'format' line")
    return fmt, elements, m.end()


def _ply_binary_element(buf: memoryview, off: int, name, count, props, endian, path):
    """Parse one binary element; returns (dict of arrays / lists, new offset)."""
    if all(k == "scalar" for _, k, _, _ in props):
        dt = np.dtype([(p, endian + t) for p, _, t, _ in props])
        need = count * dt.itemsize
        if off + need > len(buf):
            raise _fail(
                path,
                f"truncated: element '{name}' needs {need} bytes ({count} x {dt.itemsize}) but only "
                f"{max(len(buf) - off, 0)} remain",
            )
        arr = np.frombuffer(buf, dtype=dt, count=count, offset=off)
        return {p: arr[p] for p, _, _, _ in props}, off + need
    # elements with list properties: try "every list has the length of the first record"
    first = {}
    o = off
    fields = []
    for p, k, t, ct in props:
        if k == "scalar":
            fields.append((p, endian + t))
            o += np.dtype(t).itemsize
        else:
            csz = np.dtype(ct).itemsize
            if o + csz > len(buf):
                raise _fail(path, f"truncated: element '{name}' ends inside its first record")
            n = int(np.frombuffer(buf, dtype=endian + ct, count=1, offset=o)[0])
            first[p] = n
            fields.append((p + "__n", endian + ct))
            fields.append((p, endian + t, (n,)))
            o += csz + n * np.dtype(t).itemsize
    dt = np.dtype(fields)
    need = count * dt.itemsize
    if count == 0:
        return {p: np.zeros((0, first.get(p, 0))) for p, _, _, _ in props}, off
    if off + need <= len(buf):
        arr = np.frombuffer(buf, dtype=dt, count=count, offset=off)
        if all(np.all(arr[p + "__n"] == n) for p, n in first.items()):
            out = {}
            for p, k, _, _ in props:
                out[p] = arr[p]
            return out, off + need
    # general, variable-length records (e.g. mixed triangles and quads)
    out = {p: [] for p, _, _, _ in props}
    o = off
    try:
        for _ in range(count):
            for p, k, t, ct in props:
                if k == "scalar":
                    out[p].append(np.frombuffer(buf, dtype=endian + t, count=1, offset=o)[0])
                    o += np.dtype(t).itemsize
                else:
                    n = int(np.frombuffer(buf, dtype=endian + ct, count=1, offset=o)[0])
                    o += np.dtype(ct).itemsize
                    out[p].append(np.frombuffer(buf, dtype=endian + t, count=n, offset=o).astype(np.int64))
                    o += n * np.dtype(t).itemsize
    except ValueError:
        raise _fail(path, f"truncated: element '{name}' ends before its {count} records") from None
    return out, o


def _ply_ascii_elements(body: str, elements, path):
    toks = body.split()
    pos = 0
    out = {}
    for name, count, props in elements:
        if all(k == "scalar" for _, k, _, _ in props):
            n = count * len(props)
            if pos + n > len(toks):
                raise _fail(path, f"truncated: element '{name}' needs {count} rows of {len(props)} values")
            try:
                vals = np.array(toks[pos : pos + n], dtype=np.float64).reshape(count, len(props))
            except ValueError as exc:
                raise _fail(path, f"malformed number in element '{name}' ({exc})") from None
            pos += n
            out[name] = {p: vals[:, i].astype(t) if t[0] in "iu" else vals[:, i] for i, (p, _, t, _) in enumerate(props)}
            continue
        # elements with lists: fast path for a single list property of uniform length
        if len(props) == 1 and count > 0:
            try:
                n0 = int(toks[pos])
                blk = np.array(toks[pos : pos + count * (n0 + 1)], dtype=np.int64)
                if blk.size == count * (n0 + 1):
                    blk = blk.reshape(count, n0 + 1)
                    if np.all(blk[:, 0] == n0):
                        out[name] = {props[0][0]: blk[:, 1:]}
                        pos += blk.size
                        continue
            except (ValueError, IndexError):
                pass
        rec = {p: [] for p, _, _, _ in props}
        try:
            for _ in range(count):
                for p, k, t, _ in props:
                    if k == "scalar":
                        rec[p].append(float(toks[pos]))
                        pos += 1
                    else:
                        n = int(toks[pos])
                        rec[p].append([int(v) for v in toks[pos + 1 : pos + 1 + n]])
                        if len(rec[p][-1]) != n:
                            raise IndexError
                        pos += 1 + n
        except IndexError:
            raise _fail(path, f"truncated: element '{name}' ends before its {count} records") from None
        except ValueError as exc:
            raise _fail(path, f"malformed value in element '{name}' ({exc})") from None
        out[name] = rec
    return out


_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


def _read_ply(path: Path) -> GeometryData:
    raw = _read_bytes(path)
    fmt, elements, start = _ply_header(raw, path)
    if fmt == "ascii":
        try:
            body = raw[start:].decode("ascii")
        except UnicodeDecodeError:
            raise _fail(path, "ascii PLY body contains non-ASCII bytes") from None
        data = _ply_ascii_elements(body, elements, path)
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        buf = memoryview(raw)
        off = start
        data = {}
        for name, count, props in elements:
            data[name], off = _ply_binary_element(buf, off, name, count, props, endian, path)
    if "vertex" not in data:
        raise _fail(path, "PLY file has no 'vertex' element")
    v = data["vertex"]
    if not all(c in v for c in ("x", "y", "z")):
        raise _fail(path, f"PLY vertex element lacks x/y/z properties (has {sorted(v)})")
    pts = np.stack([np.asarray(v[c], dtype=np.float64) for c in ("x", "y", "z")], axis=1)
    used = {"x", "y", "z"}
    normals = None
    for names in _NORMAL_NAMES:
        if all(c in v for c in names):
            normals = np.stack([np.asarray(v[c], dtype=np.float64) for c in names], axis=1)
            used |= set(names)
            break
    colors = None
    for names in _COLOR_NAMES:
        if all(c in v for c in names):
            colors = np.stack([np.asarray(v[c]) for c in names], axis=1)
            used |= set(names)
            break
    fields = {k: np.asarray(a) for k, a in v.items() if k not in used and not isinstance(a, list)}
    faces = None
    if "face" in data:
        f = data["face"]
        key = next((k for k in ("vertex_indices", "vertex_index") if k in f), None)
        if key is None:
            raise _fail(path, f"PLY face element has no vertex_indices list (has {sorted(f)})")
        fl = f[key]
        faces = _fan(np.asarray(fl, dtype=np.int64)) if isinstance(fl, np.ndarray) else _triangulate(fl, path)
        _check_faces(faces, pts.shape[0], path)
    d = GeometryData(pts, normals, colors, faces, fields, "ply", str(path))
    d.viewpoint = _ply_viewpoint(data.get("camera"), path)
    return d


def _ply_viewpoint(cam, path) -> np.ndarray | None:
    """Sensor position of a PLY ``camera`` element (range-scan format: ``view_px view_py
    view_pz``, then axes and intrinsics, which are not needed here); the first record."""
    if not cam or not all(k in cam for k in ("view_px", "view_py", "view_pz")):
        return None
    v = np.array([np.asarray(cam[k], dtype=np.float64).reshape(-1)[0] for k in ("view_px", "view_py", "view_pz")])
    if not np.all(np.isfinite(v)):
        raise _fail(path, f"PLY camera element has a non-finite view point {v.tolist()}")
    return v


def _write_ply(path: Path, d: GeometryData, *, binary: bool = True, big_endian: bool = False,
               dtype: str = "float64", color_dtype: str = "uint8") -> None:
    ft = {"float64": ("f8", "double"), "float32": ("f4", "float")}
    if dtype not in ft:
        raise InputError(f"dtype must be 'float64' or 'float32', got {dtype!r}")
    if color_dtype not in ("uint8", "float32"):
        raise InputError(f"color_dtype must be 'uint8' or 'float32', got {color_dtype!r}")
    code, pname = ft[dtype]
    N = d.points.shape[0]
    props = [("x", code, pname), ("y", code, pname), ("z", code, pname)]
    cols = [d.points[:, 0], d.points[:, 1], d.points[:, 2]]
    if d.normals is not None:
        props += [("nx", code, pname), ("ny", code, pname), ("nz", code, pname)]
        cols += [d.normals[:, i] for i in range(3)]
    if d.colors is not None:
        if color_dtype == "uint8":
            c = _colors_to_uint8(d.colors)
            props += [(n, "u1", "uchar") for n in ("red", "green", "blue")]
        else:
            c = _colors_to_float(d.colors).astype(np.float32)
            props += [(n, "f4", "float") for n in ("red", "green", "blue")]
        cols += [c[:, i] for i in range(3)]
    fmt = "ascii" if not binary else ("binary_big_endian" if big_endian else "binary_little_endian")
    lines = ["ply", f"format {fmt} 1.0", "comment written by heatfields", f"element vertex {N}"]
    lines += [f"property {p} {n}" for n, _, p in props]
    F = d.faces
    if F is not None:
        lines += [f"element face {F.shape[0]}", "property list uchar int vertex_indices"]
    if d.viewpoint is not None:
        lines += ["element camera 1"] + [f"property double view_p{c}" for c in "xyz"]
    lines.append("end_header")
    header = ("\n".join(lines) + "\n").encode("ascii")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(header)
        if binary:
            e = ">" if big_endian else "<"
            rec = np.empty(N, dtype=[(n, e + c) for n, c, _ in props])
            for (n, _, _), col in zip(props, cols):
                rec[n] = col
            fh.write(rec.tobytes())
            if F is not None:
                fr = np.empty(F.shape[0], dtype=[("n", "u1"), ("v", e + "i4", (3,))])
                fr["n"] = 3
                fr["v"] = F
                fh.write(fr.tobytes())
            if d.viewpoint is not None:
                fh.write(np.asarray(d.viewpoint, dtype=e + "f8").tobytes())
        else:
            fmts = []
            for _, c, _ in props:
                fmts.append("%d" if c == "u1" else ("%.17g" if c == "f8" else "%.9g"))
            table = np.empty((N, len(props)), dtype=object)
            for i, col in enumerate(cols):
                table[:, i] = col.tolist()
            row = " ".join(fmts)
            fh.write("".join(row % tuple(r) + "\n" for r in table).encode("ascii"))
            if F is not None:
                fh.write("".join(f"3 {a} {b} {c}\n" for a, b, c in F.tolist()).encode("ascii"))
            if d.viewpoint is not None:
                fh.write((" ".join("%.17g" % v for v in np.asarray(d.viewpoint, dtype=float)) + "\n").encode("ascii"))


# ====================================================================== OBJ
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


def _read_obj(path: Path) -> GeometryData:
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
            ntok = [q[2] if len(q) >= 3 else "" for q in parts]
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
        ni = _obj_indices(ntok, nn_before, path, "normal") if has_n else None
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


def _write_obj(path: Path, d: GeometryData) -> None:
    out = ["# written by heatfields"]
    P = d.points
    if d.colors is not None:
        C = _colors_to_float(d.colors)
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


# ====================================================================== PCD
_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8",
              ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8"}


def _read_pcd(path: Path) -> GeometryData:
    raw = _read_bytes(path)
    hdr = {}
    pos = 0
    data_kind = None
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        if end < 0:
            raise _fail(path, "PCD header ends before its DATA line (file truncated or not PCD)")
        try:
            line = raw[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise _fail(path, "PCD header is not ASCII text (not a PCD file?)") from None
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        key = tok[0].upper()
        if key == "DATA":
            data_kind = tok[1].lower() if len(tok) > 1 else ""
            break
        if key not in ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS"):
            raise _fail(path, f"unexpected PCD header line {line!r} (not a PCD file?)")
        hdr[key] = tok[1:]
    if data_kind is None:
        raise _fail(path, "PCD header has no DATA line")
    try:
        names = hdr["FIELDS"]
        sizes = [int(s) for s in hdr["SIZE"]]
        types = [t.upper() for t in hdr["TYPE"]]
        counts = [int(c) for c in hdr.get("COUNT", ["1"] * len(names))]
        width = int(hdr.get("WIDTH", ["0"])[0])
        height = int(hdr.get("HEIGHT", ["1"])[0])
        npts = int(hdr["POINTS"][0]) if "POINTS" in hdr else width * height
    except KeyError as exc:
        raise _fail(path, f"PCD header lacks the {exc.args[0]} line") from None
    except (ValueError, IndexError) as exc:
        raise _fail(path, f"malformed PCD header value ({exc})") from None
    if not (len(names) == len(sizes) == len(types) == len(counts)):
        raise _fail(path, f"PCD FIELDS/SIZE/TYPE/COUNT lengths differ ({len(names)}/{len(sizes)}/{len(types)}/{len(counts)})")
    for t, s in zip(types, sizes):
        if (t, s) not in _PCD_TYPES:
            raise _fail(path, f"unsupported PCD field type {t}{s}")
    uniq = []
    seen = {}
    for nme in names:  # PCL pads with "_" fields; make names unique
        seen[nme] = seen.get(nme, 0) + 1
        uniq.append(nme if seen[nme] == 1 else f"{nme}__{seen[nme]}")
    dt = np.dtype([(nme, "<" + _PCD_TYPES[(t, s)], (c,)) if c > 1 else (nme, "<" + _PCD_TYPES[(t, s)])
                   for nme, t, s, c in zip(uniq, types, sizes, counts)])
    if data_kind == "binary_compressed":
        raise _fail(path, "PCD 'DATA binary_compressed' (LZF) is not supported; re-save it as ascii or binary "
                    "(e.g. pcl_convert_pcd_ascii_binary in.pcd out.pcd 1)")
    if data_kind == "binary":
        need = npts * dt.itemsize
        if len(raw) - pos < need:
            raise _fail(path, f"truncated: {npts} points of {dt.itemsize} bytes need {need} bytes of data, "
                        f"found {len(raw) - pos}")
        arr = np.frombuffer(raw, dtype=dt, count=npts, offset=pos)
        cols = {nme: arr[nme] for nme in uniq}
    elif data_kind == "ascii":
        try:
            toks = raw[pos:].decode("ascii").split()
        except UnicodeDecodeError:
            raise _fail(path, "ascii PCD data contains non-ASCII bytes") from None
        width_tot = sum(counts)
        if len(toks) < npts * width_tot:
            raise _fail(path, f"truncated: {npts} points of {width_tot} values need {npts * width_tot} numbers, "
                        f"found {len(toks)}")
        try:
            table = np.array(toks[: npts * width_tot], dtype=np.float64).reshape(npts, width_tot)
        except ValueError as exc:
            raise _fail(path, f"malformed number in PCD data ({exc})") from None
        cols = {}
        j = 0
        for nme, t, s, c in zip(uniq, types, sizes, counts):
            blk = table[:, j : j + c]
            j += c
            code = _PCD_TYPES[(t, s)]
            if nme in ("rgb", "rgba") and t == "F":
                cols[nme] = blk[:, 0].astype(np.float32)
            else:
                cols[nme] = (blk[:, 0] if c == 1 else blk).astype(code)
    else:
        raise _fail(path, f"unknown PCD DATA kind {data_kind!r} (expected ascii or binary)")
    if not all(c in cols for c in ("x", "y", "z")):
        raise _fail(path, f"PCD file lacks x/y/z fields (has {names})")
    pts = np.stack([np.asarray(cols[c], dtype=np.float64) for c in ("x", "y", "z")], axis=1)
    used = {"x", "y", "z"}
    normals = None
    if all(c in cols for c in ("normal_x", "normal_y", "normal_z")):
        normals = np.stack([np.asarray(cols[c], dtype=np.float64) for c in ("normal_x", "normal_y", "normal_z")], axis=1)
        used |= {"normal_x", "normal_y", "normal_z"}
    colors = None
    for key in ("rgb", "rgba"):
        if key in cols:
            v = np.asarray(cols[key])
            u = v.astype(np.float32).view(np.uint32) if v.dtype.kind == "f" else v.astype(np.uint32)
            colors = np.stack([(u >> 16) & 255, (u >> 8) & 255, u & 255], axis=1).astype(np.uint8)
            used.add(key)
            break
    fields = {k: np.asarray(a) for k, a in cols.items() if k not in used and not k.startswith("_")}
    d = GeometryData(pts, normals, colors, None, fields, "pcd", str(path))
    d.viewpoint, d.viewpoint_note = _pcd_viewpoint(hdr.get("VIEWPOINT"), raw, path)
    return d


def _pcd_viewpoint(tok, raw: bytes, path) -> tuple[np.ndarray | None, str]:
    """Sensor position from a PCD ``VIEWPOINT tx ty tz qw qx qy qz`` line. PCL and Open3D write
    the identity pose ``0 0 0 1 0 0 0`` for every cloud, whatever its frame, so that pose is
    taken as unknown (a note says so); so is any pose in a file heatfields wrote without one."""
    if tok is None:
        return None, ""
    try:
        v = np.array([float(t) for t in tok[:7]])
    except ValueError:
        raise _fail(path, f"malformed PCD VIEWPOINT line {' '.join(tok)!r}") from None
    if v.size != 7 or not np.all(np.isfinite(v)):
        raise _fail(path, f"PCD VIEWPOINT needs 7 finite numbers (tx ty tz qw qx qy qz), got {' '.join(tok)!r}")
    if b"# heatfields: viewpoint unknown" in raw[:4096]:
        return None, ""
    if np.array_equal(v, [0, 0, 0, 1, 0, 0, 0]):
        return None, ("the PCD VIEWPOINT is the default identity pose, which PCL and Open3D write for every cloud, so it "
                      "was not taken as the camera (pass --viewpoint 0,0,0 if the points are in the sensor frame)")
    return v[:3].copy(), ""


def _write_pcd(path: Path, d: GeometryData, *, binary: bool = True, dtype: str = "float32") -> None:
    if dtype not in ("float32", "float64"):
        raise InputError(f"dtype must be 'float32' or 'float64', got {dtype!r}")
    size = 4 if dtype == "float32" else 8
    code = "<f4" if size == 4 else "<f8"
    names, cols, fmts = ["x", "y", "z"], [d.points[:, i] for i in range(3)], ["F"] * 3
    if d.normals is not None:
        names += ["normal_x", "normal_y", "normal_z"]
        cols += [d.normals[:, i] for i in range(3)]
        fmts += ["F"] * 3
    rgb = None
    if d.colors is not None:
        c = _colors_to_uint8(d.colors).astype(np.uint32)
        rgb = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype(np.uint32).view(np.float32)
    N = d.points.shape[0]
    all_names = names + (["rgb"] if rgb is not None else [])
    head = [
        "# .PCD v0.7 - written by heatfields" + ("" if d.viewpoint is not None else "\n# heatfields: viewpoint unknown"),
        "VERSION 0.7",
        "FIELDS " + " ".join(all_names),
        "SIZE " + " ".join([str(size)] * len(names) + (["4"] if rgb is not None else [])),
        "TYPE " + " ".join(fmts + (["F"] if rgb is not None else [])),
        "COUNT " + " ".join(["1"] * len(all_names)),
        f"WIDTH {N}",
        "HEIGHT 1",
        _pcd_viewpoint_line(d.viewpoint),
        f"POINTS {N}",
        "DATA " + ("binary" if binary else "ascii"),
    ]
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode("ascii"))
        if binary:
            fields = [(n, code) for n in names] + ([("rgb", "<f4")] if rgb is not None else [])
            rec = np.empty(N, dtype=fields)
            for n, col in zip(names, cols):
                rec[n] = col
            if rgb is not None:
                rec["rgb"] = rgb
            fh.write(rec.tobytes())
        else:
            ff = "%.17g" if size == 8 else "%.9g"
            num = np.stack([np.asarray(c, dtype=np.float64 if size == 8 else np.float32) for c in cols], axis=1)
            lines = []
            for i in range(N):
                s = " ".join(ff % v for v in num[i].tolist())
                if rgb is not None:
                    s += " %.9g" % float(rgb[i])
                lines.append(s)
            fh.write(("\n".join(lines) + "\n").encode("ascii"))


def _pcd_viewpoint_line(vp) -> str:
    if vp is None:
        return "VIEWPOINT 0 0 0 1 0 0 0"
    return "VIEWPOINT " + " ".join("%.17g" % float(x) for x in vp) + " 1 0 0 0"


# ====================================================================== XYZ
def _split_columns(A: np.ndarray, columns: str | None, path) -> tuple:
    n = A.shape[1]
    layouts = {"xyz": 3, "xyzn": 6, "xyzrgb": 6, "xyznrgb": 9}
    if columns is None:
        if n == 3:
            columns = "xyz"
        elif n == 9:
            columns = "xyznrgb"
        elif n == 6:
            ln = np.linalg.norm(A[:, 3:6], axis=1)
            if np.all(np.abs(ln - 1.0) < 1e-3):
                columns = "xyzn"
            elif np.all((A[:, 3:6] >= 0) & (A[:, 3:6] <= 255)):
                columns = "xyzrgb"
            else:
                raise _fail(path, "6 columns that are neither unit normals nor colours in [0, 255]; pass "
                            "columns='xyzn' or 'xyzrgb'")
        else:
            raise _fail(path, f"{n} columns per row; expected 3 (x y z), 6 (+ normals or colours) or 9 "
                        "(x y z nx ny nz r g b)")
    if columns not in layouts:
        raise InputError(f"columns must be one of {sorted(layouts)}, got {columns!r}")
    if n < layouts[columns]:
        raise _fail(path, f"columns={columns!r} needs {layouts[columns]} values per row, the file has {n}")
    pts = A[:, :3]
    normals = A[:, 3:6] if columns in ("xyzn", "xyznrgb") else None
    colors = None
    if columns in ("xyzrgb", "xyznrgb"):
        c = A[:, 3:6] if columns == "xyzrgb" else A[:, 6:9]
        if np.all(c == np.round(c)) and c.max(initial=0) > 1:
            colors = c.astype(np.uint8)
        else:
            colors = c
    return pts, normals, colors


def _read_xyz(path: Path, columns: str | None = None) -> GeometryData:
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


def _write_xyz(path: Path, d: GeometryData) -> None:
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


# ====================================================================== NPY / NPZ
def _read_npy(path: Path, columns: str | None = None) -> GeometryData:
    _read_bytes(path)  # existence / readability errors
    try:
        A = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise _fail(path, f"malformed or truncated .npy file ({exc})") from None
    if A.ndim != 2 or A.shape[1] not in (3, 6, 9) or A.dtype.kind not in "fiu":
        raise _fail(path, f".npy must hold a numeric (N, 3) or (N, 6) array, got {A.shape} {A.dtype}")
    pts, normals, colors = _split_columns(A.astype(np.float64), columns, path)
    return GeometryData(pts, normals, colors, None, {}, "npy", str(path))


def _read_npz(path: Path) -> GeometryData:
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


def _write_npy(path: Path, d: GeometryData) -> None:
    A = d.points if d.normals is None else np.concatenate([d.points, d.normals], axis=1)
    with atomic_path(path, suffix=".npy") as tmp:
        np.save(tmp, A)


def _write_npz(path: Path, d: GeometryData) -> None:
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
        np.savez_compressed(tmp, **arrs)


# ====================================================================== public API
def load_data(path, *, format: str | None = None, columns: str | None = None) -> GeometryData:
    """Read the raw arrays of a geometry file (see the module docstring for the formats).

    Args:
        path: file path.
        format: override the extension ("ply", "obj", "pcd", "xyz", "npy", "npz").
        columns: for XYZ / NPY only, the column layout "xyz", "xyzn", "xyzrgb" or "xyznrgb"
            (default: inferred; 6 columns are normals when the rows have unit length).

    Raises:
        FileFormatError: unknown extension, missing/unreadable, truncated or malformed file.
    """
    p = Path(os.fspath(path))
    fmt = _format_of(p, format)
    try:
        if fmt == "ply":
            d = _read_ply(p)
        elif fmt == "obj":
            d = _read_obj(p)
        elif fmt == "pcd":
            d = _read_pcd(p)
        elif fmt == "xyz":
            d = _read_xyz(p, columns)
        elif fmt == "npy":
            d = _read_npy(p, columns)
        else:
            d = _read_npz(p)
    except FileFormatError:
        raise
    except (ValueError, IndexError, TypeError, OverflowError, MemoryError) as exc:
        raise _fail(p, f"malformed {fmt.upper()} file ({type(exc).__name__}: {exc})") from None
    if d.points.shape[0] == 0:
        raise _fail(p, "the file contains no points")
    return d


def load(path, *, as_cloud: bool = False, format: str | None = None, columns: str | None = None, **kwargs):
    """Load a point cloud or mesh file.

    Args:
        path: a ``.ply``, ``.obj``, ``.pcd``, ``.xyz``/``.txt``, ``.npy`` or ``.npz`` file.
        as_cloud: for files with faces, return the vertices as a ``PointCloud`` (with the file's
            normals, else the mesh's area-weighted vertex normals) instead of a ``Mesh``.
        format, columns: see :func:`load_data`.
        **kwargs: forwarded to the constructor of the result: ``PointCloud`` (``k``,
            ``viewpoint``, ``on_duplicates``, ``name``) or ``Mesh`` (``orient``,
            ``remove_unreferenced``, ``name``).

    Returns:
        :class:`~heatfields.PointCloud` (colours as float 0-1, normals from the file if it has
        them) or :class:`~heatfields.geometry.Mesh`. For the red "target" channel of the real
        scans use :func:`target_weights` / :func:`target_mask`.
    """
    d = load_data(path, format=format, columns=columns)
    kwargs.setdefault("name", Path(os.fspath(path)).stem)
    _viewpoint_kwargs(d, kwargs, mesh=d.faces is not None and not as_cloud)
    colors = d.colors_float()
    finite = np.all(np.isfinite(d.points), axis=1)
    if d.faces is not None:
        if not finite.all():
            raise _fail(path, f"{int((~finite).sum())} mesh vertices have non-finite coordinates")
        if not as_cloud:
            return Mesh(d.points, d.faces, colors=colors, **kwargs)
        normals = d.normals
        if normals is None:
            m = Mesh(d.points, d.faces, remove_unreferenced=True)
            if m.n_vertices == d.n_points:
                normals = np.asarray(m.vertex_normals)
        return PointCloud(d.points, normals=normals, colors=colors, **kwargs)
    pts, normals = d.points, d.normals
    if not finite.all():
        warnings.warn(
            f"{path}: dropped {int((~finite).sum())} of {finite.size} points with non-finite coordinates",
            HeatfieldsWarning,
            stacklevel=2,
        )
        pts = pts[finite]
        normals = None if normals is None else normals[finite]
        colors = None if colors is None else colors[finite]
    if normals is not None and not np.all(np.isfinite(normals)):
        normals = None
    if normals is not None and np.any(np.linalg.norm(normals, axis=1) < 1e-12):
        normals = None  # zero normals mean "unknown" in many writers; estimate instead
    cloud = PointCloud(pts, normals=normals, colors=colors, **kwargs)
    if not finite.all():  # kept_index maps to the file's rows
        cloud.kept_index = np.flatnonzero(finite)[cloud.kept_index]
    return cloud


def _viewpoint_kwargs(d: GeometryData, kwargs: dict, mesh: bool) -> None:
    """The file's viewpoint goes to the PointCloud (source "file") unless the caller gave one."""
    if mesh:
        return
    kwargs.setdefault("warn_ambiguous", True)
    if kwargs.get("viewpoint") is not None:
        kwargs.setdefault("viewpoint_source", "user")
    elif d.viewpoint is not None:
        kwargs["viewpoint"] = d.viewpoint
        kwargs["viewpoint_source"] = "file"
    elif d.viewpoint_note:
        warnings.warn(f"{d.path}: {d.viewpoint_note}", HeatfieldsWarning, stacklevel=3)


def _as_data(geom, write_normals) -> GeometryData:
    if isinstance(geom, GeometryData):
        return geom
    if isinstance(geom, Mesh):
        return GeometryData(
            np.asarray(geom.vertices),
            np.asarray(geom.vertex_normals) if write_normals is not False else None,
            None if geom.colors is None else np.asarray(geom.colors),
            np.asarray(geom.faces),
        )
    if isinstance(geom, PointCloud):
        known = getattr(geom, "has_normals", False)
        nrm = None
        if write_normals is True or (write_normals is None and known):
            nrm = np.asarray(geom.normals)
        vp = None if geom.viewpoint is None else np.asarray(geom.viewpoint, dtype=np.float64)
        return GeometryData(np.asarray(geom.points), nrm, None if geom.colors is None else np.asarray(geom.colors),
                            viewpoint=vp)
    try:
        arr = np.asarray(geom, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.ndim == 2 and arr.shape[1] == 3:
        return GeometryData(arr)
    raise InputError(
        f"save() takes a PointCloud, Mesh, GeometryData or an (N, 3) array, got {type(geom).__name__}"
    )


def save(path, geom, *, format: str | None = None, binary: bool = True, big_endian: bool = False,
         dtype: str | None = None, color_dtype: str = "uint8", write_normals: bool | None = None) -> Path:
    """Write a point cloud or mesh (atomically). Returns the path.

    Args:
        path: destination; the extension selects the format (or pass ``format``).
        geom: ``PointCloud``, ``Mesh``, :class:`GeometryData` or ``(N, 3)`` points.
        binary: PLY / PCD: binary (default) or ascii.
        big_endian: PLY only: ``binary_big_endian`` instead of little endian.
        dtype: "float64" or "float32" for coordinates and normals (PLY default float64, PCD
            default float32 as PCL expects).
        color_dtype: PLY colours as "uint8" (default) or "float32" (0-1).
        write_normals: None (default) writes normals a cloud already has (given or computed)
            and a mesh's vertex normals; True computes them if needed; False omits them.

    Faces are written by PLY, OBJ and NPZ; PCD, XYZ and NPY hold points only (a mesh is saved
    as its vertices there).
    """
    p = Path(os.fspath(path))
    fmt = _format_of(p, format)
    d = _as_data(geom, write_normals)
    d.points = np.asarray(d.points, dtype=np.float64)
    if fmt == "ply":
        _write_ply(p, d, binary=binary, big_endian=big_endian, dtype=dtype or "float64", color_dtype=color_dtype)
    elif fmt == "obj":
        _write_obj(p, d)
    elif fmt == "pcd":
        _write_pcd(p, d, binary=binary, dtype=dtype or "float32")
    elif fmt == "xyz":
        _write_xyz(p, d)
    elif fmt == "npy":
        _write_npy(p, d)
    else:
        _write_npz(p, d)
    return p


# ====================================================================== targets from colour
def _colors_of(source) -> np.ndarray:
    if isinstance(source, (str, os.PathLike)):
        source = load_data(source)
    if isinstance(source, GeometryData):
        c = source.colors_float()
    elif isinstance(source, (PointCloud, Mesh)):
        c = source.colors
    else:
        c = _colors_to_float(np.asarray(source))
    if c is None:
        raise InputError("the geometry has no colours, so it carries no red target channel")
    c = np.asarray(c, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] < 3:
        raise InputError(f"colours must have shape (N, 3), got {c.shape}")
    return c


def target_weights(source, *, exclusive: bool = False) -> np.ndarray:
    """Target weights ``(N,)`` in [0, 1] from the red channel (the real scans mark the coverage
    target q with red = 255, everything else black).

    Args:
        source: a ``PointCloud`` / ``Mesh`` with colours, a :class:`GeometryData`, a file path,
            or an ``(N, 3)`` colour array (uint8 0-255 or float 0-1).
        exclusive: use "redness" ``clip(r - max(g, b), 0, 1)`` instead of ``r`` (so white or
            grey points are not targets, for scans with real colours).
    """
    c = _colors_of(source)
    if exclusive:
        return np.clip(c[:, 0] - np.maximum(c[:, 1], c[:, 2]), 0.0, 1.0)
    return np.clip(c[:, 0], 0.0, 1.0)


def target_mask(source, *, threshold: float = 0.5, exclusive: bool = False) -> np.ndarray:
    """Boolean target mask ``(N,)``: :func:`target_weights` ``> threshold``."""
    return target_weights(source, exclusive=exclusive) > float(threshold)
