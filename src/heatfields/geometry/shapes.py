"""Procedural shapes with exact normals, coverage targets and phantom stiffness maps.

Every shape function returns a :class:`ShapeCloud` (a :class:`~heatfields.PointCloud` that
also carries a per-point ``target`` weight, named ``landmarks`` such as the two ``"ends"`` of
elongated shapes, and the generating ``params``) with exactly ``n`` points whose normals are
the analytic surface normals, pointing outward: away from the enclosed volume for closed
shapes; for open shells to the side that satisfies heatfields' orientation rule
``sum_i n_i . (p_i - centroid) > 0`` (:func:`~heatfields.geometry.pointcloud.orient_normals`),
so exact and estimated normals agree in sign. Each open shape says which side that is (the
convex underside of a bowl or plate, the outside of a cup, the top of the hemisphere dome,
the underside of the dimple plate); ``flip_normals=True`` gives the other side.

Sampling (near-uniform by area): each shape is a union of parametric patches ``X(u, v)``;
``oversample * n`` candidates are drawn area-uniformly (a Fibonacci lattice on the unit square
pushed through the tabulated area density ``|X_u x X_v|``, Cranley-Patterson shifted and
jittered when an ``rng`` is given) and then ``n`` of them are kept by farthest-point sampling,
which spaces them evenly (nearest-neighbour distances vary by ~10 %, against ~50 % for i.i.d.
uniform samples). Points lie exactly on the analytic surface. The sphere uses the spherical
Fibonacci lattice directly. With ``rng=None`` the result is deterministic.

Default sizes are those of the real objects [m]: a YCB-like pear and banana, kitchen plate,
bowl and cup, and the two silicone phantoms of Sec. 4.4.2.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._numba import HAVE_NUMBA, njit
from .._validation import as_finite_array, as_points, as_rng, check_int, check_nonnegative, check_positive
from ..errors import GeometryError, InputError
from .mesh import Mesh
from .pointcloud import PointCloud

__all__ = [
    "ShapeCloud",
    "sphere",
    "torus",
    "capsule",
    "bent_capsule",
    "banana",
    "pear",
    "bowl",
    "plate",
    "cup",
    "hemisphere",
    "gaussian_dimple",
    "t_shape",
    "x_target",
    "blob_target",
    "phantom_stiffness",
    "phantom_inclusions",
    "Inclusion",
    "icosphere",
    "capsule_mesh",
    "farthest_point_sampling",
]

_OVERSAMPLE = 4
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0  # 1 / phi


# ====================================================================== ShapeCloud
class ShapeCloud(PointCloud):
    """A :class:`~heatfields.PointCloud` produced by a shape generator, with extra data.

    Args:
        points, normals, colors: as for ``PointCloud``.
        target: optional ``(N,)`` weights in [0, 1] (the coverage target q); when no
            ``colors`` are given they are stored as colours ``(w, 0, 0)`` (red channel =
            target, as in the real scans in ``shared/data``).
        landmarks: dict name -> ``(k, 3)`` positions [m] (e.g. ``"ends"``: the two ends of an
            elongated shape, ``"center"``). Deformations move them with the points.
        params: dict describing how the shape was made (``params["shape"]`` is its name).
        **kwargs: forwarded to ``PointCloud`` (``k``, ``viewpoint``, ``on_duplicates``, ``name``).
    """

    def __init__(self, points, normals=None, colors=None, *, target=None, landmarks=None, params=None, **kwargs):
        pts = as_points(points, "points")
        tgt = None
        if target is not None:
            tgt = as_finite_array(target, "target", shape=(pts.shape[0],))
            if tgt.min(initial=0) < 0 or tgt.max(initial=0) > 1:
                raise InputError(f"target weights must lie in [0, 1], got range [{tgt.min():.3g}, {tgt.max():.3g}]")
            if colors is None:
                colors = np.stack([tgt, np.zeros_like(tgt), np.zeros_like(tgt)], axis=1)
        super().__init__(pts, normals=normals, colors=colors, **kwargs)
        if tgt is not None:
            tgt = np.ascontiguousarray(tgt[self.kept_index])
            tgt.setflags(write=False)
        self.target = tgt
        lm = {}
        for key, val in (landmarks or {}).items():
            arr = np.atleast_2d(as_finite_array(val, f"landmark {key!r}"))
            if arr.ndim != 2 or arr.shape[1] != 3:
                raise InputError(f"landmark {key!r} must be (k, 3) positions, got shape {np.shape(val)}")
            arr = np.array(arr)
            arr.setflags(write=False)
            lm[str(key)] = arr
        self.landmarks = lm
        self.params = dict(params or {})

    @property
    def ends(self) -> np.ndarray | None:
        """``(2, 3)`` the two ends of an elongated shape (``landmarks["ends"]``), else None."""
        return self.landmarks.get("ends")

    @property
    def target_mask(self) -> np.ndarray | None:
        """``(N,)`` bool, ``target > 0.5`` (None without a target)."""
        return None if self.target is None else self.target > 0.5

    def __repr__(self) -> str:
        shape = self.params.get("shape", "shape")
        return f"ShapeCloud {shape!r}(n_points={self.n_points}, h={self.h:.4g} m)"


def _known_normals(cloud: PointCloud) -> np.ndarray | None:
    """The cloud's normals if they were given or already computed (never triggers estimation)."""
    if cloud.has_normals:
        return np.asarray(cloud.normals)
    return None


