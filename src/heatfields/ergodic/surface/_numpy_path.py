"""Pure-numpy reference of the surface ergodic step (k-d tree, ``lstsq``, full diffusion).

The public helpers (footprint, tangent plane, tangent coordinates, polynomial gradient) are
the documented equations of Sec. 4.3; :func:`numpy_step` chains them into one control step of
:class:`~heatfields.ergodic.surface.SurfaceErgodicController` (``method="numpy"``), the twin the
compiled kernel (:mod:`._kernels`) is tested against.
"""

from __future__ import annotations

import math

import numpy as np

from ..._validation import as_finite_array, as_points
from ...errors import GeometryError, InputError
from ._kernels import _INTERIOR, _wall_command

__all__ = ["fit_tangent_plane", "tangent_coordinates", "polynomial_gradient", "largest_angular_gap",
           "open_boundary_guard", "numpy_step"]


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


def numpy_step(ctrl, traj_row, nrm_row, grad_row) -> int:
    """Pure-numpy twin of one compiled step of ``ctrl`` (a SurfaceErgodicController) with a full
    spectral diffusion; fills the record rows and returns 1 if a boundary guard acted."""
    a = ctrl.agent
    P = a._P
    d, idx = a.cloud.tree.query(a.x[None, :], k=a.K_search)
    idx = np.asarray(idx).reshape(-1)
    kg = idx[: a.K]
    xr, n = fit_tangent_plane(P[kg], reference_normal=a._normals[kg].sum(axis=0))
    x_par = a.x - np.dot(a.x - xr, n) * n
    t1, t2 = _tangent_basis_np(n)
    x_par, out = open_boundary_guard(x_par, P[kg], np.stack([t1, t2], axis=1))
    guarded = 0
    u = np.zeros(3)
    if out is not None:
        guarded, u = 1, out
        if float(np.dot(a.v, u)) > 0:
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
    kf = ctrl.footprint_neighbors
    ctrl._p[idx[:kf]] += ctrl.coverage_rate * np.exp(-d2[:kf] / (2.0 * ctrl.footprint_sigma**2))
    if ctrl.source_kind == "residual":
        ctrl.resync()  # c = Phi^T M p, P = sum(m p)
    else:
        ctrl._s[:] = ctrl._q * np.exp(-ctrl._p)
        ctrl._c[:] = ctrl.basis.project(ctrl._s)
    u_all = ctrl.basis.reconstruct(ctrl._decay * ctrl.coefficients)
    dv = P[kg] - x_par
    xi = np.stack([dv @ t1, dv @ t2], axis=1)
    g2 = polynomial_gradient(xi, u_all[kg])
    g = g2[0] * t1 + g2[1] * t2
    traj_row[:] = x_par
    nrm_row[:] = n
    grad_row[:] = g
    if guarded:
        _wall_command(g, a.v, u)
    if ctrl.normalize and np.linalg.norm(g) > 0:
        g = g / np.linalg.norm(g)
    v = a.v + a.dt * (ctrl.gain * g - a.damping * a.v)
    v -= np.dot(v, n) * n
    sp = np.linalg.norm(v)
    if sp > a.max_speed:
        v *= a.max_speed / sp
    a.v[:] = v
    a.x[:] = x_par + a.dt * v
    return guarded
