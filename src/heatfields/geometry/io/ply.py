"""PLY: ascii and binary little / big endian; any scalar property types; faces as ``list`` properties."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ..._io import atomic_path
from ...errors import InputError
from ._common import (
    GeometryData,
    _check_faces,
    _colors_to_float,
    _colors_to_uint8,
    _fail,
    _fan,
    _read_bytes,
    _triangulate,
)

__all__ = ["read_ply", "write_ply"]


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
    elements: list[Any] = []  # [name, count, [(prop, kind, dtype, count_dtype)]]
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
            have = max(len(buf) - off, 0)
            raise _fail(
                path,
                f"the header says {count} '{name}' records of {dt.itemsize} bytes ({need} bytes) but only {have} bytes "
                f"remain, {have // dt.itemsize} whole records (truncated file, or a wrong count in the header)",
            )
        arr = np.frombuffer(buf, dtype=dt, count=count, offset=off)
        return {p: arr[p] for p, _, _, _ in props}, off + need
    # elements with list properties: try "every list has the length of the first record"
    first = {}
    o = off
    fields: list[Any] = []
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
            out: dict[str, Any] = {}
            for p, _k, _, _ in props:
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
    out: dict[str, Any] = {}
    for name, count, props in elements:
        if all(k == "scalar" for _, k, _, _ in props):
            n = count * len(props)
            if pos + n > len(toks):
                have = (len(toks) - pos) // len(props)
                raise _fail(path, f"the header says {count} '{name}' rows of {len(props)} values but the data holds "
                            f"only {have} (truncated file, or a wrong count in the header)")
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
        rec: dict[str, list] = {p: [] for p, _, _, _ in props}
        try:
            for _ in range(count):
                for p, k, _t, _ in props:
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
    extra = len(toks) - pos
    if extra:
        last, lcount, lprops = elements[-1] if elements else ("vertex", 0, [])
        if all(k == "scalar" for _, k, _, _ in lprops) and lprops and extra % len(lprops) == 0:
            raise _fail(path, f"the header says {lcount} '{last}' rows but the data holds {lcount + extra // len(lprops)} "
                        f"({extra // len(lprops)} more rows of {len(lprops)} values after the declared ones); fix the "
                        f"'element {last}' count in the header")
        raise _fail(path, f"{extra} values after the {', '.join(f'{c} {n!r}' for n, c, _ in elements)} rows the header "
                    "declares: the header counts disagree with the data")
    return out


_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


def read_ply(path: Path) -> GeometryData:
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
        extra = len(buf) - off
        if extra > 0 and raw[off:].strip(b" \t\r\n\x00"):  # trailing padding / newline is harmless
            last, lcount, lprops = elements[-1]
            size = np.dtype([(p, endian + t) for p, _, t, _ in lprops]).itemsize if all(
                k == "scalar" for _, k, _, _ in lprops) and lprops else 0
            if size and extra % size == 0:
                raise _fail(path, f"the header says {lcount} '{last}' records but the data holds "
                            f"{lcount + extra // size} ({extra} bytes after the declared ones); fix the "
                            f"'element {last}' count in the header")
            raise _fail(path, f"{extra} bytes after the records the header declares "
                        f"({', '.join(f'{c} {n!r}' for n, c, _ in elements)}): the header counts disagree with the data")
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


def write_ply(path: Path, d: GeometryData, *, binary: bool = True, big_endian: bool = False,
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
            c = np.asarray(_colors_to_float(d.colors), dtype=np.float32)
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
            for _, code_p, _ in props:
                fmts.append("%d" if code_p == "u1" else ("%.17g" if code_p == "f8" else "%.9g"))
            table = np.empty((N, len(props)), dtype=object)
            for i, col in enumerate(cols):
                table[:, i] = col.tolist()
            row = " ".join(fmts)
            fh.write("".join(row % tuple(r) + "\n" for r in table).encode("ascii"))
            if F is not None:
                fh.write("".join(f"3 {a} {b} {c}\n" for a, b, c in F.tolist()).encode("ascii"))
            if d.viewpoint is not None:
                fh.write((" ".join(f"{v:.17g}" for v in np.asarray(d.viewpoint, dtype=float).tolist()) + "\n").encode("ascii"))
