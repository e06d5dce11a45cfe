"""Near-uniform sampling of parametric patches: area-density Fibonacci lattices, farthest-point sampling,
surfaces of revolution and canal surfaces (see :mod:`heatfields.geometry.shapes`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..._numba import HAVE_NUMBA, njit
from ..._validation import as_points, as_rng, check_int
from ...errors import GeometryError

__all__ = ["farthest_point_sampling"]


_OVERSAMPLE = 4
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0  # 1 / phi


@dataclass(frozen=True)
class _Patch:
    """A parametric surface patch ``X(u, v)`` on ``[0, 1]^2``: ``fn(u, v) -> (points, normals)``."""

    fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    grid: int = 129


def _patch_density(patch: _Patch) -> tuple[np.ndarray, float]:
    """Cell areas ``(G, G)`` of the patch on a regular (u, v) grid (quad split in two triangles)."""
    G = patch.grid
    t = np.linspace(0.0, 1.0, G + 1)
    U, Vv = np.meshgrid(t, t, indexing="ij")
    P, _ = patch.fn(U.ravel(), Vv.ravel())
    P = P.reshape(G + 1, G + 1, 3)
    p00, p10, p01, p11 = P[:-1, :-1], P[1:, :-1], P[:-1, 1:], P[1:, 1:]
    a1 = 0.5 * np.linalg.norm(np.cross(p10 - p00, p11 - p00), axis=2)
    a2 = 0.5 * np.linalg.norm(np.cross(p11 - p00, p01 - p00), axis=2)
    cells = a1 + a2
    return cells, float(cells.sum())


def _lattice(m: int, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """``m`` points of the Fibonacci lattice on the unit square (optionally shifted + jittered)."""
    i = np.arange(m, dtype=np.float64)
    a = (i + 0.5) / m
    b = np.mod(i * _GOLDEN, 1.0)
    if rng is not None:
        a = np.mod(a + rng.random() + (rng.random(m) - 0.5) / m, 1.0)
        b = np.mod(b + rng.random() + (rng.random(m) - 0.5) / np.sqrt(m), 1.0)
    return a, b


def _sample_patch(patch: _Patch, cells: np.ndarray, m: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """``m`` area-distributed samples of one patch (inverse Rosenblatt transform of the
    piecewise-constant tabulated density, uniform inside each cell)."""
    G = cells.shape[0]
    a, b = _lattice(m, rng)
    row = cells.sum(axis=1)
    Fu = np.r_[0.0, np.cumsum(row)] / row.sum()
    i = np.clip(np.searchsorted(Fu, a, side="right") - 1, 0, G - 1)
    fu = np.clip((a - Fu[i]) / np.maximum(Fu[i + 1] - Fu[i], 1e-300), 0.0, 1.0)
    u = (i + fu) / G
    Fv = np.concatenate([np.zeros((G, 1)), np.cumsum(cells, axis=1)], axis=1)
    Fv = Fv / np.maximum(Fv[:, -1:], 1e-300)
    Fi = Fv[i]  # (m, G+1)
    j = np.clip(np.sum(Fi[:, 1:] <= b[:, None], axis=1), 0, G - 1)
    lo = Fi[np.arange(m), j]
    hi = Fi[np.arange(m), j + 1]
    fv = np.clip((b - lo) / np.maximum(hi - lo, 1e-300), 0.0, 1.0)
    v = (j + fv) / G
    return patch.fn(u, v)


def _fps_numpy(P: np.ndarray, n: int, start: int) -> np.ndarray:
    m = P.shape[0]
    d = np.full(m, np.inf)
    out = np.empty(n, dtype=np.int64)
    cur = start
    for k in range(n):
        out[k] = cur
        d = np.minimum(d, np.sum((P - P[cur]) ** 2, axis=1))
        cur = int(np.argmax(d))
    return out


@njit
def _fps_kernel(P, n, start):  # pragma: no cover - compiled
    """Farthest-point sampling, same result as :func:`_fps_numpy`, in ~O(m log m).

    After choosing ``c`` only candidates closer to ``c`` than ``sqrt(max_i d_i)`` can have
    their distance ``d_i`` to the chosen set reduced; they are found through a uniform grid,
    and the argmax of ``d`` is kept in a segment tree (ties to the lowest index, as np.argmax)."""
    m = P.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = P[0, k]
        hi[k] = P[0, k]
    for i in range(m):
        for k in range(3):
            lo[k] = min(lo[k], P[i, k])
            hi[k] = max(hi[k], P[i, k])
    diag = np.sqrt((hi[0] - lo[0]) ** 2 + (hi[1] - lo[1]) ** 2 + (hi[2] - lo[2]) ** 2)
    cell = max(diag / max(np.cbrt(m), 1.0), 1e-300)
    G = np.empty(3, dtype=np.int64)
    for k in range(3):
        G[k] = int((hi[k] - lo[k]) / cell) + 1
    cid = np.empty(m, dtype=np.int64)
    for i in range(m):
        ix = min(int((P[i, 0] - lo[0]) / cell), G[0] - 1)
        iy = min(int((P[i, 1] - lo[1]) / cell), G[1] - 1)
        iz = min(int((P[i, 2] - lo[2]) / cell), G[2] - 1)
        cid[i] = (ix * G[1] + iy) * G[2] + iz
    order = np.argsort(cid)
    ncell = G[0] * G[1] * G[2]
    cstart = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(m):
        cstart[cid[i] + 1] += 1
    for c in range(ncell):
        cstart[c + 1] += cstart[c]
    # segment tree over d (max value, lowest index on ties)
    M = 1
    while M < m:
        M *= 2
    tv = np.full(2 * M, -1.0)
    ti = np.full(2 * M, -1, dtype=np.int64)
    d = np.full(m, np.inf)
    for i in range(m):
        tv[M + i] = np.inf
        ti[M + i] = i
    for node in range(M - 1, 0, -1):
        l, r = 2 * node, 2 * node + 1
        if tv[l] >= tv[r]:
            tv[node], ti[node] = tv[l], ti[l]
        else:
            tv[node], ti[node] = tv[r], ti[r]
    out = np.empty(n, dtype=np.int64)
    cur = start
    for k in range(n):
        out[k] = cur
        R2 = tv[1]
        px, py, pz = P[cur, 0], P[cur, 1], P[cur, 2]
        if R2 == np.inf:
            c0 = np.zeros(3, dtype=np.int64)
            c1 = G - 1
        else:
            R = np.sqrt(R2)
            c0 = np.empty(3, dtype=np.int64)
            c1 = np.empty(3, dtype=np.int64)
            pc = (px, py, pz)
            for a in range(3):
                c0[a] = max(int(np.floor((pc[a] - R - lo[a]) / cell)), 0)
                c1[a] = min(int(np.floor((pc[a] + R - lo[a]) / cell)), G[a] - 1)
        for ix in range(c0[0], c1[0] + 1):
            for iy in range(c0[1], c1[1] + 1):
                for iz in range(c0[2], c1[2] + 1):
                    c = (ix * G[1] + iy) * G[2] + iz
                    for j in range(cstart[c], cstart[c + 1]):
                        i = order[j]
                        dx = P[i, 0] - px
                        dy = P[i, 1] - py
                        dz = P[i, 2] - pz
                        dd = dx * dx + dy * dy + dz * dz
                        if dd < d[i]:
                            d[i] = dd
                            node = M + i
                            tv[node] = dd
                            node //= 2
                            while node >= 1:
                                l, r = 2 * node, 2 * node + 1
                                if tv[l] >= tv[r]:
                                    tv[node], ti[node] = tv[l], ti[l]
                                else:
                                    tv[node], ti[node] = tv[r], ti[r]
                                node //= 2
        cur = ti[1]
    return out


def farthest_point_sampling(points, n: int, *, start: int = 0) -> np.ndarray:
    """Indices of ``n`` points chosen greedily, each the farthest (Euclidean) from those chosen.

    Args:
        points: ``(M, 3)`` candidates [m].
        n: how many to keep (``1 <= n <= M``).
        start: index of the first point.

    Returns ``(n,)`` int64 indices, in selection order. Compiled with numba when available
    (same result as the pure-numpy path, found through a grid and a segment tree in about
    ``O(M log M)`` instead of ``O(n M)``).
    """
    P = as_points(points, "points")
    n = check_int(n, "n", minimum=1, maximum=P.shape[0])
    start = check_int(start, "start", minimum=0, maximum=P.shape[0] - 1)
    if HAVE_NUMBA:
        return _fps_kernel(np.ascontiguousarray(P), n, start)
    return _fps_numpy(P, n, start)


def _largest_remainder(weights: np.ndarray, total: int) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    q = w / w.sum() * total
    base = np.floor(q).astype(np.int64)
    rem = total - int(base.sum())
    if rem > 0:
        base[np.argsort(-(q - base))[:rem]] += 1
    return base


def _sample_shape(
    patches: list[_Patch],
    n: int,
    rng,
    *,
    reject: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` near-uniform points + exact normals on a union of patches (see module docstring)."""
    n = check_int(n, "n", minimum=1)
    g = None if rng is None else as_rng(rng)
    dens = [_patch_density(p) for p in patches]
    areas = np.array([a for _, a in dens])
    want = _OVERSAMPLE * n
    m = want
    for _ in range(4):
        counts = _largest_remainder(areas, m)
        Ps, Ns = [], []
        for patch, (cells, _), c in zip(patches, dens, counts):
            if c > 0:
                P, N = _sample_patch(patch, cells, int(c), g)
                Ps.append(P)
                Ns.append(N)
        P = np.concatenate(Ps)
        N = np.concatenate(Ns)
        if reject is not None:
            keep = ~reject(P)
            P, N = P[keep], N[keep]
        if P.shape[0] >= min(want, 2 * n) or reject is None:
            break
        m = int(np.ceil(m * want / max(P.shape[0], 1) * 1.1))
    if P.shape[0] < n:  # pragma: no cover - only with extreme rejection
        raise GeometryError(f"could not draw {n} candidate points on this shape (got {P.shape[0]})")
    start = 0 if g is None else int(g.integers(P.shape[0]))
    idx = farthest_point_sampling(P, n, start=start)
    idx = np.sort(idx)
    N = N[idx]
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    return P[idx], N


