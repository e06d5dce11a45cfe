"""A numpy transcription of the authors' tactile-coverage notebook loop, for the ``notebook``
benchmark record (a same-run baseline; not part of the library's API).

What it transcribes (the algorithm, written anew; ``../shared/SPEC.md`` lists its defects,
which are kept here on purpose because the record measures *that* loop):

* the cloud is voxel-down-sampled (3 mm voxels, the grid's origin half a voxel below the
  minimum corner, one centroid per voxel: 6,228 points on ``plate_shapes.ply``); the target
  is the voxels whose mean red channel is 1 (fully red), normalised to a density ``g``;
* diffusion time ``dt = 100 h^2``, ``h`` the mean distance to the 3 nearest neighbours;
  ``u <- Phi (exp(-lam dt) * Phi^T M u)`` once per step, then ``u += s`` with the source
  ``s = max(g - c / sum(c), 0)^2`` normalised to sum 1 (a non-stationary accumulation, not
  the thesis's one-shot ``q exp(-p)``);
* neighbours: every point within ``r = 7.5 mm`` (at most 500), else the 20 nearest. The
  coverage adds ``exp(-d2^2 / r)`` with ``d2`` the *squared* distance (the search returns
  squared distances and the loop squares them again: a flat disk of radius ``r``);
* gradient: a least-squares plane ``z = a x + b y + c`` through the 20 nearest neighbours,
  tangents ``(-b, a, 0)`` and ``n x t1``; the agent and neighbours projected on the plane;
  a weighted cubic fit in ``(u, v, 1)`` (20 monomials, minimum-norm solve) with weights
  ``exp(-|xi|^2 / max|xi|)`` (max of the distance, not of its square: all weights about 1);
  its gradient evaluated at the *nearest neighbour* (not at the agent), with the
  v-derivative missing the ``u^2 v``/``u v^2``/``u v`` terms' correct coefficients, then
  normalised to a unit vector;
* agent: the projected position, then a second-order update with unit time step,
  ``a = clip(unit, 6 mm)``, ``x += v + a / 2``, ``v = clip(v + a, 3 mm)``: up to 6 mm per step
  against the 3 mm speed limit.

``eps_l2`` (:func:`eps_l2`) is the notebook's coverage residual with the coverage normalised
to a distribution: ``|max(g - c / sum c, 0)|_2 / |g|_2``.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["notebook_cloud", "NotebookLoop", "eps_l2", "disk_coverage", "poly_gradient", "cubic_features",
           "path_length"]

VOXEL = 0.003  # [m]
RADIUS = 2.5 * VOXEL  # [m], the agent radius of the notebook (cup and bunny setting, used for the plate)
MAX_NEIGHBOURS = 500
MIN_NEIGHBOURS = 20
DIFFUSION_ALPHA = 100.0


def notebook_cloud(path):
    """``(points (N, 3) [m], goal (N,) 0/1)``: the notebook's voxel down-sampling of a scan."""
    from ..geometry import load

    pc = load(path)
    P = np.asarray(pc.points, dtype=float)
    red = np.asarray(pc.colors, dtype=float)[:, 0] if pc.colors is not None else np.zeros(len(P))
    if red.max() > 1.0:
        red = red / 255.0
    origin = P.min(axis=0) - 0.5 * VOXEL
    key = np.floor((P - origin) / VOXEL).astype(np.int64)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    C = np.zeros((cnt.size, 3))
    np.add.at(C, inv, P)
    C /= cnt[:, None]
    r = np.zeros(cnt.size)
    np.add.at(r, inv, red)
    r /= cnt
    goal = np.where(r < 1.0 - 1e-9, 0.0, 1.0)
    return C, goal


def eps_l2(goal, coverage) -> float:
    """Normalised-coverage residual ``|max(g - c / sum c, 0)|_2 / |g|_2`` (``g`` normalised)."""
    g = np.asarray(goal, dtype=float)
    g = g / g.sum()
    c = np.asarray(coverage, dtype=float)
    c = c / c.sum() if c.sum() > 0 else c
    return float(np.linalg.norm(np.maximum(g - c, 0.0)) / np.linalg.norm(g))


