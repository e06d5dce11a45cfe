"""Procedural triangle meshes: icospheres and capsules."""

from __future__ import annotations

import numpy as np

from ..._validation import as_finite_array, check_int, check_positive
from ..mesh import Mesh

__all__ = ["icosphere", "capsule_mesh"]


def icosphere(radius: float = 1.0, subdivisions: int = 3, *, center=None) -> Mesh:
    """Triangle mesh of a sphere: an icosahedron subdivided ``subdivisions`` times (each
    triangle into four, new vertices projected to the sphere). ``10 * 4^s + 2`` vertices,
    outward winding."""
    R = check_positive(radius, "radius")
    s = check_int(subdivisions, "subdivisions", minimum=0, maximum=8)
    t = (1.0 + np.sqrt(5.0)) / 2.0
    V = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(s):
        e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        ue, inv = np.unique(e, axis=0, return_inverse=True)
        mid = V[ue[:, 0]] + V[ue[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = (inv.reshape(-1, 3) + V.shape[0]).astype(np.int64)  # midpoints of edges (01, 12, 20)
        V = np.vstack([V, mid])
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        m01, m12, m20 = m[:, 0], m[:, 1], m[:, 2]
        F = np.concatenate([np.stack([a, m01, m20], 1), np.stack([b, m12, m01], 1), np.stack([c, m20, m12], 1),
                            np.stack([m01, m12, m20], 1)])
    off = np.zeros(3) if center is None else as_finite_array(center, "center", shape=(3,))
    return Mesh(R * V + off, F, name="icosphere")


def capsule_mesh(radius: float = 0.02, length: float = 0.1, *, n_around: int = 32, n_cap: int = 8,
                 n_body: int | None = None, center=None) -> Mesh:
    """Triangle mesh of the capsule of :func:`capsule` (axis z, segment ``length`` [m]):
    ``n_around`` vertices per ring, ``n_cap`` rings per hemispherical cap (pole excluded),
    ``n_body`` intervals along the cylinder (default: about square cells)."""
    r = check_positive(radius, "radius")
    L = check_positive(length, "length")
    na = check_int(n_around, "n_around", minimum=3)
    nc = check_int(n_cap, "n_cap", minimum=1)
    nb = max(1, int(round(L / (2 * np.pi * r / na)))) if n_body is None else check_int(n_body, "n_body", minimum=1)
    rings = []  # (ring radius, z)
    for k in range(1, nc + 1):  # bottom cap, from near the pole to the equator
        th = k * (np.pi / 2) / nc
        rings.append((r * np.sin(th), -L / 2 - r * np.cos(th)))
    for k in range(1, nb):
        rings.append((r, -L / 2 + k * L / nb))
    for k in range(nc, 0, -1):  # top cap, equator to near the pole
        th = k * (np.pi / 2) / nc
        rings.append((r * np.sin(th), L / 2 + r * np.cos(th)))
    phi = 2 * np.pi * np.arange(na) / na
    rows = [np.array([[0.0, 0.0, -L / 2 - r]])]
    for rr, z in rings:
        rows.append(np.stack([rr * np.cos(phi), rr * np.sin(phi), np.full(na, z)], axis=1))
    rows.append(np.array([[0.0, 0.0, L / 2 + r]]))
    V = np.vstack(rows)
    nr = len(rings)
    top = V.shape[0] - 1
    j = np.arange(na)
    jn = (j + 1) % na
    faces = [np.stack([np.zeros(na, dtype=np.int64), 1 + jn, 1 + j], axis=1)]
    for i in range(nr - 1):
        a0, a1 = 1 + i * na, 1 + (i + 1) * na
        faces.append(np.stack([a0 + j, a0 + jn, a1 + jn], axis=1))
        faces.append(np.stack([a0 + j, a1 + jn, a1 + j], axis=1))
    last = 1 + (nr - 1) * na
    faces.append(np.stack([last + j, last + jn, np.full(na, top)], axis=1))
    F = np.vstack(faces).astype(np.int64)
    off = np.zeros(3) if center is None else as_finite_array(center, "center", shape=(3,))
    return Mesh(V + off, F, name="capsule")
