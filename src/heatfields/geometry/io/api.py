"""``load``, ``load_data`` and ``save``: the format-independent entry points (formats come
from :mod:`heatfields.geometry.io.registry`)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, HeatfieldsWarning, InputError
from ..mesh import Mesh
from ..pointcloud import PointCloud
from ._common import GeometryData, _fail
from .registry import format_of

__all__ = ["load", "load_data", "save"]


def load_data(path, *, format: str | None = None, columns: str | None = None) -> GeometryData:
    """Read the raw arrays of a geometry file (see the module docstring for the formats).

    Args:
        path: file path.
        format: override the extension (a name of the registry: "ply", "obj", "pcd", "xyz",
            "npy", "npz", "stl", "off", "glb").
        columns: for XYZ / NPY only, the column layout "xyz", "xyzn", "xyzrgb" or "xyznrgb"
            (default: inferred; 6 columns are normals when the rows have unit length).

    Raises:
        FileFormatError: unknown extension, missing/unreadable, truncated or malformed file.
    """
    p = Path(os.fspath(path))
    fmt = format_of(p, format)
    if fmt.read is None:
        raise _fail(p, f"{fmt.name.upper()} is a write-only format here")
    options = {"columns": columns}
    try:
        d = fmt.read(p, **{k: v for k, v in options.items() if k in fmt.read_options})
    except FileFormatError:
        raise
    except (ValueError, IndexError, TypeError, OverflowError, MemoryError) as exc:
        raise _fail(p, f"malformed {fmt.name.upper()} file ({type(exc).__name__}: {exc})") from None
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
    return PointCloud(pts, normals=normals, colors=colors, **kwargs)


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
        return GeometryData(np.asarray(geom.points), nrm, None if geom.colors is None else np.asarray(geom.colors))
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
    fmt = format_of(p, format)
    if fmt.write is None:
        raise FileFormatError(f"{p}: {fmt.name.upper()} files can be read but not written; save as .ply or .obj")
    d = _as_data(geom, write_normals)
    d.points = np.asarray(d.points, dtype=np.float64)
    options = {"binary": binary, "big_endian": big_endian, "dtype": dtype, "color_dtype": color_dtype}
    # None means "the format's default" (PLY float64, PCD float32)
    fmt.write(p, d, **{k: v for k, v in options.items() if k in fmt.write_options and v is not None})
    return p