def disk_coverage(tree, n_points: int, positions, path_length: float, spacing: float = 0.5 * VOXEL,
                  radius: float = RADIUS) -> np.ndarray:
    """Coverage of a trajectory up to ``path_length`` [m]: positions resampled every
    ``spacing`` [m] of arc length, each adding 1 to every point within ``radius`` (the
    notebook's footprint, a flat disk). The common footprint for comparing methods whose step
    lengths differ."""
    X = np.asarray(positions, dtype=float)
    seg = np.linalg.norm(np.diff(X, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = min(float(path_length), float(s[-1]))
    at = np.arange(0.0, L + 1e-12, spacing)
    Q = np.column_stack([np.interp(at, s, X[:, k]) for k in range(3)])
    cov = np.zeros(n_points)
    for ids in tree.query_ball_point(Q, radius):
        cov[ids] += 1.0
    return cov


def cubic_features(u, v) -> np.ndarray:
    """``(n, 20)``: the monomials of ``(u, v, 1)`` up to degree 3 in graded lexicographic order
    (the constant appears in several columns, so the normal matrix is singular)."""
    w = np.ones_like(u)
    z = (u, v, w)
    cols = [w]
    cols += [z[i] for i in range(3)]
    cols += [z[i] * z[j] for i in range(3) for j in range(i, 3)]
    cols += [z[i] * z[j] * z[k] for i in range(3) for j in range(i, 3) for k in range(j, 3)]
    return np.column_stack(cols)


def poly_gradient(uv, values) -> tuple[float, float]:
    """The notebook's weighted cubic fit and its gradient ``(d/du, d/dv)`` at ``uv[0]`` (the
    nearest neighbour): weights ``exp(-|xi|^2 / max|xi|)``, minimum-norm solve, and the
    v-derivative as the notebook writes it (``2 c_uuv u v`` where ``c_uuv u^2`` is right, and
    no ``c_uvv`` / ``c_uv1`` terms), so it is exact only for fields without ``u^2 v``,
    ``u v^2`` and ``u v`` terms."""
    dist = np.linalg.norm(uv, axis=1)
    w = np.exp(-(1.0 / dist.max()) * dist**2)
    X = cubic_features(uv[:, 0], uv[:, 1])
    XtW = X.T * w[None, :]
    c = np.linalg.pinv(XtW @ X) @ (XtW @ np.asarray(values, dtype=float))
    x0, x1, x2 = uv[0, 0], uv[0, 1], 1.0
    gu = (c[1] + 2 * c[4] * x0 + c[5] * x1 + c[6] * x2 + 3 * c[10] * x0**2 + 2 * c[11] * x0 * x1
          + 2 * c[12] * x0 * x2 + c[13] * x1**2 + c[14] * x1 * x2 + c[15] * x2**2)
    gv = (c[2] + c[5] * x0 + 2 * c[7] * x1 + c[8] * x2 + 2 * c[11] * x0 * x1 + 3 * c[16] * x1**2
          + 2 * c[17] * x1 * x2 + c[18] * x2**2)
    return float(gu), float(gv)


def path_length(positions) -> float:
    X = np.asarray(positions, dtype=float)
    return float(np.linalg.norm(np.diff(X, axis=0), axis=1).sum())


class NotebookLoop:
    """The notebook's loop on ``points`` with ``goal``, the basis ``(evals, Phi, mass)``."""

    def __init__(self, points, goal, evals, Phi, mass):
        from scipy.spatial import cKDTree

        self.P = np.asarray(points, dtype=float)
        self.tree = cKDTree(self.P)
        g = np.asarray(goal, dtype=float)
        self.goal = g / (g.sum() + 1e-12)
        d, _ = self.tree.query(self.P, k=4)
        self.h = float(d[:, 1:].mean())
        self.dt = DIFFUSION_ALPHA * self.h**2
        self.exp = np.exp(-np.asarray(evals) * self.dt)
        self.Phi = np.ascontiguousarray(Phi)
        self.PhiT_M = np.ascontiguousarray((np.asarray(Phi) * np.asarray(mass)[:, None]).T)

    def _neighbours(self, x):
        ids = self.tree.query_ball_point(x, RADIUS)
        if len(ids) > MIN_NEIGHBOURS:
            ids = np.asarray(ids)
            d2 = np.sum((self.P[ids] - x) ** 2, axis=1)
            o = np.argsort(d2, kind="stable")[:MAX_NEIGHBOURS]
            return ids[o], d2[o]
        d, ids = self.tree.query(x, k=MIN_NEIGHBOURS)
        return np.asarray(ids), np.asarray(d) ** 2

    def _tangent_plane(self, x, nb):
        """Projected agent, neighbours' tangent coordinates ``(K, 2)`` and the tangents."""
        A = np.column_stack([nb[:, 0], nb[:, 1], np.ones(len(nb))])
        coef = np.linalg.lstsq(A, nb[:, 2], rcond=None)[0]
        n = np.array([coef[0], coef[1], -1.0])
        t1 = np.array([-coef[1], coef[0], 0.0])
        if not np.any(t1):
            t1 = np.array([1.0, 0.0, 0.0])
        t2 = np.cross(n, t1)
        t1 /= np.linalg.norm(t1)
        t2 /= np.linalg.norm(t2)
        n /= np.linalg.norm(n)
        p0 = np.array([0.0, 0.0, coef[2]])
        xp = x - np.dot(x - p0, n) * n
        nbp = nb - ((nb - p0) @ n)[:, None] * n[None, :]
        uv = np.column_stack([(nbp - xp) @ t1, (nbp - xp) @ t2])
        return xp, uv, t1, t2

    def run(self, start, n_steps: int = 500):
        """``(positions (n_steps, 3), coverage (N,), wall seconds)`` from ``start`` ``(3,)``."""
        x = np.array(start, dtype=float)
        v = np.zeros(3)
        vmax, amax = VOXEL, 2.0 * VOXEL
        cov = np.zeros(len(self.P))
        u = self.goal.copy()
        traj = np.zeros((n_steps, 3))
        t0 = time.perf_counter()
        for t in range(n_steps):
            ids, d2 = self._neighbours(x)
            cov[ids] += np.exp(-(1.0 / RADIUS) * d2**2)
            ids = ids[:MIN_NEIGHBOURS]
            cd = cov / (cov.sum() + 1e-12)
            s = np.maximum(self.goal - cd, 0.0) ** 2
            s /= s.sum() + 1e-12
            u = self.Phi @ (self.exp * (self.PhiT_M @ u))
            u += s
            xp, uv, t1, t2 = self._tangent_plane(x, self.P[ids])
            gu, gv = poly_gradient(uv, u[ids])
            g = gu * t1 + gv * t2
            ng = float(np.linalg.norm(g))
            g = g / ng if ng > 0 else g
            x = xp
            a = g if np.linalg.norm(g) <= amax else amax * g / np.linalg.norm(g)
            x = x + v + 0.5 * a
            traj[t] = x
            v = v + a
            sv = float(np.linalg.norm(v))
            if sv > vmax:
                v = vmax * v / sv
        return traj, cov, time.perf_counter() - t0
