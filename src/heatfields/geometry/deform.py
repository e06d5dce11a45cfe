"""Smooth shape deformations (Sec. 6.3.2, Eq. 6.8-6.9): anisotropic scaling, quadratic bending,
twist; composable, applied to points and normals.

A :class:`Deformation` is a smooth map ``f: R^3 -> R^3`` with Jacobian ``J = df/dp``. Points map
as ``p' = f(p)``; normals, which are covectors, map by the inverse transpose,
``n' = J^{-T} n / |J^{-T} n|`` (so a normal stays orthogonal to every deformed tangent
``J t``). Deformations compose with :meth:`Deformation.then` (or :class:`Compose`) and act on
raw arrays, :class:`~heatfields.PointCloud` (incl. :class:`~heatfields.geometry.shapes.ShapeCloud`,
whose landmarks move with the points) and :class:`~heatfields.geometry.Mesh` objects.

Coordinates are taken relative to ``center`` (default the origin, where the procedural
shapes are centred), in metres; bending curvatures are in 1/m and twist rates in rad/m,
as in the thesis (``c_j ~ U(-3, 3)``, ``alpha_j ~ U(-3, 3)`` on a ~0.1 m pear).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_points, as_rng
from ..errors import InputError
from .mesh import Mesh
from .pointcloud import PointCloud

__all__ = ["Deformation", "Scale", "Bend", "Twist", "Compose", "random_deformation", "transform_normals"]

_AXES = {"x": 0, "y": 1, "z": 2, 0: 0, 1: 1, 2: 2}


def _axis(a) -> int:
    if isinstance(a, (bool, np.bool_)) or a not in _AXES:
        raise InputError(f"axis must be 'x', 'y', 'z' or 0, 1, 2, got {a!r}")
    return _AXES[a]


def _center(c) -> np.ndarray:
    return np.zeros(3) if c is None else as_finite_array(c, "center", shape=(3,))


def transform_normals(J: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Unit ``J^{-T} n`` for Jacobians ``J`` ``(N, 3, 3)`` and normals ``(N, 3)``.

    Uses the cofactor matrix ``cof(J) = det(J) J^{-T}`` (columns ``j1 x j2, j2 x j0, j0 x j1``
    for the columns ``j_k`` of ``J``) times ``sign(det J)``, which avoids an inverse and keeps
    the normal on the same side for orientation-preserving maps."""
    j0, j1, j2 = J[:, :, 0], J[:, :, 1], J[:, :, 2]
    cof = np.stack([np.cross(j1, j2), np.cross(j2, j0), np.cross(j0, j1)], axis=2)  # columns
    det = np.einsum("ij,ij->i", j0, np.cross(j1, j2))
    out = np.einsum("nij,nj->ni", cof, normals) * np.sign(det)[:, None]
    ln = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(ln > 0, ln, 1.0)


class Deformation:
    """Base class: subclasses implement :meth:`map` and :meth:`jacobian`."""

    def map(self, points: np.ndarray) -> np.ndarray:
        """Deformed positions ``(N, 3)`` [m] of ``points`` ``(N, 3)``."""
        raise NotImplementedError

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        """``(N, 3, 3)`` Jacobian ``df/dp`` at ``points`` (rows: output, columns: input)."""
        raise NotImplementedError

    def apply(self, points, normals=None) -> tuple[np.ndarray, np.ndarray | None]:
        """``(points', normals')`` with ``normals' = J^{-T} n`` renormalised (None if not given)."""
        P = as_points(points, "points")
        nrm = None
        if normals is not None:
            N = as_finite_array(normals, "normals", shape=P.shape)
            nrm = self._apply_normals(P, N)
        return self.map(P), nrm

    def _apply_normals(self, P, N):
        return transform_normals(self.jacobian(P), N)

    def then(self, other: Deformation) -> Compose:
        """``other`` applied after ``self``."""
        return Compose([self, other])

    def __call__(self, geom):
        """Deform a ``PointCloud`` / ``ShapeCloud`` / ``Mesh`` (returns a new object of the same
        kind) or an ``(N, 3)`` array (returns the deformed array).

        Clouds keep colours, target and ``k``; their normals are transformed when they are known
        (given or already computed), otherwise left to be re-estimated. A ``ShapeCloud``'s
        landmarks are deformed too. A mesh gets new vertices and recomputes its normals."""
        from .shapes.cloud import ShapeCloud, _known_normals, _rebuild_like

        if isinstance(geom, Mesh):
            V = self.map(np.asarray(geom.vertices))
            det = np.linalg.det(self.jacobian(np.asarray(geom.vertices)))
            return Mesh(V, geom.faces, colors=geom.colors, orient=bool(np.any(det <= 0)), name=geom.name)
        if isinstance(geom, PointCloud):
            P = np.asarray(geom.points)
            known = _known_normals(geom)
            N = None if known is None else self._apply_normals(P, known)
            lm = None
            if isinstance(geom, ShapeCloud):
                lm = {k: self.map(v) for k, v in geom.landmarks.items()}
            return _rebuild_like(geom, self.map(P), normals=N, colors=geom.colors, landmarks=lm)
        return self.map(as_points(geom, "points"))