# ---------------------------------------------------------------------- parametric helpers
def _revolution(t0: float, t1: float, prof: Callable) -> _Patch:
    """Surface of revolution about +z of the profile ``prof(t) -> (r, z, dr/dt, dz/dt)``,
    ``t in [t0, t1]`` traversed so that the outside lies to the right (going "up" the outer
    side); outward normal ``(z' cos phi, z' sin phi, -r') / |.|``."""

    def fn(u, v):
        t = t0 + (t1 - t0) * u
        phi = 2.0 * np.pi * v
        r, z, dr, dz = prof(t)
        c, s = np.cos(phi), np.sin(phi)
        P = np.stack([r * c, r * s, z], axis=1)
        N = np.stack([dz * c, dz * s, -dr], axis=1)
        ln = np.linalg.norm(N, axis=1, keepdims=True)
        return P, N / np.where(ln > 0, ln, 1.0)

    return _Patch(fn)


class _Arc:
    """Planar centreline in the x-z plane, arclength ``s in [-L/2, L/2]``, curvature ``kappa``
    (bending toward +x; ``kappa = 0`` is the z axis). Frame: tangent T, normal N (toward the
    centre of curvature), binormal B = +y."""

    def __init__(self, length: float, kappa: float):
        self.L = length
        self.k = kappa

    def __call__(self, s):
        s = np.asarray(s, dtype=np.float64)
        th = self.k * s
        if self.k == 0.0:
            c = np.stack([np.zeros_like(s), np.zeros_like(s), s], axis=-1)
        else:
            c = np.stack([(1.0 - np.cos(th)) / self.k, np.zeros_like(s), np.sin(th) / self.k], axis=-1)
        T = np.stack([np.sin(th), np.zeros_like(s), np.cos(th)], axis=-1)
        N = np.stack([np.cos(th), np.zeros_like(s), -np.sin(th)], axis=-1)
        B = np.broadcast_to(np.array([0.0, 1.0, 0.0]), T.shape)
        return c, T, N, B