def _rebuild_like(
    cloud,
    points: np.ndarray,
    *,
    normals=None,
    colors=None,
    index: np.ndarray | None = None,
    target=None,
    landmarks=None,
    name: str | None = None,
):
    """A new cloud of the same kind as ``cloud`` (PointCloud or ShapeCloud) with new data;
    ``index`` selects the rows of per-point extras (target) carried over, ``landmarks``
    replaces them (default: unchanged)."""
    kw = dict(k=cloud.k, viewpoint=cloud.viewpoint, name=name if name is not None else cloud.name)
    if isinstance(cloud, ShapeCloud):
        if target is None and cloud.target is not None:
            target = cloud.target if index is None else cloud.target[index]
        return ShapeCloud(
            points,
            normals=normals,
            colors=colors,
            target=target,
            landmarks=cloud.landmarks if landmarks is None else landmarks,
            params=cloud.params,
            **kw,
        )
    return PointCloud(points, normals=normals, colors=colors, **kw)


# ====================================================================== sampling machinery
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


def _finish(
    P,
    N,
    *,
    shape: str,
    params: dict,
    landmarks: dict,
    target,
    rng,
    closed: bool,
    flip_normals: bool = False,
    view=(0.0, 0.0, 1.0),
    center=None,
    **kwargs,
) -> ShapeCloud:
    if flip_normals:
        N = -N
    if center is not None:
        c = as_finite_array(center, "center", shape=(3,))
        P = P + c
        landmarks = {k: np.asarray(v, dtype=np.float64) + c for k, v in landmarks.items()}
    w = _make_target(target, P, N, rng, closed=closed, view=view)
    params = dict(params, shape=shape, closed=closed, flip_normals=bool(flip_normals))
    kwargs.setdefault("name", shape)
    return ShapeCloud(P, normals=N, target=w, landmarks=landmarks, params=params, **kwargs)


# ====================================================================== targets
def x_target(points, *, view=(0.0, 0.0, 1.0), center=None, half_size=None, width=None, front_only: bool = False) -> np.ndarray:
    """Binary "X" target ``(N,)`` (1 on two diagonal bands, 0 elsewhere) as seen along ``view``.

    Points are projected on the plane orthogonal to ``view`` (unit vector), with in-plane axes
    ``(e1, e2)``; a point is in the X when ``|a| <= half_size``, ``|b| <= half_size`` and
    ``min(|a - b|, |a + b|) / sqrt(2) <= width / 2`` with ``(a, b)`` its in-plane coordinates
    relative to ``center``.

    Args:
        points: ``(N, 3)`` [m].
        view: viewing direction ``(3,)`` (from the surface toward the viewer).
        center: ``(3,)`` [m]; default the centroid.
        half_size: half the side of the X [m]; default 0.6 x the half extent of the projection.
        width: band width [m]; default ``0.25 * half_size``.
        front_only: keep only points on the viewer's side, ``(p - center) . view >= 0`` (for
            closed shapes, so the X is drawn on one side only).
    """
    P = as_points(points, "points")
    z = as_finite_array(view, "view", shape=(3,))
    z = z / np.linalg.norm(z)
    e1 = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(z, e1)
    c = P.mean(axis=0) if center is None else as_finite_array(center, "center", shape=(3,))
    d = P - c
    a, b = d @ e1, d @ e2
    if half_size is None:
        half_size = 0.6 * 0.5 * min(np.ptp(a), np.ptp(b))
    half_size = check_positive(half_size, "half_size")
    width = 0.25 * half_size if width is None else check_positive(width, "width")
    inside = (np.abs(a) <= half_size) & (np.abs(b) <= half_size)
    band = np.minimum(np.abs(a - b), np.abs(a + b)) / np.sqrt(2.0) <= width / 2
    m = inside & band
    if front_only:
        m &= d @ z >= 0
    return m.astype(np.float64)


