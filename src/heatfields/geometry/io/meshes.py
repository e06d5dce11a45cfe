"""Mesh formats read through ``trimesh``: STL (ascii and binary), OFF and GLB (binary glTF).

STL stores every triangle with its own three corners; coincident corners are merged
(``trimesh``'s exact vertex merge) so the mesh is connected. OFF keeps the file's vertex
order. A GLB scene is flattened into one mesh (its node transforms applied).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._common import GeometryData, _check_faces, _fail, _read_bytes

__all__ = ["read_stl", "read_off", "read_glb"]


def _read_trimesh(path: Path, file_type: str, merge: bool) -> GeometryData:
    _read_bytes(path)  # existence / readability errors
    import trimesh

    try:
        m = trimesh.load(str(path), file_type=file_type, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise _fail(path, f"malformed {file_type.upper()} file ({type(exc).__name__}: {exc})") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.vertices) == 0:
        raise _fail(path, f"the {file_type.upper()} file holds no triangle mesh")
    if merge:
        m.merge_vertices(merge_tex=True, merge_norm=True)
    V = np.array(m.vertices, dtype=np.float64)
    F = np.array(m.faces, dtype=np.int64).reshape(-1, 3)
    _check_faces(F, V.shape[0], path)
    colors = None
    visual = getattr(m, "visual", None)
    vc = getattr(visual, "vertex_colors", None) if getattr(visual, "kind", None) == "vertex" else None
    if vc is not None and len(vc) == V.shape[0]:
        colors = np.asarray(vc)[:, :3].astype(np.uint8)
    return GeometryData(V, None, colors, F if F.shape[0] else None, {}, file_type, str(path))


def read_stl(path: Path) -> GeometryData:
    """Triangles of an ascii or binary STL file, coincident corners merged."""
    return _read_trimesh(path, "stl", merge=True)


def read_off(path: Path) -> GeometryData:
    """Vertices and faces (polygons triangulated by trimesh) of an OFF file."""
    return _read_trimesh(path, "off", merge=False)


def read_glb(path: Path) -> GeometryData:
    """All meshes of a binary glTF (GLB) file, flattened into one."""
    return _read_trimesh(path, "glb", merge=False)
