"""Shared pieces of the geometry readers and writers: the raw-array record and small helpers."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, InputError

__all__ = ["GeometryData", "as_path", "check_regular_file"]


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
    if f is None:
        raise InputError("colours are required here")
    return np.round(f * 255.0).astype(np.uint8)




def as_path(path, what: str = "path") -> Path:
    """``path`` as a :class:`~pathlib.Path`, refusing what is not a file name: ``None``, numbers,
    ``bytes`` contents and open file objects raise :class:`InputError` (pass the file's name;
    readers need the name for the format and for error messages)."""
    if isinstance(path, Path):
        return path
    if isinstance(path, str):
        if not path.strip():
            raise InputError(f"{what} is an empty string; give a file name")
        if "\x00" in path:
            raise InputError(f"{what} contains a NUL character: {path!r}")
        return Path(path)
    if isinstance(path, (bytes, bytearray, memoryview)):
        raise InputError(f"{what} must be a file name (str or pathlib.Path), got {type(path).__name__} "
                         "(file contents are not accepted: write them to a file, or decode a bytes name with "
                         ".decode())")
    if hasattr(path, "read") or hasattr(path, "fileno"):
        name = getattr(path, "name", None)
        hint = f"; pass its name, e.g. load({name!r})" if isinstance(name, str) else ""
        raise InputError(f"{what} must be a file name (str or pathlib.Path), got an open file object "
                         f"({type(path).__name__}){hint}")
    if hasattr(path, "__fspath__"):
        p = path.__fspath__()
        if isinstance(p, str):
            return Path(p)
    raise InputError(f"{what} must be a file name (str or pathlib.Path), got {type(path).__name__} ({path!r:.60})")


def check_regular_file(path: Path) -> int:
    """Stat ``path`` (never opening it: a FIFO would block) and refuse what is not a regular
    file -- missing, a directory, a FIFO, a socket, a device -- with :class:`FileFormatError`.
    Returns the size in bytes."""
    import stat as _stat

    try:
        st = path.stat()
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such file") from None
    except NotADirectoryError:
        raise FileFormatError(f"{path}: no such file (a component of the path is not a folder)") from None
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    mode = st.st_mode
    if _stat.S_ISREG(mode):
        return int(st.st_size)
    kind = ("a directory" if _stat.S_ISDIR(mode) else "a FIFO (named pipe)" if _stat.S_ISFIFO(mode)
            else "a socket" if _stat.S_ISSOCK(mode) else "a character device" if _stat.S_ISCHR(mode)
            else "a block device" if _stat.S_ISBLK(mode) else "not a regular file")
    raise FileFormatError(f"{path}: is {kind}, not a regular file; give a point-cloud or mesh file")


def _read_bytes(path: Path) -> bytes:
    check_regular_file(path)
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