def blob_target(points, centers, sigma: float) -> np.ndarray:
    """Smooth multimodal target ``(N,)``: ``max_k exp(-|p - c_k|^2 / (2 sigma^2))`` in [0, 1].

    Args:
        points: ``(N, 3)`` [m]; centers: ``(K, 3)`` blob centres [m]; sigma: blob width [m].
    """
    P = as_points(points, "points")
    C = as_points(centers, "centers")
    sigma = check_positive(sigma, "sigma")
    d2 = np.sum((P[:, None, :] - C[None, :, :]) ** 2, axis=2)
    return np.exp(-d2.min(axis=1) / (2.0 * sigma * sigma))


def _make_target(spec, P, N, rng, *, closed, view):
    if spec is None:
        return None
    if isinstance(spec, str):
        if spec == "x":
            return x_target(P, view=view, center=None, front_only=closed)
        if spec == "blobs":
            g = as_rng(0 if rng is None else rng)
            idx = farthest_point_sampling(P, 3, start=int(g.integers(P.shape[0])))
            diag = float(np.linalg.norm(np.ptp(P, axis=0)))
            return blob_target(P, P[idx], 0.08 * diag)
        raise InputError(f"target must be None, 'x', 'blobs', a callable or an (N,) array, got {spec!r}")
    if callable(spec):
        w = np.asarray(spec(P, N), dtype=np.float64)
    else:
        w = np.asarray(spec, dtype=np.float64)
    if w.shape != (P.shape[0],):
        raise InputError(f"target weights must have shape ({P.shape[0]},), got {w.shape}")
    return np.clip(w, 0.0, 1.0)


# ====================================================================== shapes
_TARGET_DOC = """target: None, "x" (binary X band seen from +z, one side only on closed shapes), "blobs"
            (three Gaussian blobs at far-apart points), a callable ``f(points, normals) -> (N,)``
            or an ``(N,)`` array; weights in [0, 1], stored in ``.target`` and the red channel."""


