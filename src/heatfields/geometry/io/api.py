"""``load``, ``load_data`` and ``save``: the format-independent entry points (formats come
from :mod:`heatfields.geometry.io.registry`)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, HeatfieldsWarning, InputError, UnitsWarning
from ..mesh import Mesh
from ..pointcloud import PointCloud
from ..voxel import looks_like_millimetres, voxel_downsample
from ._common import GeometryData, _fail, as_path, check_regular_file
from .registry import format_of

__all__ = ["load", "load_data", "save", "from_data"]


def load_data(path, *, format: str | None = None, columns: str | None = None) -> GeometryData:
    """Read the raw arrays of a geometry file (see the module docstring for the formats).

    Args:
        path: file path.
        format: override the extension (a name of the registry: "ply", "obj", "pcd", "xyz",
            "npy", "npz", "stl", "off", "glb").
        columns: for XYZ / NPY only, the column layout "xyz", "xyzn", "xyzrgb" or "xyznrgb"
            (default: inferred; 6 columns are normals when the rows have unit length).

    Raises:
        InputError: ``path`` is not a file name (None, a number, bytes, an open file object:
            pass the file's name instead).
        FileFormatError: unknown extension, missing/unreadable, not a regular file (a folder,
            FIFO or device is refused by its type, without opening it), truncated or malformed
            file, header counts that disagree with the data.
    """
    p = as_path(path)
    if p.exists() or p.is_symlink():
        check_regular_file(p)  # by type, before opening: a FIFO would block
    fmt = format_of(p, format)
    check_regular_file(p)
    if fmt.read is None:
        raise _fail(p, f"{fmt.name.upper()} is a write-only format here")
    options = {"columns": columns}
    try:
        d = fmt.read(p, **{k: v for k, v in options.items() if k in fmt.read_options})
    except (FileFormatError, InputError):
        raise
    except Exception as exc:  # a reader failing on bad bytes, whatever the parser raised: the file is malformed
        raise _fail(p, f"malformed {fmt.name.upper()} file ({type(exc).__name__}: {exc})") from None
    if d.points.shape[0] == 0:
        raise _fail(p, "the file contains no points")
    return d


def load(path, *, as_cloud: bool = False, format: str | None = None, columns: str | None = None,
         units: str = "auto", voxel: float | None = None, **kwargs):
    """Load a point cloud or mesh file.

    Args:
        path: a ``.ply``, ``.obj``, ``.pcd``, ``.xyz``/``.txt``, ``.npy``, ``.npz``, ``.stl``,
            ``.off`` or ``.glb`` file name (str or Path; open file objects and bytes are refused
            with :class:`~heatfields.errors.InputError`: pass the name).
        as_cloud: for files with faces, return the vertices as a ``PointCloud`` (with the file's
            normals, else the mesh's area-weighted vertex normals) instead of a ``Mesh``.
        format, columns: see :func:`load_data`.
        units: "m" (the file is in metres), "mm" (millimetres: coordinates are scaled by 1e-3)
            or "auto" (default: metres, with a :class:`~heatfields.errors.UnitsWarning` when the
            bounding-box diagonal exceeds 20 m, which looks like a millimetre scan).
        voxel: optional voxel size [m, after ``units``]: down-sample to one point per occupied
            cube (its centroid; :func:`~heatfields.geometry.voxel.voxel_downsample`) before
            building the cloud. Point clouds only.
        **kwargs: forwarded to the constructor of the result: ``PointCloud`` (``k``,
            ``viewpoint``, ``on_duplicates``, ``name``) or ``Mesh`` (``orient``,
            ``remove_unreferenced``, ``name``).

    Returns:
        :class:`~heatfields.PointCloud` (colours as float 0-1, normals from the file if it has
        them) or :class:`~heatfields.geometry.Mesh`. A cloud's ``file_rows`` (also
        ``kept_index``) gives, for each of its points, the row of the file it came from: rows
        with non-finite coordinates are dropped (with a warning), merged duplicates and voxel
        cells keep one representative row. For the red "target" channel of the real
        scans use :func:`target_weights` / :func:`target_mask`.
    """
    if units not in ("m", "mm", "auto"):
        raise InputError(f"units must be 'm', 'mm' or 'auto', got {units!r}")
    d = load_data(path, format=format, columns=columns)
    return from_data(d, path, as_cloud=as_cloud, units=units, voxel=voxel, **kwargs)


def from_data(d: GeometryData, path, *, as_cloud: bool = False, units: str = "auto", voxel: float | None = None,
              **kwargs):
    """The second half of :func:`load`: the cloud or mesh of arrays already read by
    :func:`load_data` (so a caller can look at the raw size first, e.g. to estimate the cost)."""
    if units not in ("m", "mm", "auto"):
        raise InputError(f"units must be 'm', 'mm' or 'auto', got {units!r}")
    path = as_path(path)
    kwargs.setdefault("name", path.stem)
    _viewpoint_kwargs(d, kwargs, mesh=d.faces is not None and not as_cloud)
    colors = d.colors_float()
    finite = np.all(np.isfinite(d.points), axis=1)
    scale = 1e-3 if units == "mm" else 1.0
    if scale != 1.0 and kwargs.get("viewpoint") is not None and kwargs.get("viewpoint_source") == "file":
        kwargs["viewpoint"] = np.asarray(kwargs["viewpoint"], dtype=np.float64) * scale
    if units == "auto":
        suspect, diag = looks_like_millimetres(d.points[finite])
        if suspect:
            warnings.warn(
                f"{path}: the points span a {diag:.4g} m bounding-box diagonal, which looks like a millimetre scan read "
                "as metres; pass units='mm' (--units mm) to scale by 1e-3, or units='m' (--units m) if it really is "
                "that large",
                UnitsWarning,
                stacklevel=2,
            )
    if voxel is not None and d.faces is not None and not as_cloud:
        raise InputError(f"{path}: voxel down-sampling makes a point cloud; pass as_cloud=True (a mesh keeps its "
                         "vertices)")
    if d.faces is not None:
        if not finite.all():
            raise _fail(path, f"{int((~finite).sum())} mesh vertices have non-finite coordinates")
        V = d.points * scale
        if not as_cloud:
            return Mesh(V, d.faces, colors=colors, **kwargs)
        normals = d.normals
        if normals is None:
            m = Mesh(V, d.faces, remove_unreferenced=True)
            if m.n_vertices == d.n_points:
                normals = np.asarray(m.vertex_normals)
        return _make_cloud(V, normals, colors, np.arange(d.n_points), voxel, kwargs, d.n_points)
    pts, normals = d.points, d.normals
    rows = np.arange(d.n_points)
    if not finite.all():
        n_bad = int((~finite).sum())
        bad = np.flatnonzero(~finite)
        warnings.warn(
            f"{path}: dropped {n_bad} of {finite.size} points with non-finite coordinates (file rows "
            f"{bad[:5].tolist()}{' ...' if n_bad > 5 else ''}); cloud.file_rows maps the kept points to file rows",
            HeatfieldsWarning,
            stacklevel=2,
        )
        pts = pts[finite]
        rows = rows[finite]
        normals = None if normals is None else normals[finite]
        colors = None if colors is None else colors[finite]
        if pts.shape[0] == 0:
            raise _fail(path, "every point has non-finite coordinates")
    if normals is not None and not np.all(np.isfinite(normals)):
        normals = None
    if normals is not None and np.any(np.linalg.norm(normals, axis=1) < 1e-12):
        normals = None  # zero normals mean "unknown" in many writers; estimate instead
    return _make_cloud(pts * scale if scale != 1.0 else pts, normals, colors, rows, voxel, kwargs, d.n_points)


def _make_cloud(pts, normals, colors, rows, voxel, kwargs, n_rows: int) -> PointCloud:
    """The PointCloud of the kept rows (after an optional voxel down-sampling), with its
    ``file_rows`` / ``kept_index`` map to the file."""
    if voxel is not None:
        vr = voxel_downsample(pts, voxel)
        pts = vr.points
        normals = None if normals is None else normals[vr.rows]  # the representative's normal
        colors = None if colors is None else colors[vr.rows]  # and colour (keeps target channels exact)
        rows = rows[vr.rows]
    cloud = PointCloud(pts, normals=normals, colors=colors, **kwargs)
    cloud.kept_index = np.asarray(rows)[cloud.kept_index]
    cloud.file_rows = cloud.kept_index
    cloud.file_n_rows = n_rows
    if voxel is not None:
        cloud.voxel_size = float(voxel)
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
    p = as_path(path)
    fmt = format_of(p, format)
    if fmt.write is None:
        raise FileFormatError(f"{p}: {fmt.name.upper()} files can be read but not written; save as .ply or .obj")
    d = _as_data(geom, write_normals)
    d.points = np.asarray(d.points, dtype=np.float64)
    options = {"binary": binary, "big_endian": big_endian, "dtype": dtype, "color_dtype": color_dtype}
    # None means "the format's default" (PLY float64, PCD float32)
    fmt.write(p, d, **{k: v for k, v in options.items() if k in fmt.write_options and v is not None})
    return p
