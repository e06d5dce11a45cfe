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
    """Vertices and faces (polygons triangulated by trimesh) of an OFF file.

    The header's vertex and face counts are checked against the data lines first (trimesh
    reads as many as the header says and ignores the rest), so a count that disagrees with
    the file is a :class:`~heatfields.errors.FileFormatError` naming both."""
    _check_off_counts(path, _read_bytes(path))
    return _read_trimesh(path, "off", merge=False)


def _check_off_counts(path: Path, raw: bytes) -> None:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise _fail(path, "OFF file is not text (binary OFF is not supported)") from None
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines:
        raise _fail(path, "empty OFF file")
    head = lines[0].split()
    if not head[0].upper().endswith("OFF"):
        raise _fail(path, f"not an OFF file (first line {lines[0][:40]!r}, expected 'OFF')")
    rest = lines[1:]
    counts = head[1:]
    if len(counts) < 2:
        if not rest:
            raise _fail(path, "OFF header has no vertex / face counts")
        counts, rest = rest[0].split(), rest[1:]
    try:
        nv, nf = int(counts[0]), int(counts[1])
    except (ValueError, IndexError):
        raise _fail(path, f"malformed OFF counts line {' '.join(counts)!r} (expected 'n_vertices n_faces n_edges')") from None
    if nv < 0 or nf < 0:
        raise _fail(path, f"negative OFF counts ({nv} vertices, {nf} faces)")
    # vertex lines hold 3 (or more: colours) numbers; face lines start with their corner count
    n_vert = 0
    for ln in rest:
        tok = ln.split()
        if not _is_face_line(tok) or (n_vert < nv and len(tok) != int(tok[0]) + 1):
            n_vert += 1
        else:
            break
    n_face = len(rest) - n_vert
    if n_vert != nv or n_face != nf:
        raise _fail(path, f"the OFF header says {nv} vertices and {nf} faces but the file holds {n_vert} vertex "
                    f"lines and {n_face} face lines; fix the counts line (truncated file, or a wrong count)")


def _is_face_line(tok: list[str]) -> bool:
    """An OFF face line: an integer corner count n >= 3, then at least n integer indices."""
    try:
        n = int(tok[0])
        return n >= 3 and len(tok) >= n + 1 and all(t.lstrip("-").isdigit() for t in tok[1 : n + 1])
    except ValueError:
        return False


def read_glb(path: Path) -> GeometryData:
    """All meshes of a binary glTF (GLB) file, flattened into one."""
    return _read_trimesh(path, "glb", merge=False)
