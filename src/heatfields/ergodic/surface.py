"""Tactile ergodic coverage on raw point clouds: PC-HEDAC (thesis Sec. 4.3, Eq. 4.15-4.30).

One control step of :class:`SurfaceErgodicController`:

1. the agent's nearest cloud points (exact search in a voxel grid built once, warm-started
   from the previous step);
2. a least-squares tangent plane of the ``n_neighbors`` nearest (normal ``n``, reference point
   ``x_r`` = their centroid); the agent is projected onto it, ``x^par = x - <x - x_r, n> n``
   (Eq. 4.18), and the neighbours get tangent coordinates ``xi_j = <v_j - x^par, (t1, t2)>``
   (Eq. 4.19);
3. coverage from a **Gaussian** footprint on the ``footprint_neighbors`` nearest points,
   ``p_j += exp(-|x^par - v_j|^2 / r_a)`` (Eq. 4.20-4.21) with ``d`` the Euclidean distance [m]
   and ``r_a = footprint_radius**2`` [m^2]: a point one footprint radius away receives
   ``exp(-1)``. (The public reference code squared an already squared distance, which gives a
   flat disk.);
4. the source ``s = q exp(-p)`` (Eq. 2.27) diffused in the spectral domain for
   ``tau = beta h^2`` (Eq. 4.22-4.26): ``u = Phi diag(exp(-lam tau)) Phi^T M s``;
5. the gradient of ``u`` at ``x^par`` from a weighted cubic polynomial fit to the heights
   ``u_j`` over ``xi_j`` with ``w_j = exp(-|xi_j|^2 / max_k |xi_k|^2)`` (Eq. 4.28-4.29), lifted to
   3-D as ``dP/dxi1 t1 + dP/dxi2 t2`` (Eq. 4.30);
6. a second-order agent with unit mass and damping driven by the gradient (Eq. 4.27),
   ``dv/dt = a - damping v`` with ``a = gain grad u / |grad u|`` (default) or ``gain grad u``,
   velocity kept tangent and below ``max_speed``; the target orientation is the normal ``n``.

**Cost per step.** Only the footprint points change their coverage in a step, so only their
source values change. The controller keeps the source ``s_i = q_i exp(-p_i)`` per point and the
spectral coefficients ``c = Phi^T M s``; a step adds ``Phi[j]^T m_j (s_j^new - s_j^old)`` for the
changed points only (none where ``q_j = 0``) and evaluates ``u_j = Phi[j] (exp(-lam tau) * c)``
only at the ``n_neighbors`` points the gradient fit needs: ``O((K_f + K) x n_eigs)`` per step
instead of ``O(N x n_eigs)``. This is exact, not a linearisation of ``exp(-p)``: the
nonlinearity is evaluated per point, and the projection is linear in ``s``. The running sum's
absolute round-off (about ``eps`` times the total source mass it has absorbed) is kept below
``resync_tol`` relative to the current source by exact recomputations, which are rare (the
source shrinks by orders of magnitude while it is covered). ``method="naive"`` runs the same
dynamics with the full ``Phi (exp(-lam tau) * Phi^T M s)`` every step (the benchmark
baseline) and ``method="numpy"`` is a pure-numpy reference of the whole step (k-d tree,
``lstsq``, full diffusion) to test the compiled kernel against.

**Open boundaries.** A single-view scan is an open patch, often in several pieces, with
density falling towards grazing views. Whether the agent has left the sampled surface is
decided from the tangent-plane geometry, not from a global spacing (a global bound fires in
merely sparse regions and pins the agent there): its ``n_neighbors`` nearest points, projected
on the tangent plane around the projected agent, are sorted by angle; the agent lies outside
their convex hull exactly when the largest angular gap exceeds ``pi`` (the cloud's boundary
points are those with a gap above ``pi / 2``, Sec. 2.3.1). It is then moved back to the
nearest point of the chord between the two neighbours that bound the gap, and the outward
component of its velocity is *reflected*, so it keeps its speed and turns back inward. Inside
the hull (a notch of the rim, a gap between pieces) a leash in *local* spacings applies: at
most ``hole_factor`` (2) times the mean nearest-neighbour distance of its neighbours from the
nearest point. At either guard the command loses its outward part; when the wall takes most
of it (more than 45 degrees), the agent follows the wall in its direction of motion instead of
following the small, sign-flipping remainder, which would pin it under a field maximum beyond
the wall. The field itself keeps the Laplacian's natural zero-flux (Neumann) condition at the
rim; the cubic fit uses the neighbours, which all lie on the interior side, and is evaluated
just inside when the agent is off its neighbourhood (see :func:`polynomial_gradient`).

**Sources.** ``source="exp"`` is Eq. 2.27, ``s = q exp(-p)``: it saturates. Once a region is
covered its source underflows, the field sinks below the truncated series' ringing and the
agent is left on spurious maxima (plate scan: the metric rises from its minimum in long runs).
``source="residual"`` is the normalised residual ``s = q / Q - p / P`` with ``Q = sum(m q)``,
``P = sum(m p)``: target and coverage as distributions of unit mass, the quantity Eq. 3.14
measures. It depends on the coverage only through its distribution, so it does not decay
with time, and it is signed: over-covered points are sinks. Two alternatives were measured and
rejected: the clipped deficit ``max(q / Q - p / P, 0)`` cannot be dented where the target is
already over-covered, so an agent on a field maximum between uncovered parts stays there
(banana scan: 36% of the target reached); ``q exp(-p Q / P)`` has too little contrast and stalls
similarly. The residual is linear in ``p``, so a step keeps ``c = Phi^T M p`` incrementally
(the same ``O(K_f x n_eigs)`` update as SMC) and the field is
``u = Phi (w * (Phi^T M q / Q - c / P))``; it is the heat-kernel analogue of the SMC field
(:class:`~heatfields.ergodic.surface_baselines.EigenSMCController` uses Sobolev-type weights).
Late in long runs the coverage mass ``P`` is large, a step dents the field by ``1 / P``, and
the agent can hover for a few hundred steps on a maximum before it has dug it out (reported
as a stall by :func:`detect_stall`).

**Stalls.** :meth:`SurfaceErgodicController.run` marks the run ``stalled`` when, over some
window of ``stall_window`` steps, the path is below ``stall_fraction`` of the full-speed path
or all positions stay within one footprint radius (:func:`detect_stall`).

**Ergodic metric.** :meth:`SurfaceErgodicController.metric` is the library's normalised
ergodicity (Eq. 3.14) with point areas as masses and *normalised* coverage (see
:func:`heatfields.ergodic.metrics.normalized_ergodicity`, which it equals).

**Choosing beta and the footprint.** A truncated basis resolves features down to about its
shortest wavelength; below ``lam_max tau ~ 10`` the truncated series rings, and its spurious
maxima trap the agent, so that is the default ``beta``. The footprint must be comparable to
the diffusion length ``sqrt(2 tau)``: a much smaller footprint barely dents the diffused field
and the agent circles the field's maximum. The default is ``sqrt(tau / 2)``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .._numba import njit
from .._validation import as_finite_array, as_points, check_int, check_nonnegative, check_positive
from ..errors import GeometryError, HeatfieldsWarning, InputError

#: default ``lam_max * tau`` (the highest kept mode decays to exp(-10) ~ 4.5e-5)
_AUTO_DECAY = 10.0
#: the gradient is evaluated at the agent while it lies within this fraction of the
#: neighbourhood radius from the neighbours' centroid, else at that distance (open boundaries)
_INTERIOR = 0.25

__all__ = [
    "SurfaceErgodicController",
    "SurfaceAgent",
    "SurfaceRun",
    "SurfaceIndex",
    "gaussian_footprint",
    "fit_tangent_plane",
    "tangent_coordinates",
    "polynomial_gradient",
    "largest_angular_gap",
    "detect_stall",
    "target_start",
    "open_boundary_guard",
    "validate_target",
]


# ----------------------------------------------------------------------------- public helpers
def gaussian_footprint(distance, footprint_radius: float) -> np.ndarray:
    """Coverage footprint ``k = exp(-d^2 / r_a)`` with ``r_a = footprint_radius**2`` (Eq. 4.20).

    Args:
        distance: Euclidean distances ``d`` [m] (any shape), not squared.
        footprint_radius: ``sqrt(r_a)`` [m]; ``k = exp(-1)`` at this distance, ``exp(-4)`` at twice it.
    """
    d = as_finite_array(distance, "distance")
    r = check_positive(footprint_radius, "footprint_radius")
    return np.exp(-(d * d) / (r * r))


def validate_target(target, n: int | None = None, name: str = "target") -> np.ndarray:
    """Check a target distribution ``q``: finite, ``>= 0``, not all zero; returns float64 copy."""
    q = np.array(as_finite_array(target, name), dtype=np.float64, copy=True)
    if q.ndim != 1 or (n is not None and q.shape[0] != n):
        want = f"({n},)" if n is not None else "(N,)"
        raise InputError(f"{name} must have shape {want} (one value per cloud point), got {q.shape}")
    if np.any(q < 0):
        raise InputError(
            f"{name} has {int(np.sum(q < 0))} negative value(s) (min {q.min():.3g}); a coverage target is a "
            "non-negative density: clip or shift it"
        )
    if not np.any(q > 0):
        raise InputError(f"{name} is zero everywhere: there is nothing to cover; give a target with positive values")
    return q


def fit_tangent_plane(points, reference_normal=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane of ``(K, 3)`` points: ``(x_r (3,), n (3,))``.

    ``x_r`` is the centroid, ``n`` the unit eigenvector of the smallest covariance eigenvalue,
    flipped to agree with ``reference_normal`` when given.
    """
    P = as_points(points, "points", min_points=3)
    c = P.mean(axis=0)
    X = P - c
    _, V = np.linalg.eigh(X.T @ X)
    n = V[:, 0]
    if reference_normal is not None and float(np.dot(n, np.asarray(reference_normal, dtype=float))) < 0:
        n = -n
    return c, n / np.linalg.norm(n)