def _canal_patches(arc: _Arc, radius: Callable, dradius: Callable) -> list[_Patch]:
    """Closed canal surface: envelope of spheres of radius ``r(s)`` centred on ``arc`` plus
    spherical end caps. Normal ``n = -r' T + sqrt(1 - r'^2)(cos v N + sin v B)``, point
    ``c + r n`` (exact for the envelope); caps are the parts of the end spheres beyond the
    characteristic circles, so the surface is closed and C^1."""
    L = arc.L
    s0, s1 = -L / 2, L / 2

    def body(u, v):
        s = s0 + (s1 - s0) * u
        ang = 2.0 * np.pi * v
        c, T, N, B = arc(s)
        r, dr = radius(s), dradius(s)
        sq = np.sqrt(np.clip(1.0 - dr * dr, 0.0, None))
        n = -dr[:, None] * T + sq[:, None] * (np.cos(ang)[:, None] * N + np.sin(ang)[:, None] * B)
        return c + r[:, None] * n, n

    def cap(end: float, sign: float):
        # sign=+1: top end, axis +T, d.T >= -r'(end); sign=-1: bottom, axis -T, d.(-T) >= r'(end)
        dr_end = float(dradius(np.array([end]))[0])
        cos_max = -dr_end if sign > 0 else dr_end
        psi_max = float(np.arccos(np.clip(cos_max, -1.0, 1.0)))
        r_end = float(radius(np.array([end]))[0])

        def fn(u, v):
            psi = psi_max * u
            ang = 2.0 * np.pi * v
            c, T, N, B = arc(np.full(u.shape, end))
            ax = sign * T
            # (N, B) basis turned so that the cap's azimuth matches the body's v at the seam
            d = np.cos(psi)[:, None] * ax + np.sin(psi)[:, None] * (np.cos(ang)[:, None] * N + np.sin(ang)[:, None] * B)
            return c + r_end * d, d

        return _Patch(fn)

    return [_Patch(body), cap(s0, -1.0), cap(s1, +1.0)]


def _canal_ends(arc: _Arc, radius: Callable) -> np.ndarray:
    s = np.array([-arc.L / 2, arc.L / 2])
    c, T, _, _ = arc(s)
    r = radius(s)
    return np.stack([c[0] - r[0] * T[0], c[1] + r[1] * T[1]])