def sphere(n: int = 2000, radius: float = 0.05, *, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Sphere of ``radius`` [m] sampled by the spherical Fibonacci lattice
    (``z_i = 1 - (2i + 1)/n``, azimuth ``i * 2 pi / phi^2``), which is area-uniform and evenly
    spaced; with ``rng`` the lattice is randomly rotated and jittered within its strata.

    Landmarks: ``center``, ``ends`` (the poles along z). Normals ``(p - c) / radius``.
    """
    n = check_int(n, "n", minimum=2)
    R = check_positive(radius, "radius")
    i = np.arange(n, dtype=np.float64)
    g = None if rng is None else as_rng(rng)
    off = 0.0 if g is None else (g.random(n) - 0.5) * 0.5
    z = 1.0 - (2.0 * (i + 0.5 + off)) / n
    phi = i * 2.0 * np.pi * _GOLDEN**2 + (0.0 if g is None else 2.0 * np.pi * g.random())
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    U = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    if g is not None:
        from scipy.spatial.transform import Rotation

        U = Rotation.random(random_state=g).apply(U)
    lm = {"center": np.zeros((1, 3)), "ends": np.array([[0.0, 0.0, -R], [0.0, 0.0, R]])}
    return _finish(R * U, U, shape="sphere", params={"radius": R}, landmarks=lm, target=target, rng=rng,
                   closed=True, center=center, **kwargs)


def torus(n: int = 2000, major_radius: float = 0.05, minor_radius: float = 0.02, *, center=None, rng=None,
          target=None, **kwargs) -> ShapeCloud:
    """Torus about the z axis: tube of radius ``minor_radius`` around a circle of radius
    ``major_radius`` [m]. Normals point away from the tube's centre circle."""
    Rr = check_positive(major_radius, "major_radius")
    a = check_positive(minor_radius, "minor_radius")
    if a >= Rr:
        raise InputError(f"minor_radius ({a}) must be smaller than major_radius ({Rr}) for a ring torus")

    def prof(t):
        return Rr + a * np.cos(t), a * np.sin(t), -a * np.sin(t), a * np.cos(t)

    P, N = _sample_shape([_revolution(0.0, 2 * np.pi, prof)], n, rng)
    lm = {"center": np.zeros((1, 3))}
    return _finish(P, N, shape="torus", params={"major_radius": Rr, "minor_radius": a}, landmarks=lm,
                   target=target, rng=rng, closed=True, center=center, **kwargs)


def _elongated(name, n, length, kappa, rfun, drfun, params, center, rng, target, kwargs):
    arc = _Arc(length, kappa)
    P, N = _sample_shape(_canal_patches(arc, rfun, drfun), n, rng)
    s = np.linspace(-length / 2, length / 2, 65)
    lm = {"ends": _canal_ends(arc, rfun), "centerline": arc(s)[0], "center": arc(np.zeros(1))[0]}
    return _finish(P, N, shape=name, params=params, landmarks=lm, target=target, rng=rng, closed=True,
                   view=(1.0, 0.0, 0.0) if kappa == 0 else (0.0, 1.0, 0.0), center=center, **kwargs)


def capsule(n: int = 2000, radius: float = 0.02, length: float = 0.1, *, center=None, rng=None, target=None,
            **kwargs) -> ShapeCloud:
    """Capsule along z: the points at distance ``radius`` [m] from the segment
    ``[(0, 0, -length/2), (0, 0, length/2)]`` (``length`` is the segment length, the total
    length is ``length + 2 radius``). Landmarks: ``ends`` (the two tips), ``centerline``."""
    r = check_positive(radius, "radius")
    L = check_positive(length, "length")
    return _elongated("capsule", n, L, 0.0, lambda s: np.full(np.shape(s), r), lambda s: np.zeros(np.shape(s)),
                      {"radius": r, "length": L}, center, rng, target, kwargs)


def bent_capsule(n: int = 2000, radius: float = 0.02, length: float = 0.15, curvature: float = 8.0, *,
                 center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Capsule whose axis is a circular arc of arclength ``length`` [m] and ``curvature``
    [1/m] (bending toward +x in the x-z plane; 0 gives :func:`capsule`), the bent-capsule
    peeling benchmark of Fig. B.4. Requires ``radius * curvature < 1``."""
    r = check_positive(radius, "radius")
    L = check_positive(length, "length")
    k = check_nonnegative(curvature, "curvature")
    if r * k >= 1.0:
        raise InputError(f"radius * curvature must be < 1 (the tube would self-intersect), got {r * k:.3g}")
    return _elongated("bent_capsule", n, L, k, lambda s: np.full(np.shape(s), r), lambda s: np.zeros(np.shape(s)),
                      {"radius": r, "length": L, "curvature": k}, center, rng, target, kwargs)


def banana(n: int = 3000, length: float = 0.18, radius: float = 0.018, tip_radius: float = 0.006,
           curvature: float = 6.0, *, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Banana-like canal surface: centreline an arc of arclength ``length`` [m] and
    ``curvature`` [1/m]; radius ``r(s) = r_tip + (radius - r_tip) cos(pi s / length)``, so the
    ends are narrow (spherical caps). ``ends[0]`` is the stem end, ``ends[1]`` the tip."""
    L = check_positive(length, "length")
    R = check_positive(radius, "radius")
    rt = check_positive(tip_radius, "tip_radius")
    k = check_nonnegative(curvature, "curvature")
    if rt > R:
        raise InputError(f"tip_radius ({rt}) must not exceed radius ({R})")
    if R * k >= 1.0 or (R - rt) * np.pi / L >= 1.0:
        raise InputError("the banana self-intersects: need radius * curvature < 1 and (radius - tip_radius) pi / length < 1")

    def rf(s):
        return rt + (R - rt) * np.cos(np.pi * np.asarray(s) / L)

    def drf(s):
        return -(R - rt) * np.pi / L * np.sin(np.pi * np.asarray(s) / L)

    return _elongated("banana", n, L, k, rf, drf,
                      {"length": L, "radius": R, "tip_radius": rt, "curvature": k}, center, rng, target, kwargs)


def pear(n: int = 3000, height: float = 0.1, radius: float = 0.035, neck_radius: float = 0.016, *, center=None,
         rng=None, target=None, **kwargs) -> ShapeCloud:
    """Pear-like surface of revolution about z, ``height`` [m] tall: with ``zeta = -cos t``
    (``t in [0, pi]``), ``z = height/2 * zeta`` and ``r = sin t * g(zeta)`` where ``g`` blends
    from ``radius`` (bottom bulb) to ``neck_radius`` (top) with a logistic step at
    ``zeta = 0.15`` (width 0.25). ``ends[0]`` is the bottom (blossom end), ``ends[1]`` the stem."""
    H = check_positive(height, "height")
    Rb = check_positive(radius, "radius")
    Rt = check_positive(neck_radius, "neck_radius")
    z0, w = 0.15, 0.25

    def g(zeta):
        sig = 1.0 / (1.0 + np.exp(-(zeta - z0) / w))
        return Rb + (Rt - Rb) * sig, (Rt - Rb) * sig * (1.0 - sig) / w

    def prof(t):
        zeta = -np.cos(t)
        gv, dg = g(zeta)
        r = np.sin(t) * gv
        dr = np.cos(t) * gv + np.sin(t) ** 2 * dg
        return r, 0.5 * H * zeta, dr, 0.5 * H * np.sin(t)

    P, N = _sample_shape([_revolution(0.0, np.pi, prof)], n, rng)
    lm = {"ends": np.array([[0.0, 0.0, -H / 2], [0.0, 0.0, H / 2]]), "center": np.zeros((1, 3)),
          "centerline": np.stack([np.zeros(65), np.zeros(65), np.linspace(-H / 2, H / 2, 65)], axis=1)}
    return _finish(P, N, shape="pear", params={"height": H, "radius": Rb, "neck_radius": Rt}, landmarks=lm,
                   target=target, rng=rng, closed=True, view=(1.0, 0.0, 0.0), center=center, **kwargs)


def bowl(n: int = 2000, radius: float = 0.08, depth: float = 0.04, *, flip_normals: bool = False, center=None,
         rng=None, target=None, **kwargs) -> ShapeCloud:
    """Open bowl: the spherical cap of rim ``radius`` and ``depth`` [m] (``depth <= radius``),
    bottom at the origin, opening toward +z. The sphere has radius ``Rs = (radius^2 + depth^2)
    / (2 depth)`` and centre ``landmarks["center"] = (0, 0, Rs)``; outward normals
    ``(p - c) / Rs`` point to the convex (under) side."""
    a = check_positive(radius, "radius")
    d = check_positive(depth, "depth")
    if d > a:
        raise InputError(f"depth ({d}) must not exceed radius ({a}); the cap would close beyond a hemisphere")
    Rs = (a * a + d * d) / (2.0 * d)
    tmax = float(np.arcsin(min(a / Rs, 1.0))) if d < Rs else np.pi / 2

    def prof(t):
        return Rs * np.sin(t), Rs * (1.0 - np.cos(t)), Rs * np.cos(t), Rs * np.sin(t)

    P, N = _sample_shape([_revolution(0.0, tmax, prof)], n, rng)
    lm = {"center": np.array([[0.0, 0.0, Rs]]), "bottom": np.zeros((1, 3))}
    return _finish(P, N, shape="bowl", params={"radius": a, "depth": d, "sphere_radius": Rs}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def _smoothstep5(x):
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x), 30.0 * x * x * (1.0 - x) ** 2


def plate(n: int = 3000, radius: float = 0.12, flat_radius: float = 0.07, rim_height: float = 0.02, *,
          flip_normals: bool = False, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Open dinner plate: a flat disc of ``flat_radius`` [m] at z = 0 rising smoothly (quintic
    smoothstep, C^2) to ``rim_height`` at ``radius``. Outward normals point down (the underside)."""
    R = check_positive(radius, "radius")
    a = check_positive(flat_radius, "flat_radius")
    H = check_positive(rim_height, "rim_height")
    if a >= R:
        raise InputError(f"flat_radius ({a}) must be smaller than radius ({R})")

    def prof(t):
        s, ds = _smoothstep5((t - a) / (R - a))
        return t, H * s, np.ones_like(t), H * ds / (R - a)

    P, N = _sample_shape([_revolution(0.0, R, prof)], n, rng)
    lm = {"center": np.zeros((1, 3))}
    return _finish(P, N, shape="plate", params={"radius": R, "flat_radius": a, "rim_height": H}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def cup(n: int = 3000, radius: float = 0.04, height: float = 0.09, fillet: float = 0.008, *,
        flip_normals: bool = False, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Open cup: flat bottom disc at z = 0, a quarter-circle ``fillet`` [m], and a cylindrical
    wall of ``radius`` up to ``height`` (open top). Outward normals point away from the inside."""
    R = check_positive(radius, "radius")
    H = check_positive(height, "height")
    f = check_positive(fillet, "fillet")
    if f >= min(R, H):
        raise InputError(f"fillet ({f}) must be smaller than radius ({R}) and height ({H})")
    l1, l2 = R - f, 0.5 * np.pi * f
    total = l1 + l2 + (H - f)

    def prof(s):
        s = np.asarray(s, dtype=np.float64)
        al = np.clip((s - l1) / f, 0.0, np.pi / 2)
        r = np.where(s < l1, s, np.where(s < l1 + l2, R - f + f * np.sin(al), R))
        z = np.where(s < l1, 0.0, np.where(s < l1 + l2, f - f * np.cos(al), f + (s - l1 - l2)))
        dr = np.where(s < l1, 1.0, np.where(s < l1 + l2, np.cos(al), 0.0))
        dz = np.where(s < l1, 0.0, np.where(s < l1 + l2, np.sin(al), 1.0))
        return r, z, dr, dz

    P, N = _sample_shape([_revolution(0.0, total, prof)], n, rng)
    lm = {"center": np.array([[0.0, 0.0, H / 2]]), "bottom": np.zeros((1, 3))}
    return _finish(P, N, shape="cup", params={"radius": R, "height": H, "fillet": f}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def hemisphere(n: int = 3000, radius: float = 0.06, *, flip_normals: bool = False, center=None, rng=None,
               target=None, **kwargs) -> ShapeCloud:
    """Hemisphere phantom (Sec. 4.4.2): the open dome ``|p| = radius``, ``z >= 0`` [m] (no base),
    breast-like. Landmarks: ``center`` (origin), ``apex``. See :func:`phantom_stiffness`."""
    R = check_positive(radius, "radius")

    def prof(t):
        return R * np.cos(t), R * np.sin(t), -R * np.sin(t), R * np.cos(t)

    P, N = _sample_shape([_revolution(0.0, np.pi / 2, prof)], n, rng)
    lm = {"center": np.zeros((1, 3)), "apex": np.array([[0.0, 0.0, R]])}
    return _finish(P, N, shape="hemisphere", params={"radius": R}, landmarks=lm, target=target, rng=rng,
                   closed=False, flip_normals=flip_normals, center=center, **kwargs)


def gaussian_dimple(n: int = 3000, size: float = 0.1, depth: float = 0.015, sigma: float = 0.012, *,
                    flip_normals: bool = False, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Gaussian-dimple phantom (Sec. 4.4.1-4.4.2): the square plate ``|x|, |y| <= size/2`` [m]
    with a dent ``z = -depth exp(-(x^2 + y^2) / (2 sigma^2))``. The default normals point to
    the underside, ``(z_x, z_y, -1) / |.|`` (the dent bulges that way, so this is "outward" by
    the centroid rule); pass ``flip_normals=True`` for the top side a probe touches.
    Landmarks: ``center`` (bottom of the dent)."""
    S = check_positive(size, "size")
    D = check_positive(depth, "depth")
    sg = check_positive(sigma, "sigma")

    def fn(u, v):
        x = (u - 0.5) * S
        y = (v - 0.5) * S
        e = np.exp(-(x * x + y * y) / (2.0 * sg * sg))
        z = -D * e
        zx, zy = D * e * x / sg**2, D * e * y / sg**2
        Nn = np.stack([zx, zy, -np.ones_like(x)], axis=1)
        return np.stack([x, y, z], axis=1), Nn / np.linalg.norm(Nn, axis=1, keepdims=True)

    P, N = _sample_shape([_Patch(fn)], n, rng)
    lm = {"center": np.array([[0.0, 0.0, -D]])}
    return _finish(P, N, shape="gaussian_dimple", params={"size": S, "depth": D, "sigma": sg}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def _segment_distance(P, a, b):
    ab = b - a
    t = np.clip((P - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(P - (a + t[:, None] * ab), axis=1)


def t_shape(n: int = 3000, radius: float = 0.015, bar_length: float = 0.12, stem_length: float = 0.1, *,
            center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """T-shaped solid (Fig. B.7): the surface of the union of a horizontal capsule (axis
    ``[(-bar/2, 0, 0), (bar/2, 0, 0)]``) and a vertical one (axis ``[(0, 0, -stem), (0, 0, 0)]``),
    both of ``radius`` [m]; the crease where they meet is the concave region. Landmarks:
    ``tips`` ``(3, 3)`` (left, right, bottom), ``ends`` (left and right bar tips)."""
    r = check_positive(radius, "radius")
    Lb = check_positive(bar_length, "bar_length")
    Ls = check_positive(stem_length, "stem_length")
    if Lb <= 2 * r or Ls <= r:
        raise InputError("bar_length must exceed 2 radius and stem_length must exceed radius")

    a_bar, b_bar = np.array([-Lb / 2, 0, 0.0]), np.array([Lb / 2, 0, 0.0])
    a_stem, b_stem = np.array([0.0, 0, -Ls]), np.array([0.0, 0, 0.0])

    def capsule_patches(a, b):
        L = float(np.linalg.norm(b - a))
        z = (b - a) / L
        x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        Rm = np.stack([x, y, z], axis=1)
        mid = 0.5 * (a + b)
        base = _canal_patches(_Arc(L, 0.0), lambda s: np.full(np.shape(s), r), lambda s: np.zeros(np.shape(s)))

        def wrap(p):
            def fn(u, v):
                P, N = p.fn(u, v)
                return P @ Rm.T + mid, N @ Rm.T

            return _Patch(fn)

        return [wrap(p) for p in base]

    patches = capsule_patches(a_bar, b_bar) + capsule_patches(a_stem, b_stem)

    def reject(P):
        # strictly inside the other capsule (a point on one capsule's surface inside the other)
        inside_bar = _segment_distance(P, a_bar, b_bar) < r * (1 - 1e-9)
        inside_stem = _segment_distance(P, a_stem, b_stem) < r * (1 - 1e-9)
        return inside_bar | inside_stem

    P, N = _sample_shape(patches, n, rng, reject=reject)
    tips = np.array([[-Lb / 2 - r, 0, 0], [Lb / 2 + r, 0, 0], [0, 0, -Ls - r]])
    lm = {"tips": tips, "ends": tips[:2], "center": np.zeros((1, 3))}
    return _finish(P, N, shape="t_shape", params={"radius": r, "bar_length": Lb, "stem_length": Ls}, landmarks=lm,
                   target=target, rng=rng, closed=True, view=(0.0, 1.0, 0.0), center=center, **kwargs)


for _f in (torus, capsule, bent_capsule, banana, pear, bowl, plate, cup, hemisphere, gaussian_dimple, t_shape, sphere):
    _f.__doc__ = (_f.__doc__ or "") + f"""

    Args:
        n: number of points.
        center: optional ``(3,)`` translation [m] of the whole shape.
        rng: ``numpy.random.Generator`` or seed for the jitter; None gives a deterministic lattice.
        {_TARGET_DOC}
        **kwargs: forwarded to :class:`ShapeCloud` / ``PointCloud`` (``k``, ``name``).
    """


# ====================================================================== phantom stiffness
@dataclass(frozen=True)
class Inclusion:
    """A stiff inclusion seen on the phantom surface: ``kind`` "sphere" (dome profile
    ``(1 - (d/r)^2)^2``), "flat" (square plateau of half side ``size``, smooth edge) or "u"
    (U-shaped band; ``center`` is the midpoint of its base); ``delta`` is the stiffness
    increase at its peak [kPa]."""

    kind: str
    center: tuple[float, float, float]
    size: float
    delta: float


def phantom_inclusions(kind: str, *, radius: float = 0.06, size: float = 0.1, depth: float = 0.015,
                       sigma: float = 0.012) -> tuple[float, list[Inclusion]]:
    """Baseline stiffness [kPa] and inclusions of the two phantoms of Sec. 4.4.2.

    * ``"hemisphere"``: baseline 35 kPa; three spherical inclusions of radius 10, 5 and 5 mm
      (peaks 80, 75, 75 kPa: contrast > 2x as in the thesis).
    * ``"gaussian_dimple"``: baseline 125 kPa; a flat stiff 1.5 x 1.5 cm inclusion (+50 kPa,
      contrast ~1.4x), a spherical one of radius 5 mm (+45 kPa) and a small U-shaped lesion
      2 x 5 mm (+40 kPa).

    The thesis gives sizes, baselines and contrasts but not positions; the positions here are
    fixed fractions of the phantom size, on the surface produced by :func:`hemisphere` /
    :func:`gaussian_dimple` with the same parameters, away from the dent and the rim.
    """
    if kind in ("hemisphere", "hemi"):
        R = check_positive(radius, "radius")

        def on_dome(polar_deg, az_deg):
            p, a = np.radians(polar_deg), np.radians(az_deg)
            return (R * np.sin(p) * np.cos(a), R * np.sin(p) * np.sin(a), R * np.cos(p))

        return 35.0, [
            Inclusion("sphere", on_dome(35.0, 20.0), 0.010, 45.0),
            Inclusion("sphere", on_dome(50.0, 150.0), 0.005, 40.0),
            Inclusion("sphere", on_dome(30.0, 260.0), 0.005, 40.0),
        ]
    if kind in ("gaussian_dimple", "dimple"):
        S = check_positive(size, "size")
        D, sg = check_positive(depth, "depth"), check_positive(sigma, "sigma")

        def on_plate(fx, fy):
            x, y = fx * S, fy * S
            return (x, y, -D * np.exp(-(x * x + y * y) / (2 * sg * sg)))

        return 125.0, [
            Inclusion("flat", on_plate(-0.27, 0.25), 0.0075, 50.0),
            Inclusion("sphere", on_plate(0.28, 0.27), 0.005, 45.0),
            Inclusion("u", on_plate(0.05, -0.32), 0.0, 40.0),
        ]
    raise InputError(f"unknown phantom {kind!r}; choose 'hemisphere' or 'gaussian_dimple'")


def _u_distance(xy: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance (in the x-y plane) to a U polyline 2 mm wide and 5 mm tall whose base has its
    midpoint at ``c`` (legs along +y)."""
    w, h = 0.002, 0.005
    cx, cy = c[0], c[1]
    segs = [((cx - w / 2, cy + h), (cx - w / 2, cy)),
            ((cx - w / 2, cy), (cx + w / 2, cy)),
            ((cx + w / 2, cy), (cx + w / 2, cy + h))]
    d = np.full(xy.shape[0], np.inf)
    for a, b in segs:
        a, b = np.array(a), np.array(b)
        ab = b - a
        t = np.clip((xy - a) @ ab / (ab @ ab), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(xy - (a + t[:, None] * ab), axis=1))
    return d


def phantom_stiffness(cloud, kind: str | None = None, **params) -> np.ndarray:
    """Ground-truth elasticity ``(N,)`` [kPa] of a phantom at the cloud's points (Sec. 4.4.2).

    ``E(p) = E_base + sum_k delta_k phi_k(p)`` with, for a spherical inclusion of radius
    ``r``, ``phi = (1 - (d/r)^2)^2`` for ``d = |p - c| < r`` (a dome-shaped peak), for the flat
    inclusion a plateau in the Chebyshev distance in x-y (1 inside the square, quintic
    smoothstep to 0 over 2 mm outside), and for the U lesion ``(1 - (d/w)^2)^2`` with ``d`` the
    x-y distance to the U polyline and ``w = 1 mm``. Each ``phi`` is 1 at its peak and 0 far
    away, so ``E`` equals the baseline away from the inclusions.

    Args:
        cloud: a :class:`ShapeCloud` from :func:`hemisphere` / :func:`gaussian_dimple` (kind and
            size taken from its ``params``), or any cloud / ``(N, 3)`` points in the phantom frame.
        kind: "hemisphere" or "gaussian_dimple" (inferred from a ShapeCloud when None).
        **params: phantom size parameters (``radius``; ``size``, ``depth``, ``sigma``) when the
            cloud does not carry them.
    """
    if isinstance(cloud, (PointCloud, Mesh)):
        P = np.asarray(cloud.points)
    else:
        P = as_points(cloud, "points")
    sp = dict(getattr(cloud, "params", {}) or {})
    if kind is None:
        kind = sp.get("shape")
        if kind is None:
            raise InputError("pass kind='hemisphere' or kind='gaussian_dimple' (the cloud does not say which phantom it is)")
    keys = ("radius",) if kind in ("hemisphere", "hemi") else ("size", "depth", "sigma")
    kw = {k: sp[k] for k in keys if k in sp and sp.get("shape") in (kind, None)}
    kw.update(params)
    base, incl = phantom_inclusions(kind, **kw)
    E = np.full(P.shape[0], base)
    for inc in incl:
        c = np.asarray(inc.center)
        if inc.kind == "sphere":
            x = np.linalg.norm(P - c, axis=1) / inc.size
            phi = np.where(x < 1.0, (1.0 - x * x) ** 2, 0.0)
        elif inc.kind == "flat":
            cheb = np.max(np.abs(P[:, :2] - c[:2]), axis=1)
            s, _ = _smoothstep5((cheb - inc.size) / 0.002)
            phi = 1.0 - s
        else:
            x = _u_distance(P[:, :2], c) / 0.001
            phi = np.where(x < 1.0, (1.0 - x * x) ** 2, 0.0)
        E += inc.delta * phi
    return E


# ====================================================================== meshes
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
    V = [np.array([[0.0, 0.0, -L / 2 - r]])]
    for rr, z in rings:
        V.append(np.stack([rr * np.cos(phi), rr * np.sin(phi), np.full(na, z)], axis=1))
    V.append(np.array([[0.0, 0.0, L / 2 + r]]))
    V = np.vstack(V)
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
