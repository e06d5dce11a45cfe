"""Reading and writing point clouds and meshes: PLY, OBJ, PCD, XYZ, NPY / NPZ; reading STL, OFF, GLB.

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
``.stl``  read only (through trimesh), ascii or binary; coincident corners merged.
``.off``  read only (through trimesh).
``.glb``  read only (through trimesh): every mesh of the scene, flattened into one.
========  ==============================================================================

One module per format (:mod:`~heatfields.geometry.io.ply`, ``obj``, ``pcd``, ``xyz``, ``npy``,
``meshes``); :mod:`~heatfields.geometry.io.registry` maps suffixes to readers and writers
(:func:`~heatfields.geometry.io.registry.register_format` adds one).

A loaded :class:`~heatfields.PointCloud` carries the file's sensor position as ``viewpoint``
(``viewpoint_source = "file"``), so its normals face the camera; ``save`` writes a cloud's
viewpoint back (PLY ``camera`` element, PCD ``VIEWPOINT``).

Every failure to read (missing, unreadable, not a regular file, unknown extension, truncated,
malformed, header counts that disagree with the data) raises
:class:`~heatfields.errors.FileFormatError` naming the file and what is wrong; folders, FIFOs
and devices are refused by their type (``stat``, never opened). A path must be a file name
(``str`` or ``pathlib.Path``): ``None``, numbers, ``bytes`` and open file objects raise
:class:`~heatfields.errors.InputError` (pass the file's name). Rows whose coordinates are not
finite (PCD "organised" clouds mark missing depth with NaN) are dropped from point clouds with a
:class:`~heatfields.errors.HeatfieldsWarning`; ``cloud.file_rows`` maps every point to its file
row (through dropped rows, merged duplicates and ``voxel=`` cells), and integer keypoints of an
orientation field on a loaded cloud are file rows. ``load(units="mm")`` scales millimetres to
metres; the default ``"auto"`` warns (:class:`~heatfields.errors.UnitsWarning`) when an object
is over 20 m across.
"""

from ._common import GeometryData, as_path, check_regular_file
from .api import from_data, load, load_data, save
from .meshes import read_glb, read_off, read_stl
from .npy import read_npy, read_npz, write_npy, write_npz
from .obj import read_obj, write_obj
from .pcd import read_pcd, write_pcd
from .ply import read_ply, write_ply
from .registry import FORMATS, SUPPORTED_FORMATS, FileFormat, format_of, get_format, register_format
from .targets import target_mask, target_weights
from .xyz import read_xyz, write_xyz

__all__ = [
    "GeometryData",
    "as_path",
    "check_regular_file",
    "from_data",
    "load",
    "load_data",
    "save",
    "target_weights",
    "target_mask",
    "SUPPORTED_FORMATS",
    "FORMATS",
    "FileFormat",
    "register_format",
    "get_format",
    "format_of",
]

for _f in (
    FileFormat("ply", (".ply",), read_ply, write_ply, (), ("binary", "big_endian", "dtype", "color_dtype"),
               "Stanford PLY, ascii / binary"),
    FileFormat("obj", (".obj",), read_obj, write_obj, (), (), "Wavefront OBJ"),
    FileFormat("pcd", (".pcd",), read_pcd, write_pcd, (), ("binary", "dtype"), "PCL point cloud data"),
    FileFormat("xyz", (".xyz", ".txt"), read_xyz, write_xyz, ("columns",), (), "text columns"),
    FileFormat("npy", (".npy",), read_npy, write_npy, ("columns",), (), "NumPy array"),
    FileFormat("npz", (".npz",), read_npz, write_npz, (), (), "NumPy named arrays"),
    FileFormat("stl", (".stl",), read_stl, None, (), (), "STL triangles (read through trimesh)"),
    FileFormat("off", (".off",), read_off, None, (), (), "Object File Format (read through trimesh)"),
    FileFormat("glb", (".glb",), read_glb, None, (), (), "binary glTF (read through trimesh)"),
):
    register_format(_f)
del _f