def _tangent_basis_np(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.zeros(3)
    a[int(np.argmin(np.abs(n)))] = 1.0
    t1 = a - np.dot(a, n) * n
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return t1, t2


def tangent_coordinates(x, neighbours, x_r, normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project ``x`` onto the plane ``(x_r, normal)`` (Eq. 4.18) and give the neighbours' 2-D
    tangent coordinates relative to the projected point (Eq. 4.19).

    Returns ``(x_par (3,), xi (K, 2), T (3, 2))`` with ``T`` the columns ``t1, t2``.
    """
    x = as_finite_array(x, "x", shape=(3,))
    V = as_points(neighbours, "neighbours")
    n = as_finite_array(normal, "normal", shape=(3,))
    n = n / np.linalg.norm(n)
    x_par = x - np.dot(x - np.asarray(x_r, dtype=float), n) * n
    t1, t2 = _tangent_basis_np(n)
    T = np.stack([t1, t2], axis=1)
    return x_par, (V - x_par) @ T, T


def _poly_design(xi: np.ndarray) -> np.ndarray:
    x, y = xi[:, 0], xi[:, 1]
    return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y, x**3, x * x * y, x * y * y, y**3], axis=1)


def _evaluation_point(xi_scaled: np.ndarray) -> np.ndarray:
    """Scaled tangent point where the gradient is evaluated: the agent (origin), or, if it is
    farther than ``_INTERIOR`` from the neighbours' centroid, the point at that distance."""
    c = xi_scaled.mean(axis=0)
    e = -c
    de = float(np.linalg.norm(e))
    if de > _INTERIOR:
        return c + e * (_INTERIOR / de)
    return np.zeros(2)


def polynomial_gradient(xi, values, at=None) -> np.ndarray:
    """Gradient of the weighted cubic least-squares fit (Eq. 4.28-4.29) of ``values`` over ``xi``.

    Args:
        xi: ``(K, 2)`` tangent coordinates [m] relative to the agent (K >= 10, not collinear).
        values: ``(K,)`` heights ``u_j``.
        at: ``(2,)`` tangent point [m] where to evaluate; default the agent (the origin) while
            it lies inside its neighbourhood, i.e. within ``0.25 rho`` (``rho = max |xi|``) of the
            neighbours' centroid. An agent outside it (past an open boundary) would make the
            cubic extrapolate, whose slope there is unreliable and tends to point outwards and
            pin the agent to the rim; the gradient is then taken at the nearest point of that
            inner disc.

    Returns ``(2,)`` = ``(dP/dxi1, dP/dxi2)``; weights ``w_j = exp(-|xi_j|^2 / max_k |xi_k|^2)``.
    """
    xi = as_finite_array(xi, "xi")
    u = as_finite_array(values, "values")
    if xi.ndim != 2 or xi.shape[1] != 2 or u.shape != (xi.shape[0],):
        raise InputError(f"xi must be (K, 2) and values (K,), got {xi.shape} and {u.shape}")
    if xi.shape[0] < 10:
        raise InputError(f"a cubic fit has 10 coefficients and needs >= 10 neighbours, got {xi.shape[0]}")
    r2 = np.sum(xi * xi, axis=1)
    rho2 = float(r2.max())
    if rho2 <= 0:
        raise GeometryError("all neighbours coincide with the agent: no tangent spread to fit a gradient")
    rho = math.sqrt(rho2)
    w = np.exp(-r2 / rho2)
    xs = xi / rho
    A = _poly_design(xs) * np.sqrt(w)[:, None]
    a = np.linalg.lstsq(A, u * np.sqrt(w), rcond=None)[0]
    x, y = (_evaluation_point(xs) if at is None else as_finite_array(at, "at", shape=(2,)) / rho)
    gx = a[1] + 2 * a[3] * x + a[4] * y + 3 * a[6] * x * x + 2 * a[7] * x * y + a[8] * y * y
    gy = a[2] + a[4] * x + 2 * a[5] * y + a[7] * x * x + 2 * a[8] * x * y + 3 * a[9] * y * y
    return np.array([gx, gy]) / rho


def largest_angular_gap(xi) -> tuple[float, int, int]:
    """Largest angular gap [rad] of ``(K, 2)`` tangent coordinates ``xi`` around the origin,
    with the rows ``(i, j)`` of the two neighbours that bound it (counter-clockwise from ``i``
    to ``j``). The origin lies outside the convex hull of the points exactly when the gap
    exceeds ``pi``; the cloud's boundary points are those with a gap above ``pi / 2``
    (Sec. 2.3.1, :func:`heatfields.geometry.pointcloud.boundary_mask`). Points at the origin
    are ignored."""
    xi = as_finite_array(xi, "xi")
    if xi.ndim != 2 or xi.shape[1] != 2:
        raise InputError(f"xi must be (K, 2) tangent coordinates, got shape {xi.shape}")
    r2 = np.sum(xi * xi, axis=1)
    rows = np.flatnonzero(r2 > 1e-20 * (r2.max() if r2.size else 0.0))
    if rows.size < 3:
        raise GeometryError(f"an angular gap needs >= 3 neighbours away from the agent, got {rows.size}")
    ang = np.arctan2(xi[rows, 1], xi[rows, 0])
    order = np.argsort(ang, kind="stable")
    a = ang[order]
    gaps = np.r_[np.diff(a), a[0] + 2 * np.pi - a[-1]]
    k = int(np.argmax(gaps))
    return float(gaps[k]), int(rows[order[k]]), int(rows[order[(k + 1) % a.size]])


def open_boundary_guard(x_par, neighbours, T) -> tuple[np.ndarray, np.ndarray | None]:
    """Numpy twin of the compiled open-boundary guard (module docstring, "Open boundaries").

    Args:
        x_par: ``(3,)`` projected agent [m].
        neighbours: ``(K, 3)`` its nearest cloud points [m].
        T: ``(3, 2)`` tangent basis ``t1, t2``.

    Returns ``(x_par', u)``: the agent unchanged and ``u = None`` while it lies inside its
    neighbours' tangent hull (largest angular gap ``<= pi``); else the nearest point of the
    chord between the two neighbours bounding the gap and the outward unit direction ``u``
    (3,) from that point to the agent.
    """
    xi = (np.asarray(neighbours, dtype=float) - x_par) @ T
    gap, i, j = largest_angular_gap(xi)
    if gap <= np.pi:
        return x_par, None
    a, e = xi[i], xi[j] - xi[i]
    L2 = float(e @ e)
    t = min(max(-float(a @ e) / L2, 0.0), 1.0) if L2 > 0 else 0.0
    sp = a + t * e
    ds = float(np.linalg.norm(sp))
    if ds > 0:
        u2 = -sp / ds
    else:
        th = math.atan2(xi[i, 1], xi[i, 0]) + 0.5 * gap
        u2 = np.array([math.cos(th), math.sin(th)])
    return x_par + T @ sp, T @ u2


def _metric(pq: np.ndarray, cov: np.ndarray, m: np.ndarray) -> float:
    """Eq. 3.14 as :func:`heatfields.ergodic.metrics.normalized_ergodicity` with target
    probability masses ``pq`` precomputed (numpy twin of :func:`_metric_nb`)."""
    cm = cov * m
    tot = float(np.sum(cm))
    if tot <= 0:
        return float(np.linalg.norm(pq))
    return float(np.linalg.norm(np.maximum(pq - cm / tot, 0.0)))


# ----------------------------------------------------------------------------- numba kernels
@njit
def _select_smallest(d2, idx, n, K):
    """Reorder ``d2[:n]`` (and ``idx``) so that its ``K`` smallest values occupy ``[:K]``."""
    lo = 0
    hi = n - 1
    target = K - 1
    while lo < hi:
        mid = (lo + hi) // 2
        a = d2[lo]
        b = d2[mid]
        c = d2[hi]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
        if a > b:
            b = a
        pivot = b
        i = lo
        j = hi
        while i <= j:
            while d2[i] < pivot:
                i += 1
            while d2[j] > pivot:
                j -= 1
            if i <= j:
                t = d2[i]
                d2[i] = d2[j]
                d2[j] = t
                ti = idx[i]
                idx[i] = idx[j]
                idx[j] = ti
                i += 1
                j -= 1
        if target <= j:
            hi = j
        elif target >= i:
            lo = i
        else:
            break


@njit
def _grid_knn(x, K, Kp, P, cell_start, cell_pts, origin, cs, dims, cand_d2, cand_idx, out_idx, out_d2, warm):
    """Exact ``K`` nearest neighbours of ``x`` from a voxel grid.

    On return ``out_idx[:K]`` holds the ``K`` nearest points, the first ``Kp`` of them sorted by
    distance (nearest first), the others in no particular order; ``out_d2`` their squared
    distances. ``cand_*`` are scratch buffers of length N.

    ``warm`` = (x_prev (3), d2_K_prev) carries the previous query: the previous ``K`` points
    lie within ``r = sqrt(d2_K_prev) + |x - x_prev|`` of ``x``, so a ball query of radius ``r``
    contains the ``K`` nearest (exact). ``warm[3] < 0`` means no previous query: the search
    ring grows until the ``K``-th distance is inside the scanned box. ``warm`` is updated.
    """
    n = 0
    if warm[3] >= 0.0:
        dx = x[0] - warm[0]
        dy = x[1] - warm[1]
        dz = x[2] - warm[2]
        r = math.sqrt(warm[3]) + math.sqrt(dx * dx + dy * dy + dz * dz)
        r = r * (1.0 + 1e-12) + 1e-300
        r2 = r * r
        x0 = max(int(math.floor((x[0] - r - origin[0]) / cs)), 0)
        x1 = min(int(math.floor((x[0] + r - origin[0]) / cs)), dims[0] - 1)
        y0 = max(int(math.floor((x[1] - r - origin[1]) / cs)), 0)
        y1 = min(int(math.floor((x[1] + r - origin[1]) / cs)), dims[1] - 1)
        z0 = max(int(math.floor((x[2] - r - origin[2]) / cs)), 0)
        z1 = min(int(math.floor((x[2] + r - origin[2]) / cs)), dims[2] - 1)
        for ix in range(x0, x1 + 1):
            for iy in range(y0, y1 + 1):
                base = (ix * dims[1] + iy) * dims[2]
                for iz in range(z0, z1 + 1):
                    cell = base + iz
                    for t in range(cell_start[cell], cell_start[cell + 1]):
                        j = cell_pts[t]
                        ex = P[j, 0] - x[0]
                        ey = P[j, 1] - x[1]
                        ez = P[j, 2] - x[2]
                        d2 = ex * ex + ey * ey + ez * ez
                        if d2 <= r2:
                            cand_d2[n] = d2
                            cand_idx[n] = j
                            n += 1
    if n < K:  # cold start (or a bound lost to round-off): growing rings
        cx = int(math.floor((x[0] - origin[0]) / cs))
        cy = int(math.floor((x[1] - origin[1]) / cs))
        cz = int(math.floor((x[2] - origin[2]) / cs))
        R = 1
        while True:
            n = 0
            x0 = max(cx - R, 0)
            x1 = min(cx + R, dims[0] - 1)
            y0 = max(cy - R, 0)
            y1 = min(cy + R, dims[1] - 1)
            z0 = max(cz - R, 0)
            z1 = min(cz + R, dims[2] - 1)
            for ix in range(x0, x1 + 1):
                for iy in range(y0, y1 + 1):
                    base = (ix * dims[1] + iy) * dims[2]
                    for iz in range(z0, z1 + 1):
                        cell = base + iz
                        for t in range(cell_start[cell], cell_start[cell + 1]):
                            j = cell_pts[t]
                            ex = P[j, 0] - x[0]
                            ey = P[j, 1] - x[1]
                            ez = P[j, 2] - x[2]
                            cand_d2[n] = ex * ex + ey * ey + ez * ez
                            cand_idx[n] = j
                            n += 1
            covers_all = (cx - R <= 0) and (cy - R <= 0) and (cz - R <= 0) and (
                cx + R >= dims[0] - 1) and (cy + R >= dims[1] - 1) and (cz + R >= dims[2] - 1)
            if n >= K:
                if covers_all:
                    break
                if n > K:
                    _select_smallest(cand_d2, cand_idx, n, K)
                dK = 0.0
                for a in range(K):
                    if cand_d2[a] > dK:
                        dK = cand_d2[a]
                m = np.inf
                lo = origin[0] + (cx - R) * cs
                m = min(m, x[0] - lo, lo + (2 * R + 1) * cs - x[0])
                lo = origin[1] + (cy - R) * cs
                m = min(m, x[1] - lo, lo + (2 * R + 1) * cs - x[1])
                lo = origin[2] + (cz - R) * cs
                m = min(m, x[2] - lo, lo + (2 * R + 1) * cs - x[2])
                if m > 0 and dK <= m * m:
                    break
            elif covers_all:
                break
            R += 1
    if n > K:
        _select_smallest(cand_d2, cand_idx, n, K)
    elif n < K:  # only when K > N: pad with the nearest found
        for a in range(n, K):
            cand_d2[a] = np.inf
            cand_idx[a] = cand_idx[0]
    if Kp < K:
        _select_smallest(cand_d2, cand_idx, K, Kp)
    for a in range(1, Kp):  # insertion sort of the first Kp
        dv = cand_d2[a]
        iv = cand_idx[a]
        b = a - 1
        while b >= 0 and cand_d2[b] > dv:
            cand_d2[b + 1] = cand_d2[b]
            cand_idx[b + 1] = cand_idx[b]
            b -= 1
        cand_d2[b + 1] = dv
        cand_idx[b + 1] = iv
    dK = 0.0
    for a in range(K):
        out_d2[a] = cand_d2[a]
        out_idx[a] = cand_idx[a]
        if cand_d2[a] > dK:
            dK = cand_d2[a]
    warm[0] = x[0]
    warm[1] = x[1]
    warm[2] = x[2]
    warm[3] = dK if n >= K else -1.0


@njit
def _tangent_basis(n, t1, t2):
    ax = 0
    if abs(n[1]) < abs(n[ax]):
        ax = 1
    if abs(n[2]) < abs(n[ax]):
        ax = 2
    for i in range(3):
        t1[i] = -n[ax] * n[i]
    t1[ax] += 1.0
    nt = math.sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
    for i in range(3):
        t1[i] /= nt
    t2[0] = n[1] * t1[2] - n[2] * t1[1]
    t2[1] = n[2] * t1[0] - n[0] * t1[2]
    t2[2] = n[0] * t1[1] - n[1] * t1[0]


@njit
def _smallest_eigvec(a00, a01, a02, a11, a12, a22, ref, n):
    """Unit eigenvector ``n`` of the smallest eigenvalue of a symmetric 3x3 matrix (closed
    form: trigonometric eigenvalues, eigenvector from the largest cross product of two rows of
    ``A - lam I``), signed to agree with ``ref``. Falls back to LAPACK when degenerate."""
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    qq = (a00 + a11 + a22) / 3.0
    p2 = (a00 - qq) ** 2 + (a11 - qq) ** 2 + (a22 - qq) ** 2 + 2.0 * p1
    ok = False
    if p2 > 0.0:
        p = math.sqrt(p2 / 6.0)
        b00 = (a00 - qq) / p
        b11 = (a11 - qq) / p
        b22 = (a22 - qq) / p
        b01 = a01 / p
        b02 = a02 / p
        b12 = a12 / p
        r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
        if r <= -1.0:
            phi = math.pi / 3.0
        elif r >= 1.0:
            phi = 0.0
        else:
            phi = math.acos(r) / 3.0
        lam = qq + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
        r00 = a00 - lam
        r11 = a11 - lam
        r22 = a22 - lam
        # rows (r00, a01, a02), (a01, r11, a12), (a02, a12, r22)
        c0x = a01 * a12 - a02 * r11
        c0y = a02 * a01 - r00 * a12
        c0z = r00 * r11 - a01 * a01
        c1x = a01 * r22 - a02 * a12
        c1y = a02 * a02 - r00 * r22
        c1z = r00 * a12 - a01 * a02
        c2x = r11 * r22 - a12 * a12
        c2y = a12 * a02 - a01 * r22
        c2z = a01 * a12 - r11 * a02
        n0 = c0x * c0x + c0y * c0y + c0z * c0z
        n1 = c1x * c1x + c1y * c1y + c1z * c1z
        n2 = c2x * c2x + c2y * c2y + c2z * c2z
        best = max(n0, n1, n2)
        if best > 1e-20 * (p * p) ** 2:
            if best == n0:
                vx, vy, vz = c0x, c0y, c0z
            elif best == n1:
                vx, vy, vz = c1x, c1y, c1z
            else:
                vx, vy, vz = c2x, c2y, c2z
            s = 1.0 / math.sqrt(best)
            n[0] = vx * s
            n[1] = vy * s
            n[2] = vz * s
            ok = True
    if not ok:
        A = np.empty((3, 3))
        A[0, 0] = a00
        A[0, 1] = a01
        A[0, 2] = a02
        A[1, 0] = a01
        A[1, 1] = a11
        A[1, 2] = a12
        A[2, 0] = a02
        A[2, 1] = a12
        A[2, 2] = a22
        _, V = np.linalg.eigh(A)
        for i in range(3):
            n[i] = V[i, 0]
        nn = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        for i in range(3):
            n[i] /= nn
    if n[0] * ref[0] + n[1] * ref[1] + n[2] * ref[2] < 0.0:
        for i in range(3):
            n[i] = -n[i]


@njit
def _plane_fit(P, normals, idx, K, xr, n):
    """Centroid ``xr`` and least-squares normal ``n`` of ``P[idx[:K]]``, oriented like the sum
    of the cloud normals of those points."""
    sx = 0.0
    sy = 0.0
    sz = 0.0
    rx = 0.0
    ry = 0.0
    rz = 0.0
    for a in range(K):
        j = idx[a]
        sx += P[j, 0]
        sy += P[j, 1]
        sz += P[j, 2]
        rx += normals[j, 0]
        ry += normals[j, 1]
        rz += normals[j, 2]
    xr[0] = sx / K
    xr[1] = sy / K
    xr[2] = sz / K
    c00 = 0.0
    c01 = 0.0
    c02 = 0.0
    c11 = 0.0
    c12 = 0.0
    c22 = 0.0
    for a in range(K):
        j = idx[a]
        d0 = P[j, 0] - xr[0]
        d1 = P[j, 1] - xr[1]
        d2 = P[j, 2] - xr[2]
        c00 += d0 * d0
        c01 += d0 * d1
        c02 += d0 * d2
        c11 += d1 * d1
        c12 += d1 * d2
        c22 += d2 * d2
    ref = np.empty(3)
    ref[0] = rx
    ref[1] = ry
    ref[2] = rz
    _smallest_eigvec(c00, c01, c02, c11, c12, c22, ref, n)


@njit
def _wls_gradient(xi1, xi2, u, K, G, rhs):
    """(dP/dxi1, dP/dxi2) of the weighted cubic least-squares fit (Eq. 4.28-4.29) at the
    agent (the origin), or, when the agent lies outside its neighbourhood (at an open
    boundary), at the nearest point of the disc of radius ``_INTERIOR rho`` around the
    neighbours' centroid (see :func:`polynomial_gradient`).

    Coordinates are scaled by ``rho = max |xi|`` (conditioning); the 10x10 normal equations
    are solved by Cholesky. ``G`` (10, 10) and ``rhs`` (10,) are scratch buffers.
    """
    rho2 = 0.0
    for a in range(K):
        r2 = xi1[a] * xi1[a] + xi2[a] * xi2[a]
        if r2 > rho2:
            rho2 = r2
    if rho2 <= 0.0:
        return 0.0, 0.0
    rho = math.sqrt(rho2)
    for i in range(10):
        rhs[i] = 0.0
        for j in range(10):
            G[i, j] = 0.0
    m = np.empty(10)
    for a in range(K):
        x = xi1[a] / rho
        y = xi2[a] / rho
        w = math.exp(-(x * x + y * y))
        m[0] = 1.0
        m[1] = x
        m[2] = y
        m[3] = x * x
        m[4] = x * y
        m[5] = y * y
        m[6] = x * x * x
        m[7] = x * x * y
        m[8] = x * y * y
        m[9] = y * y * y
        wu = w * u[a]
        for i in range(10):
            wi = w * m[i]
            rhs[i] += m[i] * wu
            for j in range(i, 10):
                G[i, j] += wi * m[j]
    tr = 0.0
    for i in range(10):
        tr += G[i, i]
    ridge = 1e-13 * tr
    # Cholesky G = L L^T in the lower triangle (G symmetric, upper filled)
    for j in range(10):
        s = G[j, j] + ridge
        for k in range(j):
            s -= G[j, k] * G[j, k]
        if s <= 0.0:
            s = ridge if ridge > 0.0 else 1e-300
        d = math.sqrt(s)
        G[j, j] = d
        for i in range(j + 1, 10):
            t = G[j, i]
            for k in range(j):
                t -= G[i, k] * G[j, k]
            G[i, j] = t / d
    for i in range(10):  # forward: L z = rhs
        t = rhs[i]
        for k in range(i):
            t -= G[i, k] * rhs[k]
        rhs[i] = t / G[i, i]
    for i in range(9, -1, -1):  # backward: L^T a = z
        t = rhs[i]
        for k in range(i + 1, 10):
            t -= G[k, i] * rhs[k]
        rhs[i] = t / G[i, i]
    # evaluation point (scaled): the agent, pulled into the neighbourhood when outside it
    cx = 0.0
    cy = 0.0
    for a in range(K):
        cx += xi1[a]
        cy += xi2[a]
    cx /= K * rho
    cy /= K * rho
    ex = -cx
    ey = -cy
    de = math.sqrt(ex * ex + ey * ey)
    x = 0.0
    y = 0.0
    if de > _INTERIOR:
        x = cx + ex * _INTERIOR / de
        y = cy + ey * _INTERIOR / de
    a = rhs
    gx = a[1] + 2.0 * a[3] * x + a[4] * y + 3.0 * a[6] * x * x + 2.0 * a[7] * x * y + a[8] * y * y
    gy = a[2] + a[4] * x + 2.0 * a[5] * y + a[7] * x * x + 2.0 * a[8] * x * y + 3.0 * a[9] * y * y
    return gx / rho, gy / rho


@njit
def _hull_guard(P, idx, Kp, xpar, t1, t2, v, out_dir):
    """Open-boundary test and guard from the tangent-plane geometry (Sec. 2.3.1).

    The ``Kp`` nearest neighbours are projected on the tangent plane around the projected
    agent ``xpar`` and sorted by angle. The agent lies outside their convex hull exactly when
    the largest angular gap between consecutive neighbours exceeds ``pi`` (all neighbours in
    one open half-plane): it has then left the sampled surface through an open boundary. It
    is moved back to the nearest point of the chord between the two neighbours that bound
    the gap (a segment inside the hull, i.e. on the sampled side of the local rim), and the
    outward component of ``v`` (outward = from that chord point to the agent) is reflected:
    the agent keeps its speed and turns back inward. Scale-free: no spacing enters, so sparse but sampled
    regions are never mistaken for a boundary. Returns 1 if it acted (``out_dir`` = the
    outward unit direction), else 0.
    """
    px = np.empty(Kp)
    py = np.empty(Kp)
    ang = np.empty(Kp)
    keep = np.empty(Kp, dtype=np.int64)
    rho2 = 0.0
    for a in range(Kp):
        j = idx[a]
        dx = P[j, 0] - xpar[0]
        dy = P[j, 1] - xpar[1]
        dz = P[j, 2] - xpar[2]
        px[a] = dx * t1[0] + dy * t1[1] + dz * t1[2]
        py[a] = dx * t2[0] + dy * t2[1] + dz * t2[2]
        rr = px[a] * px[a] + py[a] * py[a]
        if rr > rho2:
            rho2 = rr
    m = 0
    for a in range(Kp):  # a neighbour at the agent itself has no direction
        if px[a] * px[a] + py[a] * py[a] > 1e-20 * rho2:
            ang[m] = math.atan2(py[a], px[a])
            keep[m] = a
            m += 1
    if m < 3:
        return 0
    order = np.argsort(ang[:m])
    ia = order[m - 1]
    ic = order[0]
    best = ang[ic] + 2.0 * math.pi - ang[ia]
    for i in range(1, m):
        g = ang[order[i]] - ang[order[i - 1]]
        if g > best:
            best = g
            ia = order[i - 1]
            ic = order[i]
    if best <= math.pi:
        return 0
    ax = px[keep[ia]]
    ay = py[keep[ia]]
    ex = px[keep[ic]] - ax
    ey = py[keep[ic]] - ay
    L2 = ex * ex + ey * ey
    t = 0.0
    if L2 > 0.0:
        t = min(max(-(ax * ex + ay * ey) / L2, 0.0), 1.0)
    sx = ax + t * ex
    sy = ay + t * ey
    ds = math.sqrt(sx * sx + sy * sy)
    if ds > 0.0:
        ux = -sx / ds
        uy = -sy / ds
    else:  # on the chord already: outward = the gap's bisector
        th = ang[ia] + 0.5 * best
        ux = math.cos(th)
        uy = math.sin(th)
    for i in range(3):
        xpar[i] += sx * t1[i] + sy * t2[i]
        out_dir[i] = ux * t1[i] + uy * t2[i]
    vu = v[0] * out_dir[0] + v[1] * out_dir[1] + v[2] * out_dir[2]
    if vu > 0.0:
        for i in range(3):
            v[i] -= 2.0 * vu * out_dir[i]
    return 1


@njit
def _locate(x, v, K, Kp, P, normals, cell_start, cell_pts, origin, cs, dims, max_offset,
            cand_d2, cand_idx, warm, idx, d2, xr, n, t1, t2, xpar, out_dir, spacing, hole_factor):
    """``K`` neighbours, tangent plane of the nearest ``Kp`` (Eq. 4.18 projection) and the
    open-boundary guard (:func:`_hull_guard`), then the hole leash: the agent may be at most
    ``hole_factor`` local spacings (the mean of ``spacing``, the points' nearest-neighbour
    distances, over the ``Kp`` neighbours) from the nearest point, else it is pulled back to
    that distance (a notch or a gap inside its neighbours' hull); with ``max_offset > 0`` the
    bound is at most ``max_offset`` [m]. Updates ``v`` in place (outward component reflected
    when guarded); returns 1 if a guard acted, and then ``out_dir`` holds the outward unit
    direction."""
    _grid_knn(x, K, Kp, P, cell_start, cell_pts, origin, cs, dims, cand_d2, cand_idx, idx, d2, warm)
    _plane_fit(P, normals, idx, Kp, xr, n)
    off = (x[0] - xr[0]) * n[0] + (x[1] - xr[1]) * n[1] + (x[2] - xr[2]) * n[2]
    for i in range(3):
        xpar[i] = x[i] - off * n[i]
    _tangent_basis(n, t1, t2)
    guarded = _hull_guard(P, idx, Kp, xpar, t1, t2, v, out_dir)
    # distances from the projected agent; nearest neighbour for the hole leash
    jmin = 0
    dmin = np.inf
    for a in range(K):
        j = idx[a]
        dx = P[j, 0] - xpar[0]
        dy = P[j, 1] - xpar[1]
        dz = P[j, 2] - xpar[2]
        dd = dx * dx + dy * dy + dz * dz
        d2[a] = dd
        if dd < dmin:
            dmin = dd
            jmin = idx[a]
    bound = np.inf
    if hole_factor > 0.0:
        sl = 0.0
        for a in range(Kp):
            sl += spacing[idx[a]]
        bound = hole_factor * sl / Kp
    if max_offset > 0.0 and max_offset < bound:
        bound = max_offset
    if dmin > bound * bound:
        dist = math.sqrt(dmin)
        f = bound / dist
        u0 = (xpar[0] - P[jmin, 0]) / dist
        u1 = (xpar[1] - P[jmin, 1]) / dist
        u2 = (xpar[2] - P[jmin, 2]) / dist
        for i in range(3):
            xpar[i] = P[jmin, i] + (xpar[i] - P[jmin, i]) * f
        vu = v[0] * u0 + v[1] * u1 + v[2] * u2
        if vu > 0:
            v[0] -= 2.0 * vu * u0
            v[1] -= 2.0 * vu * u1
            v[2] -= 2.0 * vu * u2
        out_dir[0] = u0
        out_dir[1] = u1
        out_dir[2] = u2
        for a in range(K):
            j = idx[a]
            dx = P[j, 0] - xpar[0]
            dy = P[j, 1] - xpar[1]
            dz = P[j, 2] - xpar[2]
            d2[a] = dx * dx + dy * dy + dz * dz
        guarded = 1
    return guarded


@njit
def _wall_command(g, v, out_dir):
    """Command at an open boundary (outward unit ``out_dir``): the outward part of ``g`` is
    removed. When the wall takes most of it (the command meets the wall at more than 45
    degrees), the small along-wall remainder is unreliable (its sign flips with noise, and a
    field maximum beyond the wall would pin the agent there); the agent then follows the wall
    in its current direction of motion, with the command's magnitude (a wall follower, like a
    bug algorithm). ``v`` has no outward part here (the guard reflected it)."""
    go = g[0] * out_dir[0] + g[1] * out_dir[1] + g[2] * out_dir[2]
    if go <= 0.0:
        return
    for i in range(3):
        g[i] -= go * out_dir[i]
    gt = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    vs = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if gt < go and vs > 0.0:
        f = math.sqrt(gt * gt + go * go) / vs
        for i in range(3):
            g[i] = v[i] * f


@njit
def _advance(xpar, v, g, n, dt, gain, damping, vmax, x_out):
    """Semi-implicit Euler of ``dv/dt = gain g - damping v`` (unit mass), tangent, |v| <= vmax."""
    for i in range(3):
        v[i] = v[i] + dt * (gain * g[i] - damping * v[i])
    vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2]
    for i in range(3):
        v[i] -= vn * n[i]
    sp = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if sp > vmax:
        f = vmax / sp
        for i in range(3):
            v[i] *= f
    for i in range(3):
        x_out[i] = xpar[i] + dt * v[i]


@njit
def _metric_nb(pq, cov, m):
    """Normalised ergodicity (Eq. 3.14) with target probability masses ``pq`` (sum 1) and the
    coverage turned into probability masses ``cov m / sum(cov m)``."""
    tot = 0.0
    for i in range(cov.shape[0]):
        tot += m[i] * cov[i]
    num = 0.0
    for i in range(cov.shape[0]):
        d = pq[i] - (m[i] * cov[i] / tot if tot > 0.0 else 0.0)
        if d > 0:
            num += d * d
    return math.sqrt(num)


@njit
def _hedac_run(n_steps, mode, x, v, Kg, Kf, P, normals, cell_start, cell_pts, origin, cs, dims, warm,
               Phi, decay, mass, q, p, s, c, tcoef, acc, fparams, metric_every, step0, qbar,
               traj, nrm_out, grad_out, metric_out, spacing):
    """``n_steps`` control steps of a spectral surface controller. ``fparams`` =
    (r_a, dt, gain, damping, vmax, max_offset, coverage_rate, normalize, resync_ratio, source,
    hole_factor); ``spacing`` (N,) the points' nearest-neighbour distances [m]
    with source 0: ``q exp(-p)`` (Eq. 2.27), 1: the normalised residual ``q / Q - p / P``.

    ``mode`` 0: PC-HEDAC with incremental coefficients (see the module docstring); 1: PC-HEDAC
    with the full spectral step every step (``Phi (decay * Phi^T M s)``, the naive baseline);
    2: spectral multiscale coverage in the Laplacian eigenbasis: ``c`` accumulates the
    coefficients ``Phi^T M p`` of the (linear) coverage, ``acc[1]`` its mass, and the agent
    ascends ``u = Phi (decay * (tcoef - c / acc[1]))`` (``decay`` = the SMC weights,
    ``tcoef`` the target's coefficients), i.e. descends the spectral ergodic metric. The
    residual source of PC-HEDAC runs in mode 2 (incremental, ``decay`` = the heat filter) or in
    mode 1 with source 1 (``c = Phi^T M p`` and the whole field recomputed every step).

    ``acc`` = (sum of |m_j ds_j| since the last exact resynchronisation, current source mass
    sum(m s) (the coverage mass sum(m p) in mode 2 and for source 1), resynchronisations done):
    the running sum ``c`` carries an absolute round-off of about ``eps * acc[0]``, so ``c`` is
    recomputed exactly whenever ``acc[0]`` exceeds ``resync_ratio * acc[1]`` (relative error ~
    ``eps * resync_ratio``). Returns guard activations."""
    r_a = fparams[0]
    dt = fparams[1]
    gain = fparams[2]
    damping = fparams[3]
    vmax = fparams[4]
    max_offset = fparams[5]
    rate = fparams[6]
    normalize = fparams[7] > 0.5
    resync_ratio = fparams[8]
    kind = int(fparams[9])
    hole_factor = fparams[10]
    N = P.shape[0]
    k = Phi.shape[1]
    K = max(Kg, Kf)
    cand_d2 = np.empty(N)
    cand_idx = np.empty(N, dtype=np.int64)
    idx = np.empty(K, dtype=np.int64)
    d2 = np.empty(K)
    xr = np.empty(3)
    n = np.empty(3)
    t1 = np.empty(3)
    t2 = np.empty(3)
    xpar = np.empty(3)
    xi1 = np.empty(K)
    xi2 = np.empty(K)
    u = np.empty(K)
    G = np.empty((10, 10))
    rhs = np.empty(10)
    ufull_tmp = np.empty(N)
    out_dir = np.zeros(3)
    g = np.empty(3)
    dc = np.empty(k)
    guards = 0
    for step in range(n_steps):
        gd = _locate(x, v, K, Kg, P, normals, cell_start, cell_pts, origin, cs, dims, max_offset,
                     cand_d2, cand_idx, warm, idx, d2, xr, n, t1, t2, xpar, out_dir, spacing, hole_factor)
        guards += gd
        # coverage (Eq. 4.20-4.21) and incremental source / coefficient update
        for a in range(Kf):
            j = idx[a]
            dp = rate * math.exp(-d2[a] / r_a)
            p[j] += dp
            if mode == 2 or kind == 1:
                dm = mass[j] * dp
                acc[1] += dm
                if mode == 2:
                    for l in range(k):
                        c[l] += dm * Phi[j, l]
            elif mode == 0:
                s_new = q[j] * math.exp(-p[j])
                ds = mass[j] * (s_new - s[j])
                s[j] = s_new
                if ds != 0.0:
                    acc[0] += abs(ds)
                    acc[1] += ds
                    for l in range(k):
                        c[l] += ds * Phi[j, l]
        if mode == 0 and acc[0] > resync_ratio * acc[1]:
            tot = 0.0
            for i in range(N):
                dc[0] = mass[i] * s[i]
                tot += dc[0]
                ufull_tmp[i] = dc[0]
            c[:] = np.dot(Phi.T, ufull_tmp)
            acc[0] = 0.0
            acc[1] = tot
            acc[2] += 1.0
        if mode == 1:
            tot = 0.0
            for i in range(N):
                if kind == 1:
                    ufull_tmp[i] = mass[i] * p[i]
                else:
                    s[i] = q[i] * math.exp(-p[i])
                    ufull_tmp[i] = mass[i] * s[i]
                tot += ufull_tmp[i]
            c[:] = np.dot(Phi.T, ufull_tmp)
            if kind == 1:
                acc[1] = tot
                inv = 1.0 / tot if tot > 0.0 else 0.0
                for l in range(k):
                    dc[l] = decay[l] * (tcoef[l] - c[l] * inv)
            else:
                for l in range(k):
                    dc[l] = decay[l] * c[l]
            ufull = np.dot(Phi, dc)
            for a in range(Kg):
                u[a] = ufull[idx[a]]
        else:
            if mode == 2:
                inv = 1.0 / acc[1] if acc[1] > 0.0 else 0.0
                for l in range(k):
                    dc[l] = decay[l] * (tcoef[l] - c[l] * inv)
            else:
                for l in range(k):
                    dc[l] = decay[l] * c[l]
            for a in range(Kg):
                j = idx[a]
                val = 0.0
                for l in range(k):
                    val += Phi[j, l] * dc[l]
                u[a] = val
        # tangent coordinates (Eq. 4.19) and polynomial gradient (Eq. 4.28-4.30)
        for a in range(Kg):
            j = idx[a]
            dx = P[j, 0] - xpar[0]
            dy = P[j, 1] - xpar[1]
            dz = P[j, 2] - xpar[2]
            xi1[a] = dx * t1[0] + dy * t1[1] + dz * t1[2]
            xi2[a] = dx * t2[0] + dy * t2[1] + dz * t2[2]
        g1, g2 = _wls_gradient(xi1, xi2, u, Kg, G, rhs)
        for i in range(3):
            g[i] = g1 * t1[i] + g2 * t2[i]
        for i in range(3):
            traj[step, i] = xpar[i]
            nrm_out[step, i] = n[i]
            grad_out[step, i] = g[i]
        if gd:  # at an open boundary: no command through it, slide along it
            _wall_command(g, v, out_dir)
        if normalize:
            gn = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
            if gn > 0.0:
                for i in range(3):
                    g[i] /= gn
        _advance(xpar, v, g, n, dt, gain, damping, vmax, x)
        if metric_every > 0 and (step0 + step + 1) % metric_every == 0:
            metric_out[(step0 + step + 1) // metric_every - 1] = _metric_nb(qbar, p, mass)
    return guards


# ----------------------------------------------------------------------------- spatial index
class SurfaceIndex:
    """Exact k-nearest-neighbour search in a uniform voxel grid, callable from numba kernels.

    Built once from the cloud with cells of half the typical ``k``-th neighbour distance. A
    query from the agent reuses its previous query: the previous ``k`` points bound the new
    ``k``-th distance, so one ball query of that radius followed by a selection is exact. A
    cold query grows rings of cells until the ``k``-th distance is inside the scanned box.

    Args:
        points: ``(N, 3)`` positions [m].
        k: neighbours per query.
        tree: optional k-d tree over ``points`` (used once to size the cells).
    """

    _MAX_CELLS = 1 << 22

    def __init__(self, points, k: int, tree=None):
        P = np.ascontiguousarray(as_points(points, "points"), dtype=np.float64)
        N = P.shape[0]
        self.k = check_int(k, "k", minimum=1, maximum=N)
        if tree is None:
            from .._kdtree import KDTree

            tree = KDTree(P)
        sample = P[:: max(1, N // 2000)]
        dk, _ = tree.query(sample, k=min(self.k, N))
        dk = np.asarray(dk).reshape(sample.shape[0], -1)[:, -1]
        lo = P.min(axis=0)
        hi = P.max(axis=0)
        ext = float(np.max(hi - lo))
        cs = max(0.5 * float(np.median(dk)), 1e-9 * max(ext, 1e-300), 1e-300)
        while True:
            dims = np.maximum(np.floor((hi - lo) / cs).astype(np.int64) + 1, 1)
            if int(np.prod(dims)) <= self._MAX_CELLS:
                break
            cs *= 1.5
        ijk = np.minimum(np.floor((P - lo) / cs).astype(np.int64), dims - 1)
        cell = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        order = np.argsort(cell, kind="stable")
        counts = np.bincount(cell, minlength=int(np.prod(dims)))
        start = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=start[1:])
        self.points = P
        self.origin = lo.astype(np.float64)
        self.cell_size = float(cs)
        self.dims = dims.astype(np.int64)
        self.cell_start = start
        self.cell_points = order.astype(np.int64)
        self._cand_d2 = np.empty(N)
        self._cand_idx = np.empty(N, dtype=np.int64)
        #: (x_prev, d2_K_prev) of the last query of the agent using this index (-1: none)
        self.warm = np.array([0.0, 0.0, 0.0, -1.0])

    def query(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``(idx (k,), dist (k,) [m])`` of the ``k`` nearest points of ``x`` (3,), ascending."""
        x = as_finite_array(x, "x", shape=(3,))
        idx = np.empty(self.k, dtype=np.int64)
        d2 = np.empty(self.k)
        _grid_knn(x, self.k, self.k, self.points, self.cell_start, self.cell_points, self.origin, self.cell_size,
                  self.dims, self._cand_d2, self._cand_idx, idx, d2, np.array([0.0, 0.0, 0.0, -1.0]))
        return idx, np.sqrt(d2)


# ----------------------------------------------------------------------------- agent
def _as_cloud(cloud):
    from ..geometry.pointcloud import PointCloud

    if isinstance(cloud, PointCloud):
        return cloud
    return PointCloud(as_points(cloud, "cloud"))


class SurfaceAgent:
    """A second-order point agent (unit mass) that lives on a point-cloud surface.

    Shared by PC-HEDAC and the baselines so that all methods have the same dynamics:
    ``locate()`` finds the ``n_neighbors`` nearest points, fits the tangent plane, projects the
    agent onto it (Eq. 4.18) and applies the boundary guard; ``advance(force)`` integrates
    ``dv/dt = force - damping v`` for one step ``dt`` with the velocity kept tangent and
    ``|v| <= max_speed``.

    Args:
        cloud: a :class:`~heatfields.PointCloud` (or ``(N, 3)`` points [m]).
        start: start position ``(3,)`` [m] or a point index; default: the point nearest the
            centroid. Must lie within ``start_tolerance`` of the cloud.
        n_neighbors: ``K`` (>= 10 for the cubic fit).
        dt: control period [s].
        max_speed: speed limit [m/s] (default ``0.5 h / dt``: half a spacing per step).
        damping: viscous damping [1/s] (unit mass).
        max_offset: optional leash [m]: largest allowed distance to the nearest cloud point
            (default None: no leash). The open-boundary guard needs no distance: it acts when
            the agent lies outside its neighbours' tangent hull (module docstring). A global
            distance bound fires in merely sparse regions of a scan and pins the agent there.
        hole_factor: inside its neighbours' hull (a notch of the rim, a gap between pieces) the
            agent stays within this many local spacings of the nearest point (default 2; the
            farthest a point of a regularly sampled patch is from its nearest sample is about
            0.7 spacings; 0 disables).
        start_tolerance: largest accepted start distance to the cloud [m] (default ``3 h``).
    """

    def __init__(self, cloud, start=None, *, n_neighbors: int = 32, dt: float = 0.1, max_speed: float | None = None,
                 damping: float = 1.0, max_offset: float | None = None, start_tolerance: float | None = None,
                 search_neighbors: int | None = None, hole_factor: float = 2.0):
        self.cloud = _as_cloud(cloud)
        N = self.cloud.n_points
        self.K = check_int(n_neighbors, "n_neighbors", minimum=10, maximum=N)
        self.K_search = self.K if search_neighbors is None else max(self.K, check_int(search_neighbors, "search_neighbors", minimum=1, maximum=N))
        self.h = float(self.cloud.h)
        self.dt = check_positive(dt, "dt")
        self.max_speed = 0.5 * self.h / self.dt if max_speed is None else check_positive(max_speed, "max_speed")
        self.damping = check_nonnegative(damping, "damping")
        self.max_offset = 0.0 if max_offset is None else check_positive(max_offset, "max_offset")
        self.hole_factor = check_nonnegative(hole_factor, "hole_factor")
        self.start_tolerance = 3.0 * self.h if start_tolerance is None else check_positive(start_tolerance, "start_tolerance")
        self._P = np.ascontiguousarray(self.cloud.points, dtype=np.float64)
        self._normals = np.ascontiguousarray(self.cloud.normals, dtype=np.float64)
        self._spacing = np.ascontiguousarray(self.cloud.tree.query(self._P, k=2)[0][:, 1], dtype=np.float64)
        self.index = SurfaceIndex(self._P, self.K_search, tree=self.cloud.tree)
        self._idx = np.empty(self.K_search, dtype=np.int64)
        self._d2 = np.empty(self.K_search)
        self._xr = np.empty(3)
        self._n = np.empty(3)
        self._t1 = np.empty(3)
        self._t2 = np.empty(3)
        self._xpar = np.empty(3)
        self._out = np.zeros(3)
        self.reset(start)

    # -------------------------------------------------------------- state
    def _resolve_start(self, start) -> np.ndarray:
        P = self._P
        if start is None:
            i, _ = self.cloud.nearest(self.cloud.centroid)
            return P[int(i[0])].copy()
        arr = np.asarray(start)
        if arr.ndim == 0:
            if arr.dtype.kind not in "iu":
                raise InputError(f"start must be a point index (int) or a position (3,) [m], got {start!r}")
            i = check_int(int(arr), "start index", minimum=0, maximum=self.cloud.n_points - 1)
            return P[i].copy()
        x = as_finite_array(start, "start", shape=(3,))
        _, d = self.cloud.nearest(x)
        if float(d[0]) > self.start_tolerance:
            raise InputError(
                f"the start position is {float(d[0]):.4g} m from the nearest cloud point, more than "
                f"start_tolerance={self.start_tolerance:.4g} m (3 spacings, h={self.h:.4g} m): start the agent "
                "on the surface (e.g. at a cloud point) or raise start_tolerance"
            )
        return x.copy()

    def reset(self, start=None, velocity=None) -> None:
        """Place the agent at ``start`` (see the class docstring) with ``velocity`` (default 0)."""
        self.x = self._resolve_start(start)
        self.v = np.zeros(3) if velocity is None else as_finite_array(velocity, "velocity", shape=(3,)).copy()
        self.guard_count = 0
        self.index.warm[3] = -1.0
        self.locate()

    def locate(self, update: bool = True) -> np.ndarray:
        """Neighbours, tangent plane and projected position of the agent; returns the position.

        With ``update=False`` the agent's state (``x``, ``v``) is left untouched and only the
        read-outs (``position``, ``normal``, ``neighbors``, ...) are refreshed.
        """
        x = self.x if update else self.x.copy()
        v = self.v if update else self.v.copy()
        g = int(_locate(x, v, self.K_search, self.K, self._P, self._normals, self.index.cell_start, self.index.cell_points,
                        self.index.origin, self.index.cell_size, self.index.dims, self.max_offset,
                        self.index._cand_d2, self.index._cand_idx, self.index.warm if update else self.index.warm.copy(), self._idx,
                        self._d2, self._xr, self._n, self._t1, self._t2, self._xpar, self._out,
                        self._spacing, self.hole_factor))
        if update:
            self.guard_count += g
            self.x[:] = self._xpar
        return self._xpar.copy()

    def advance(self, force) -> np.ndarray:
        """One step of ``dv/dt = force - damping v`` (force [m/s^2], projected tangent)."""
        f = np.ascontiguousarray(as_finite_array(force, "force", shape=(3,)))
        out = np.empty(3)
        _advance(self._xpar, self.v, f, self._n, self.dt, 1.0, self.damping, self.max_speed, out)
        self.x[:] = out
        return self.locate()

    @property
    def position(self) -> np.ndarray:
        """Projected agent position ``x^par`` (3,) [m]."""
        return self._xpar.copy()

    @property
    def normal(self) -> np.ndarray:
        """Unit surface normal at the agent (3,) (the orientation target)."""
        return self._n.copy()

    @property
    def tangent_basis(self) -> np.ndarray:
        """``(3, 2)`` columns ``t1, t2`` of the local tangent plane."""
        return np.stack([self._t1, self._t2], axis=1)

    @property
    def neighbors(self) -> np.ndarray:
        """Indices ``(K_search,)`` of the agent's neighbourhood, nearest first (the first ``K``
        define the tangent plane and the gradient fit)."""
        return self._idx.copy()

    @property
    def neighbor_sq_distances(self) -> np.ndarray:
        """Squared distances ``(K_search,)`` [m^2] from the projected agent to its neighbours."""
        return self._d2.copy()

    def tangent_coords(self) -> np.ndarray:
        """``(K, 2)`` tangent coordinates of the ``K`` nearest neighbours (Eq. 4.19)."""
        d = self._P[self._idx[: self.K]] - self._xpar
        return np.stack([d @ self._t1, d @ self._t2], axis=1)

    def orientation(self) -> np.ndarray:
        """Target frame ``R_world_tool`` (3, 3): z = surface normal, x = velocity direction
        projected on the tangent plane (``t1`` when at rest), right-handed."""
        return _orientation(self._n, self.v, self._t1)


def target_start(cloud, target) -> int:
    """Default start: the point nearest the centroid of the cloud's piece (connected component
    of its k-NN graph) that holds the most target mass. A single-view scan often falls apart
    into pieces; the agent cannot leave the one it starts on. Warns when some target lies on
    other pieces (unreachable from the start)."""
    q = np.asarray(target, dtype=np.float64)
    n, lab = cloud.components
    if n == 1:
        comp = np.arange(cloud.n_points)
    else:
        mass = np.bincount(lab, weights=q, minlength=n)
        best = int(np.argmax(mass))
        comp = np.flatnonzero(lab == best)
        lost = 1.0 - float(mass[best] / mass.sum())
        if lost > 0.01:
            warnings.warn(
                f"{100 * lost:.1f}% of the target lies on pieces of the cloud (of {n}) other than the one the agent "
                f"starts on ({comp.size} points); the agent cannot reach them. Give a target on one piece or clean "
                "the scan",
                HeatfieldsWarning,
                stacklevel=3,
            )
    P = np.asarray(cloud.points)[comp]
    return int(comp[int(np.argmin(np.sum((P - P.mean(axis=0)) ** 2, axis=1)))])


def _count_within(cloud, radius: float, n_sample: int = 256) -> int:
    """Typical (90th percentile) number of cloud points within ``radius`` of a cloud point."""
    P = cloud.points
    sample = P[:: max(1, P.shape[0] // n_sample)]
    counts = np.array([len(l) for l in cloud.tree.query_ball(sample, radius)])
    return int(max(1, min(P.shape[0], np.percentile(counts, 90))))


def _orientation(n, v, t1) -> np.ndarray:
    x = v - np.dot(v, n) * n
    nx = np.linalg.norm(x)
    x = t1 if nx < 1e-12 else x / nx
    y = np.cross(n, x)
    return np.stack([x, y, n], axis=1)


# ----------------------------------------------------------------------------- controller
@dataclass
class SurfaceRun:
    """Record of :meth:`SurfaceErgodicController.run`.

    Attributes:
        positions: ``(n, 3)`` projected agent positions [m], one per step (before moving).
        normals: ``(n, 3)`` surface normals (orientation targets).
        gradients: ``(n, 3)`` tangent gradients of the diffused field (the acceleration command).
        metric: ``(m,)`` ergodic metric after every ``metric_every`` steps (empty if 0).
        metric_steps: ``(m,)`` step counts (since the controller's start) of ``metric``.
        guard_count: boundary-guard activations during the run.
        wall_time: seconds spent in the run.
        stalled: True when the agent made no progress over some window of the run (see
            :func:`detect_stall`); None when not checked (a run shorter than the window, or a
            controller that does not check).
        stall_step: step count (since the controller's start) at the end of the first stalled
            window, -1 if none.
        min_window_path: smallest path length over a window, relative to ``max_speed dt window``
            (1 = full speed throughout; nan when not checked).
    """

    positions: np.ndarray
    normals: np.ndarray
    gradients: np.ndarray
    metric: np.ndarray
    metric_steps: np.ndarray
    guard_count: int
    wall_time: float
    stalled: bool | None = None
    stall_step: int = -1
    min_window_path: float = float("nan")


def detect_stall(positions, step_length: float, window: int = 200, fraction: float = 0.25,
                 confine_radius: float = 0.0) -> tuple[int, float]:
    """First window of ``window`` steps without progress.

    A window makes no progress when the path length along it is below
    ``fraction * step_length * window`` (``step_length = max_speed dt`` [m], the path at full
    speed), or when all its positions lie within ``confine_radius`` [m] of their mean (an
    agent circling on one spot; 0 disables this test). A constant-speed HEDAC agent moves at
    about full speed while the field guides it; pinned at a guard or oscillating about a
    spurious maximum it does not.

    Args:
        positions: ``(n, 3)`` positions [m], one per step.
        step_length: full-speed path per step [m].
        window: steps per sliding window.
        fraction: progress threshold (see above).
        confine_radius: see above [m].

    Returns ``(i, r)``: ``i`` the index into ``positions`` of the end of the first stalled
    window (-1 if none; also -1 when ``n <= window``) and ``r`` the smallest window path
    relative to ``step_length * window`` (nan when ``n <= window``).
    """
    X = as_finite_array(positions, "positions")
    if X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"positions must be (n, 3), got shape {X.shape}")
    w = check_int(window, "window", minimum=1)
    L = check_positive(step_length, "step_length")
    f = check_nonnegative(fraction, "fraction")
    R = check_nonnegative(confine_radius, "confine_radius")
    if X.shape[0] <= w:
        return -1, float("nan")
    cs = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))]
    path = (cs[w:] - cs[:-w]) / (L * w)  # path over positions [i, i + w]
    bad = path < f
    if R > 0:
        stride = max(1, w // 10)
        for i in range(0, X.shape[0] - w, stride):
            Y = X[i: i + w + 1]
            if not bad[i] and float(np.max(np.linalg.norm(Y - Y.mean(axis=0), axis=1))) < R:
                bad[i] = True
    hit = np.flatnonzero(bad)
    return (int(hit[0]) + w if hit.size else -1), float(path.min())


_METHODS = ("incremental", "naive", "numpy")
_SOURCES = ("exp", "residual")


class SurfaceErgodicController:
    """PC-HEDAC: ergodic coverage of a target distribution on a point cloud (Sec. 4.3).

    Preprocessing (once): the cloud's Laplacian and its first ``n_eigs`` eigenpairs
    (Eq. 4.15), the voxel index for neighbour queries, ``tau = beta h^2`` (Eq. 4.26).
    Each step costs ``O((footprint_neighbors + n_neighbors) x n_eigs)`` (module docstring).

    Args:
        cloud: a :class:`~heatfields.PointCloud` or ``(N, 3)`` points [m].
        target: ``(N,)`` target ``q >= 0`` (not all zero). Stored normalised to max 1.
        basis: a precomputed :class:`~heatfields.diffusion.spectral.SpectralBasis` of this cloud
            (reuse one across controllers; computing it dominates the setup).
        n_eigs: eigenpairs when ``basis`` is not given (default 200, at most N - 2).
        beta: diffusion time relative to the spacing, ``tau = beta h^2`` (Eq. 4.26). Default: the
            shortest time the truncated basis represents accurately, ``lam_max tau = 10``
            (the highest kept mode decays to ``exp(-10)``); a shorter one warns, because the
            truncated series rings and its spurious maxima trap the agent.
        n_neighbors: neighbourhood ``K`` of the tangent plane and the gradient fit (>= 10).
        footprint_radius: ``sqrt(r_a)`` [m] of the Gaussian footprint (default ``sqrt(tau / 2)``,
            half the diffusion length ``sqrt(2 tau)``). The footprint must be comparable to the
            smallest feature the diffused field resolves, or covering a spot barely dents the
            field and the agent circles around the field's maximum.
        footprint_neighbors: the footprint is applied to this many nearest points (default:
            the typical number of points within ``2 footprint_radius``, where the Gaussian has
            fallen to ``exp(-4)``).
        coverage_rate: coverage added per step at the footprint centre (Eq. 4.21 uses 1).
        dt, max_speed, damping, max_offset, start_tolerance: see :class:`SurfaceAgent`.
        start: start position ``(3,)`` [m] or point index; default :func:`target_start` (on the
            piece of the cloud holding most of the target).
        normalize: drive with the gradient direction, ``a = gain grad u / |grad u|`` (default;
            constant-speed HEDAC agents as in the original HEDAC), or with the raw gradient
            ``a = gain grad u`` (Eq. 4.27 literally; the field, hence the push, decays
            exponentially away from the target, so the agent can stall far from it).
        gain: acceleration [m/s^2] per unit direction (default ``2 damping max_speed``, so the
            speed limit is the active bound) or, with ``normalize=False``, per unit gradient
            [m^2/s^2] (default 1).
        far_field, far_time: weight and relative diffusion time of a long-range component,
            ``u = Phi (exp(-lam tau) + far_field exp(-lam far_time tau)) Phi^T M s`` (default
            ``far_time tau = 1 / lam_1``: the slowest non-constant mode decays by ``e``). The heat
            kernel's tail falls like ``exp(-d^2 / 4 tau)``; once the remaining source is several
            diffusion lengths away, the field at the agent sinks below the truncated series'
            ringing and spurious maxima can trap the agent. A small smooth long-time component
            (e.g. ``far_field=0.05``; like the long memory of the non-stationary HEDAC field of
            Eq. 3.1) keeps a slope towards the remaining target there and barely changes the
            field near it. Default 0: the heat kernel of Eq. 4.25 alone. Same cost either way.
        method: "incremental" (default), "naive" (full spectral step every step) or "numpy"
            (pure-numpy reference step).
        resync_tol: relative round-off allowed in the running coefficients before they are
            recomputed exactly (the source shrinks by orders of magnitude as it is covered, so
            the running sum's absolute round-off would otherwise dominate; recomputations are
            rare, about one per factor ``eps / resync_tol`` of decay).
        source: "exp" (default): ``s = q exp(-p)`` (Eq. 2.27), which saturates: once the target
            is covered the source underflows and the agent is left with the truncated series'
            ringing. "residual": the normalised residual ``s = q / Q - p / P`` [1/m^2]
            (``Q = sum(m q)``, ``P = sum(m p)``), which depends on the coverage only through its
            distribution and so never decays: for long runs (module docstring, "Sources").

    Example:
        >>> ctrl = SurfaceErgodicController(cloud, q, n_eigs=100)      # doctest: +SKIP
        >>> run = ctrl.run(500, metric_every=50)
        >>> ctrl.metric(), ctrl.orientation()
    """

    def __init__(self, cloud, target, *, basis=None, n_eigs: int = 200, beta: float | None = None,
                 n_neighbors: int = 32, footprint_radius: float | None = None, footprint_neighbors: int | None = None,
                 coverage_rate: float = 1.0,
                 dt: float = 0.1, max_speed: float | None = None, gain: float | None = None, damping: float = 1.0,
                 normalize: bool = True, far_field: float = 0.0, far_time: float | None = None,
                 max_offset: float | None = None, start=None, start_tolerance: float | None = None,
                 method: str = "incremental", resync_tol: float = 1e-12, source: str = "exp"):
        from ..diffusion.heat import diffusion_time
        from ..diffusion.spectral import SpectralBasis

        self.cloud = _as_cloud(cloud)
        N = self.cloud.n_points
        if method not in _METHODS:
            raise InputError(f"method must be one of {_METHODS}, got {method!r}")
        self.method = method
        self._mode = {"incremental": 0, "naive": 1, "numpy": -1}[method]
        q = validate_target(target, N)
        if basis is None:
            k = check_int(n_eigs, "n_eigs", minimum=2)
            if k > N - 2:
                raise InputError(
                    f"n_eigs={k} eigenpairs requested but a {N}-point cloud allows at most {N - 2}; "
                    "request fewer eigenpairs"
                )
            basis = SpectralBasis(self.cloud.laplacian(), k)
        elif basis.n != N:
            raise InputError(f"basis has {basis.n} points but the cloud has {N}; build the basis from this cloud")
        self.basis = basis
        h = float(self.cloud.h)
        lam_max = float(basis.eigenvalues[-1])
        if beta is None:
            if lam_max <= 0:
                raise InputError("the basis has no positive eigenvalue; give beta explicitly or more eigenpairs")
            beta = _AUTO_DECAY / (lam_max * h * h)
        self.beta = check_positive(beta, "beta")
        self.tau = diffusion_time(self.cloud, self.beta)
        self.truncation = float(np.exp(-lam_max * self.tau))
        if self.truncation > 1e-3:
            warnings.warn(
                f"beta={self.beta:.3g} is short for {basis.k} eigenpairs: the highest kept mode decays only to "
                f"exp(-lam_k tau)={self.truncation:.2g}, so the truncated field rings (spurious maxima trap the agent). "
                f"Use beta >= {_AUTO_DECAY / (lam_max * h * h):.3g} or more eigenpairs",
                HeatfieldsWarning,
                stacklevel=2,
            )
        self.footprint_radius = (
            math.sqrt(self.tau / 2.0) if footprint_radius is None else check_positive(footprint_radius, "footprint_radius")
        )
        if footprint_neighbors is None:
            footprint_neighbors = _count_within(self.cloud, 2.0 * self.footprint_radius)
        self.footprint_neighbors = check_int(footprint_neighbors, "footprint_neighbors", minimum=1, maximum=N)
        if start is None:
            start = target_start(self.cloud, q)
        self.agent = SurfaceAgent(self.cloud, start, n_neighbors=n_neighbors, dt=dt, max_speed=max_speed,
                                  damping=damping, max_offset=max_offset, start_tolerance=start_tolerance,
                                  search_neighbors=self.footprint_neighbors)
        self.h = self.agent.h
        self.coverage_rate = check_nonnegative(coverage_rate, "coverage_rate")
        self.normalize = bool(normalize)
        if gain is None:
            # terminal speed gain / damping = 2 max_speed: the speed limit is the active bound
            gain = 2.0 * max(self.agent.damping, 1e-12) * self.agent.max_speed if self.normalize else 1.0
        self.gain = check_positive(gain, "gain")
        self.resync_tol = check_positive(resync_tol, "resync_tol")
        if source not in _SOURCES:
            raise InputError(f"source must be one of {_SOURCES}, got {source!r}")
        self.source_kind = source
        if source == "residual" and self._mode == 0:
            self._mode = 2  # linear in p: incremental coverage coefficients (see _hedac_run)
        self._Phi = np.ascontiguousarray(basis.eigenvectors, dtype=np.float64)
        self.far_field = check_nonnegative(far_field, "far_field")
        lam = np.asarray(basis.eigenvalues)
        if far_time is None:
            pos = lam[lam > 1e-9 * lam_max]
            # the slowest non-constant mode decays by exp(-1): long range, but still shaped
            far_time = max(1.0, 1.0 / (float(pos[0]) * self.tau)) if pos.size else 1.0
        self.far_time = check_positive(far_time, "far_time")
        self._decay = np.ascontiguousarray(np.exp(-lam * self.tau) + self.far_field * np.exp(-lam * self.far_time * self.tau))
        self._mass = np.ascontiguousarray(basis.mass, dtype=np.float64)
        self._q = np.zeros(N)
        self._qbar = np.zeros(N)
        self._p = np.zeros(N)
        self._s = np.zeros(N)
        self._c = np.zeros(basis.k)
        self._tcoef = np.zeros(basis.k)
        self._acc = np.zeros(3)
        self.n_steps = 0
        self.set_target(q)

    # -------------------------------------------------------------- parameters
    @property
    def _fparams(self) -> np.ndarray:
        a = self.agent
        return np.array([self.footprint_radius**2, a.dt, self.gain, a.damping, a.max_speed, a.max_offset,
                         self.coverage_rate, 1.0 if self.normalize else 0.0,
                         self.resync_tol / np.finfo(float).eps, float(_SOURCES.index(self.source_kind)),
                         a.hole_factor],
                        dtype=np.float64)

    @property
    def dt(self) -> float:
        return self.agent.dt

    @property
    def time(self) -> float:
        """Elapsed control time ``n_steps * dt`` [s]."""
        return self.n_steps * self.agent.dt

    # -------------------------------------------------------------- replaceable inputs
    def set_target(self, target) -> None:
        """Replace the target ``q`` (vision update); the coverage is kept. ``O(N x n_eigs)``."""
        q = validate_target(target, self.cloud.n_points)
        self._q[:] = q / q.max()
        qm = self._q * self._mass
        self._qbar[:] = qm / float(np.sum(qm))
        self._tcoef[:] = self._Phi.T @ self._qbar
        self.resync()

    def set_coverage(self, coverage) -> None:
        """Replace the coverage ``p`` (e.g. measured by a camera). ``O(N x n_eigs)``."""
        p = as_finite_array(coverage, "coverage", shape=(self.cloud.n_points,))
        if np.any(p < 0):
            raise InputError(f"coverage must be >= 0, got min {p.min():.3g}")
        self._p[:] = p
        self.resync()

    def resync(self) -> None:
        """Recompute ``s = q exp(-p)`` and ``c = Phi^T M s`` exactly; for the residual source, the
        coverage coefficients ``c = Phi^T M p`` and the coverage mass."""
        if self.source_kind == "residual":
            pm = self._mass * self._p
            self._c[:] = self._Phi.T @ pm
            self._acc[0] = 0.0
            self._acc[1] = float(np.sum(pm))
            return
        self._s[:] = self._q * np.exp(-self._p)
        ms = self._mass * self._s
        self._c[:] = self._Phi.T @ ms
        self._acc[0] = 0.0
        self._acc[1] = float(np.sum(ms))

    @property
    def resync_count(self) -> int:
        """Automatic exact resynchronisations of the coefficients so far (round-off control)."""
        return int(self._acc[2])

    # -------------------------------------------------------------- read-outs
    @property
    def target(self) -> np.ndarray:
        """Current target ``q`` normalised to max 1 (N,)."""
        return self._q.copy()

    @property
    def coverage(self) -> np.ndarray:
        """Coverage ``p`` (N,) (Eq. 4.21)."""
        return self._p.copy()

    @property
    def source(self) -> np.ndarray:
        """Source (N,): ``q exp(-p)`` (Eq. 2.27) or the normalised residual ``q / Q - p / P``
        [1/m^2] (``source="residual"``)."""
        if self.source_kind == "residual":
            P = self._acc[1]
            return self._qbar / self._mass - (self._p / P if P > 0 else 0.0)
        return self._s.copy()

    @property
    def coefficients(self) -> np.ndarray:
        """Spectral coefficients ``Phi^T M s`` (n_eigs,) of the source, as maintained."""
        if self.source_kind == "residual":
            P = self._acc[1]
            return self._tcoef - (self._c / P if P > 0 else 0.0)
        return self._c.copy()

    def field(self, indices=None) -> np.ndarray:
        """Diffused field ``u = Phi (w * c)`` at ``indices`` (all points if None), with the
        spectral filter ``w = exp(-lam tau) + far_field exp(-lam far_time tau)``."""
        dc = self._decay * self.coefficients
        if indices is None:
            return self._Phi @ dc
        idx = self.cloud.check_indices(indices)
        return self._Phi[idx] @ dc

    def metric(self) -> float:
        """Normalised ergodicity (Eq. 3.14) of the current coverage against the current target,
        with the library's convention (probability masses with the point areas, see
        :func:`heatfields.ergodic.metrics.normalized_ergodicity`)."""
        return float(_metric(self._qbar, self._p, self._mass))

    @property
    def position(self) -> np.ndarray:
        return self.agent.position

    @property
    def velocity(self) -> np.ndarray:
        return self.agent.v.copy()

    @property
    def normal(self) -> np.ndarray:
        return self.agent.normal

    def orientation(self) -> np.ndarray:
        """Target frame ``R_world_tool``, z = surface normal (see :meth:`SurfaceAgent.orientation`)."""
        return self.agent.orientation()

    def reset(self, start=None, velocity=None, clear_coverage: bool = True) -> None:
        """Move the agent to ``start`` and (by default) clear the coverage."""
        self.agent.reset(start, velocity)
        if clear_coverage:
            self._p[:] = 0.0
            self.n_steps = 0
        self.resync()

    # -------------------------------------------------------------- stepping
    def step(self) -> np.ndarray:
        """One control step; returns the projected position (3,) [m] the command was computed at."""
        return self.run(1).positions[0]

    def run(self, n_steps: int, metric_every: int = 0, stall_window: int = 200,
            stall_fraction: float = 0.25) -> SurfaceRun:
        """Run ``n_steps`` control steps (one compiled loop for the numba methods).

        Args:
            n_steps: number of steps.
            metric_every: evaluate the ergodic metric every this many steps (0: never; each
                evaluation costs ``O(N)``).
            stall_window, stall_fraction: the run is marked ``stalled`` when the agent makes
                no progress over some ``stall_window`` consecutive steps of this run: a path
                below ``stall_fraction * max_speed * dt * stall_window`` or all positions
                within one footprint radius (see :func:`detect_stall`).
        """
        import time

        n = check_int(n_steps, "n_steps", minimum=0)
        me = check_int(metric_every, "metric_every", minimum=0)
        traj = np.zeros((n, 3))
        nrm = np.zeros((n, 3))
        grad = np.zeros((n, 3))
        nm = n // me if me else 0
        met = np.zeros(nm)
        t0 = time.perf_counter()
        guards = 0
        if self.method == "numpy":
            for i in range(n):
                guards += self._numpy_step(traj[i], nrm[i], grad[i])
                if me and (i + 1) % me == 0:
                    met[(i + 1) // me - 1] = self.metric()
        else:
            a = self.agent
            guards += int(_hedac_run(n, self._mode, a.x, a.v, a.K, self.footprint_neighbors, a._P,
                                     a._normals, a.index.cell_start, a.index.cell_points, a.index.origin,
                                     a.index.cell_size, a.index.dims, a.index.warm, self._Phi, self._decay,
                                     self._mass, self._q, self._p, self._s, self._c, self._tcoef, self._acc,
                                     self._fparams, me, 0,
                                     self._qbar, traj, nrm, grad, met, a._spacing))
        wall = time.perf_counter() - t0
        start_count = self.n_steps
        self.n_steps += n
        self.agent.guard_count += guards
        self.agent.locate(update=False)
        steps = start_count + me * np.arange(1, nm + 1) if nm else np.zeros(0, dtype=np.int64)
        i, ratio = detect_stall(traj, self.agent.max_speed * self.agent.dt, stall_window, stall_fraction,
                                self.footprint_radius)
        stalled = None if n <= stall_window else bool(i >= 0)
        return SurfaceRun(traj, nrm, grad, met, steps, guards, wall, stalled,
                          start_count + i if i >= 0 else -1, ratio)

    # -------------------------------------------------------------- numpy reference
    def _numpy_step(self, traj_row, nrm_row, grad_row) -> int:
        """Pure-numpy twin of one compiled step with a full spectral diffusion."""
        a = self.agent
        P = a._P
        d, idx = a.cloud.tree.query(a.x[None, :], k=a.K_search)
        idx = np.asarray(idx).reshape(-1)
        kg = idx[: a.K]
        xr, n = fit_tangent_plane(P[kg], reference_normal=a._normals[kg].sum(axis=0))
        x_par = a.x - np.dot(a.x - xr, n) * n
        t1, t2 = _tangent_basis_np(n)
        x_par, u = open_boundary_guard(x_par, P[kg], np.stack([t1, t2], axis=1))
        guarded = int(u is not None)
        if guarded and float(np.dot(a.v, u)) > 0:
            a.v -= 2.0 * float(np.dot(a.v, u)) * u
        d2 = np.sum((P[idx] - x_par) ** 2, axis=1)
        j = int(np.argmin(d2))
        bound = a.hole_factor * float(np.mean(a._spacing[kg])) if a.hole_factor > 0 else np.inf
        if a.max_offset > 0:
            bound = min(bound, a.max_offset)
        if d2[j] > bound**2:
            dist = math.sqrt(d2[j])
            u = (x_par - P[idx[j]]) / dist
            x_par = P[idx[j]] + (x_par - P[idx[j]]) * (bound / dist)
            vu = float(np.dot(a.v, u))
            if vu > 0:
                a.v -= 2.0 * vu * u
            d2 = np.sum((P[idx] - x_par) ** 2, axis=1)
            guarded = 1
        kf = self.footprint_neighbors
        self._p[idx[:kf]] += self.coverage_rate * np.exp(-d2[:kf] / self.footprint_radius**2)
        if self.source_kind == "residual":
            self.resync()  # c = Phi^T M p, P = sum(m p)
        else:
            self._s[:] = self._q * np.exp(-self._p)
            self._c[:] = self.basis.project(self._s)
        u_all = self.basis.reconstruct(self._decay * self.coefficients)
        dv = P[kg] - x_par
        xi = np.stack([dv @ t1, dv @ t2], axis=1)
        g2 = polynomial_gradient(xi, u_all[kg])
        g = g2[0] * t1 + g2[1] * t2
        traj_row[:] = x_par
        nrm_row[:] = n
        grad_row[:] = g
        if guarded:
            _wall_command(g, a.v, u)
        if self.normalize and np.linalg.norm(g) > 0:
            g = g / np.linalg.norm(g)
        v = a.v + a.dt * (self.gain * g - a.damping * a.v)
        v -= np.dot(v, n) * n
        sp = np.linalg.norm(v)
        if sp > a.max_speed:
            v *= a.max_speed / sp
        a.v[:] = v
        a.x[:] = x_par + a.dt * v
        return guarded
