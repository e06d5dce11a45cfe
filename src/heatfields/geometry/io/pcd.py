"""PCL PCD: ``DATA ascii`` and ``binary``; ``x y z``, normals, packed ``rgb`` / ``rgba``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..._io import atomic_path
from ...errors import InputError
from ._common import GeometryData, _colors_to_uint8, _fail, _read_bytes

__all__ = ["read_pcd", "write_pcd"]


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8",
              ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8"}


def read_pcd(path: Path) -> GeometryData:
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
    if npts < 0 or width < 0 or height < 0:
        raise _fail(path, f"negative PCD header count (POINTS {npts}, WIDTH {width}, HEIGHT {height})")
    if "POINTS" in hdr and "WIDTH" in hdr and width * height != npts:
        raise _fail(path, f"the PCD header disagrees with itself: POINTS {npts} but WIDTH x HEIGHT = {width} x {height} "
                    f"= {width * height}")
    if not (len(names) == len(sizes) == len(types) == len(counts)):
        raise _fail(path, f"PCD FIELDS/SIZE/TYPE/COUNT lengths differ ({len(names)}/{len(sizes)}/{len(types)}/{len(counts)})")
    if any(c < 1 for c in counts) or any(s < 1 for s in sizes):
        raise _fail(path, f"PCD COUNT and SIZE values must be >= 1, got COUNT {counts} SIZE {sizes}")
    for t, s in zip(types, sizes):
        if (t, s) not in _PCD_TYPES:
            raise _fail(path, f"unsupported PCD field type {t}{s}")
    uniq = []
    seen: dict[str, int] = {}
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
        have = len(raw) - pos
        if have < need:
            raise _fail(path, f"the header says POINTS {npts} of {dt.itemsize} bytes ({need} bytes) but the data holds "
                        f"{have} bytes, {have // max(dt.itemsize, 1)} whole points (truncated file, or a wrong count)")
        if have > need and raw[pos + need:].strip(b" \t\r\n\x00"):
            extra = have - need
            true = f"{npts + extra // dt.itemsize} points" if extra % dt.itemsize == 0 else f"{extra} more bytes"
            raise _fail(path, f"the header says POINTS {npts} but the data holds {true}; fix the POINTS / WIDTH "
                        "count in the header")
        arr = np.frombuffer(raw, dtype=dt, count=npts, offset=pos)
        cols = {nme: arr[nme] for nme in uniq}
    elif data_kind == "ascii":
        try:
            toks = raw[pos:].decode("ascii").split()
        except UnicodeDecodeError:
            raise _fail(path, "ascii PCD data contains non-ASCII bytes") from None
        width_tot = sum(counts)
        if len(toks) != npts * width_tot:
            ratio = len(toks) / max(width_tot, 1)
            what = f"{len(toks) // width_tot} points" if len(toks) % width_tot == 0 else f"{ratio:.1f} rows"
            raise _fail(path, f"the header says POINTS {npts} of {width_tot} values but the data holds {what} "
                        f"({len(toks)} numbers); "
                        + ("truncated file, or a wrong count in the header" if len(toks) < npts * width_tot
                           else "fix the POINTS / WIDTH count in the header"))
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


def write_pcd(path: Path, d: GeometryData, *, binary: bool = True, dtype: str = "float32") -> None:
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
                    s += f" {float(rgb[i]):.9g}"
                lines.append(s)
            fh.write(("\n".join(lines) + "\n").encode("ascii"))


def _pcd_viewpoint_line(vp) -> str:
    if vp is None:
        return "VIEWPOINT 0 0 0 1 0 0 0"
    return "VIEWPOINT " + " ".join(f"{float(x):.17g}" for x in vp) + " 1 0 0 0"