class Scale(Deformation):
    """Anisotropic scaling about ``center``: ``p' = c + diag(s) (p - c)``.

    Args:
        factors: ``(3,)`` scale factors ``(s_x, s_y, s_z)`` (non-zero; negative mirrors), or a scalar.
        center: ``(3,)`` fixed point [m] (default origin).
    """

    def __init__(self, factors, center=None):
        s = np.broadcast_to(as_finite_array(factors, "factors"), (3,)).astype(np.float64)
        if np.any(s == 0):
            raise InputError(f"scale factors must be non-zero, got {s.tolist()}")
        self.factors = s
        self.center = _center(center)

    def map(self, points):
        return self.center + (np.asarray(points) - self.center) * self.factors

    def jacobian(self, points):
        n = np.asarray(points).shape[0]
        return np.broadcast_to(np.diag(self.factors), (n, 3, 3)).copy()

    def __repr__(self):
        return f"Scale({self.factors.tolist()})"


class Bend(Deformation):
    """Quadratic bending about axis ``j`` (Eq. 6.8): ``p_i <- p_i + c (p_j - o_j)^2`` for both
    axes ``i != j``, ``p_j`` unchanged (coordinates relative to ``center`` ``o``).

    Args:
        axis: "x", "y", "z" (or 0, 1, 2), the axis ``j`` along which the displacement grows.
        curvature: ``c`` [1/m].
        center: ``(3,)`` [m] (default origin).
    """

    def __init__(self, axis, curvature: float, center=None):
        self.axis = _axis(axis)
        self.curvature = float(as_finite_array(curvature, "curvature", shape=()))
        self.center = _center(center)

    def map(self, points):
        P = np.array(points, dtype=np.float64, copy=True)
        j = self.axis
        d = P[:, j] - self.center[j]
        for i in range(3):
            if i != j:
                P[:, i] += self.curvature * d * d
        return P

    def jacobian(self, points):
        P = np.asarray(points)
        j = self.axis
        d = P[:, j] - self.center[j]
        J = np.broadcast_to(np.eye(3), (P.shape[0], 3, 3)).copy()
        for i in range(3):
            if i != j:
                J[:, i, j] = 2.0 * self.curvature * d
        return J

    def __repr__(self):
        return f"Bend(axis={'xyz'[self.axis]!r}, curvature={self.curvature:g})"


def _axis_generator(j: int) -> np.ndarray:
    e = np.zeros(3)
    e[j] = 1.0
    return np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])


