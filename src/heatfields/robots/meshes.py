"""Link meshes: loading (URDF ``<mesh>`` paths), bounding capsules and blue-noise agents on them.

- :func:`resolve_mesh_path` turns a URDF ``<mesh filename>`` into a file: ``package://PKG/rest``
  (a ROS package reference), ``file:///abs/path``, an absolute path, or a path relative to the
  URDF's folder;
- :func:`load_mesh` reads it with trimesh (``.obj``, ``.stl``, ``.ply``, ``.dae`` with its
  optional loader), applies the ``scale`` attribute and returns one triangle mesh;
- :func:`bounding_capsule` gives the capsule along the mesh's principal axis that contains every
  vertex with the smallest radius for that axis; the capsules are what the collision barriers
  of :mod:`heatfields.ergodic.arm_command` and the link weights (Eq. 3.9) use;
- :func:`mesh_poisson_disk_sample` draws virtual agents (Eq. 3.4) on the mesh surface: candidates
  area-uniform over the triangles (a triangle with probability proportional to its area, then a
  uniform point in it), thinned by sample elimination so that no two agents are closer than
  ``spacing`` and every candidate lies within ``spacing`` of an agent (a maximal blue-noise set).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._validation import as_rng, check_positive
from ..errors import FileFormatError, InputError
from ..geometry.primitives import Capsule
from .shapes import thin_to_spacing

__all__ = ["resolve_mesh_path", "load_mesh", "bounding_capsule", "mesh_capsules", "mesh_poisson_disk_sample", "area_uniform_points"]


def resolve_mesh_path(filename: str, urdf_dir, package_dirs=None) -> Path:
    """The file a URDF ``<mesh filename=...>`` refers to.

    ``package://PKG/rest`` is looked up, in order, as ``package_dirs[PKG]/rest``, then in the URDF's
    folder and its ancestors ``A`` as ``A/PKG/rest`` (a package folder beside or above the file,
    and the layout of files exported with ``package://`` prefixes stripped to the folder name)
    and as ``A/rest`` where ``A`` is named ``PKG`` (the URDF inside its own package).
    Relative paths are taken from ``urdf_dir``.

    Raises:
        FileFormatError: no candidate exists (the message lists the paths tried).
    """
    urdf_dir = Path(urdf_dir).resolve()
    tried: list[Path] = []
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, sub = rest.partition("/")
        if package_dirs and pkg in package_dirs:
            tried.append(Path(package_dirs[pkg]) / sub)
        for anc in (urdf_dir, *urdf_dir.parents):
            tried.append(anc / pkg / sub)
            if anc.name == pkg:
                tried.append(anc / sub)
    elif filename.startswith("file://"):
        tried.append(Path(filename[len("file://"):]))
    else:
        p = Path(filename)
        tried.append(p if p.is_absolute() else (urdf_dir / p).resolve())
    for p in tried:
        if p.is_file():
            return p
    hint = ""
    if filename.startswith("package://"):
        pkg = filename[len("package://"):].partition("/")[0]
        hint = f" (pass package_dirs={{{pkg!r}: FOLDER}})"
    raise FileFormatError(f"mesh {filename!r} not found; tried {[str(p) for p in tried[:6]]}{hint}")


def load_mesh(path, scale=None):
    """One ``trimesh.Trimesh`` from a mesh file, scaled by ``scale`` (a number or 3 factors).

    Vertices are merged (trimesh's processing) so that shared edges are shared; several objects in
    one file are concatenated.

    Raises:
        FileFormatError: unreadable file or no triangles.
    """
    import trimesh

    try:
        m = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise FileFormatError(f"could not read mesh {path}: {exc}") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise FileFormatError(f"mesh {path} has no triangles")
    if scale is not None:
        s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
        if not np.all(np.isfinite(s)) or np.any(s == 0):
            raise FileFormatError(f"mesh {path}: scale must be non-zero finite numbers, got {scale!r}")
        m.apply_transform(np.diag([*s, 1.0]))
    return m


def bounding_capsule(points, axes=None) -> Capsule:
    """A capsule that contains every point of ``points`` ``(N, 3)`` [m], the smallest in volume
    among capsules along candidate axes.

    For an axis ``e`` (through the centre of the points' bounding box across ``e``): radius ``r`` = the largest distance of a point
    from that line; the segment ``[t0, t1]`` (along ``e``) is the shortest with every point inside:
    a point at axial coordinate ``t`` and radial distance ``d <= r`` is inside iff
    ``t0 - sqrt(r^2 - d^2) <= t <= t1 + sqrt(r^2 - d^2)``, so ``t0 = min(t + s)``, ``t1 = max(t - s)``.
    If ``t0 > t1`` (a squat shape) the segment collapses to its midpoint and ``r`` grows to the
    farthest point from it (a bounding sphere). Candidate axes (default): the three principal
    axes of the points and the three coordinate axes.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 1 or not np.all(np.isfinite(P)):
        raise InputError(f"points must be (N, 3) finite, got shape {P.shape}")
    c = P.mean(0)
    X = P - c
    if axes is None:
        _, V = np.linalg.eigh(X.T @ X)
        axes = np.concatenate([V.T, np.eye(3)])
    best = None
    for e in np.asarray(axes, dtype=np.float64):
        e = e / np.linalg.norm(e)
        # the line through the centre of the points' bounding box across the axis (not the centroid,
        # which uneven sampling moves off a symmetric link's axis)
        u = np.cross(e, [1.0, 0.0, 0.0] if abs(e[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(e, u)
        a, b = X @ u, X @ w
        off = 0.5 * (a.min() + a.max()) * u + 0.5 * (b.min() + b.max()) * w
        Xe = X - off
        t = Xe @ e
        d2 = np.maximum(np.sum(Xe * Xe, axis=1) - t * t, 0.0)
        r = float(np.sqrt(d2.max()))
        s = np.sqrt(np.maximum(r * r - d2, 0.0))
        t0, t1 = float(np.min(t + s)), float(np.max(t - s))
        if t0 > t1:
            t0 = t1 = 0.5 * (t0 + t1)
            r = float(np.sqrt(np.max(np.sum((Xe - t0 * e) ** 2, axis=1))))
        vol = np.pi * r * r * (t1 - t0) + 4.0 / 3.0 * np.pi * r**3
        if best is None or vol < best[0]:
            best = (vol, c + off + t0 * e, c + off + t1 * e, r)
    assert best is not None
    # rounding: every point strictly inside, not on the boundary by luck
    return Capsule(best[1], best[2], best[3] * (1 + 1e-12) + 1e-15)


def mesh_capsules(mesh, max_capsules: int = 2, iters: int = 20) -> list[Capsule]:
    """One or two capsules whose union contains the whole surface of ``mesh`` [m].

    One: :func:`bounding_capsule` of the vertices. Two: the triangles are split into two
    clusters by their centroids (2-means, seeded at the extremes of the principal axis) and each
    cluster's vertices get a :func:`bounding_capsule`; a capsule is convex, so every triangle lies
    inside the capsule of its cluster. The fit with the smaller total capsule volume is returned
    (an L-shaped link gets two slim capsules instead of one fat one).
    """
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    one = [bounding_capsule(V)]
    if max_capsules < 2 or len(F) < 2:
        return one
    C = V[F].mean(1)
    X = C - C.mean(0)
    _, W = np.linalg.eigh(X.T @ X)
    t = X @ W[:, -1]
    centres = np.stack([C[np.argmin(t)], C[np.argmax(t)]])
    lab = np.zeros(len(C), dtype=np.int64)
    for _ in range(int(iters)):
        lab = np.argmin(((C[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        if lab.min() == lab.max():
            return one
        centres = np.stack([C[lab == k].mean(0) for k in (0, 1)])
    two = [bounding_capsule(V[np.unique(F[lab == k])]) for k in (0, 1)]
    return two if sum(c.volume for c in two) < one[0].volume else one


def area_uniform_points(vertices, faces, n: int, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniform by area on a triangle mesh, and the index of the triangle of each.

    A triangle with probability ``A_k / sum A``, then ``p = (1 - sqrt(u)) a + sqrt(u)(1 - v) b + sqrt(u) v c``
    with ``u, v ~ U(0, 1)``, which is uniform on the triangle.
    """
    rng = as_rng(rng)
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if not area.sum() > 0:
        raise InputError("the mesh has zero area")
    k = rng.choice(len(F), size=int(n), p=area / area.sum())
    su = np.sqrt(rng.random(int(n)))[:, None]
    v = rng.random(int(n))[:, None]
    return (1 - su) * a[k] + su * (1 - v) * b[k] + su * v * c[k], k


def mesh_poisson_disk_sample(mesh, spacing: float, rng=None, oversample: int = 30,
                             max_candidates: int = 400_000) -> np.ndarray:
    """Agents on a triangle mesh, pairwise at least ``spacing`` [m] apart (Euclidean), area-uniform.

    ``oversample`` area-uniform candidates per ``spacing^2`` of surface (at most ``max_candidates``)
    are visited in random order; a candidate is kept unless a kept agent lies within ``spacing``.
    Every candidate is therefore within ``spacing`` of an agent, and the agents' density follows
    the area (blue noise: about ``2 / (sqrt(3) spacing^2)`` agents per m^2 at the densest packing, in
    practice about 0.7 of it).

    Args:
        mesh: a ``trimesh.Trimesh`` (or any object with ``vertices`` ``(V, 3)`` and ``faces`` ``(F, 3)``).

    Returns:
        ``(P, 3)`` points on the mesh [m].
    """
    rng = as_rng(rng)
    spacing = check_positive(spacing, "spacing")
    V, F = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())
    n = int(min(max(oversample * area / spacing**2, 8), max_candidates))
    P, _ = area_uniform_points(V, F, n, rng)  # already in random order
    return thin_to_spacing(P, spacing)