class Twist(Deformation):
    """Twist about axis ``j`` (Eq. 6.9): rotate each point about the axis through ``center``
    by ``theta = alpha d_j``, ``d_j`` its coordinate along the axis.

    ``p' = o + R_j(alpha d) (p - o)``; Jacobian ``R + alpha (K R (p - o)) e_j^T`` with ``K``
    the cross-product matrix of ``e_j`` (``dR/dtheta = K R``). Volume-preserving (det 1).

    Args:
        axis: "x", "y", "z" (or 0, 1, 2).
        rate: ``alpha`` [rad/m].
        center: ``(3,)`` [m] (default origin).
    """

    def __init__(self, axis, rate: float, center=None):
        self.axis = _axis(axis)
        self.rate = float(as_finite_array(rate, "rate", shape=()))
        self.center = _center(center)
        self._K = _axis_generator(self.axis)

    def _R(self, points):
        q = np.asarray(points) - self.center
        th = self.rate * q[:, self.axis]
        K = self._K
        s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
        R = np.eye(3) + s * K + (1.0 - c) * (K @ K)
        return R, q

    def map(self, points):
        R, q = self._R(points)
        return self.center + np.einsum("nij,nj->ni", R, q)

    def jacobian(self, points):
        R, q = self._R(points)
        Rq = np.einsum("nij,nj->ni", R, q)
        J = R.copy()
        J[:, :, self.axis] += self.rate * (Rq @ self._K.T)
        return J

    def __repr__(self):
        return f"Twist(axis={'xyz'[self.axis]!r}, rate={self.rate:g})"


class Compose(Deformation):
    """Deformations applied in order: ``f = f_n o ... o f_1`` for ``steps = [f_1, ..., f_n]``;
    ``J = J_n(p_{n-1}) ... J_1(p_0)``."""

    def __init__(self, steps):
        flat = []
        for s in steps:
            if not isinstance(s, Deformation):
                raise InputError(f"Compose takes Deformation objects, got {type(s).__name__}")
            flat.extend(s.steps if isinstance(s, Compose) else [s])
        self.steps = flat

    def map(self, points):
        P = np.asarray(points, dtype=np.float64)
        for s in self.steps:
            P = s.map(P)
        return P

    def jacobian(self, points):
        P = np.asarray(points, dtype=np.float64)
        J = np.broadcast_to(np.eye(3), (P.shape[0], 3, 3)).copy()
        for s in self.steps:
            J = s.jacobian(P) @ J
            P = s.map(P)
        return J

    def _apply_normals(self, P, N):
        for s in self.steps:
            N = s._apply_normals(P, N)
            P = s.map(P)
        return N

    def then(self, other):
        return Compose([*self.steps, other])

    def __repr__(self):
        return "Compose([" + ", ".join(repr(s) for s in self.steps) + "])"


def random_deformation(
    rng=None,
    *,
    scale=(0.6, 1.4),
    bend=(-3.0, 3.0),
    twist=(-3.0, 3.0),
    center=None,
) -> Compose:
    """A random deformation as used for the 50 deformed pears (Sec. 6.3.2).

    Independent scale factors ``s_x, s_y, s_z ~ U(scale)``; then quadratic bending about x, y
    and z with ``c_j ~ U(bend)`` [1/m] (Eq. 6.8); then twists about x, y and z with
    ``alpha_j ~ U(twist)`` [rad/m] (Eq. 6.9). Pass ``None`` for a stage to skip it.

    Args:
        rng: ``numpy.random.Generator`` or seed.
        center: ``(3,)`` [m] the coordinate origin of all stages (default origin).

    Returns a :class:`Compose` of 7 steps (``Scale``, 3 ``Bend``, 3 ``Twist``).
    """
    g = as_rng(rng)
    c = _center(center)
    steps: list[Deformation] = []

    def rng_range(r, name):
        lo, hi = (float(v) for v in r)
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
            raise InputError(f"{name} must be a (low, high) range with low <= high, got {r!r}")
        return lo, hi

    if scale is not None:
        lo, hi = rng_range(scale, "scale")
        steps.append(Scale(g.uniform(lo, hi, size=3), center=c))
    if bend is not None:
        lo, hi = rng_range(bend, "bend")
        steps += [Bend(j, g.uniform(lo, hi), center=c) for j in range(3)]
    if twist is not None:
        lo, hi = rng_range(twist, "twist")
        steps += [Twist(j, g.uniform(lo, hi), center=c) for j in range(3)]
    return Compose(steps)
