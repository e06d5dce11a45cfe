"""Analytic geometric primitives: :class:`Plane`, :class:`Sphere`, :class:`Line` (a segment),
:class:`Capsule` and :class:`Box`.

Every primitive answers batched queries on points ``x`` of shape ``(Q, 3)`` [m] (a single
``(3,)`` point is promoted to ``(1, 3)``):

* ``closest_point(x) -> (points (Q, 3), dist (Q,))``: the closest surface point and the
  unsigned distance ``|x - points|`` [m] (the same contract as
  :meth:`heatfields.geometry.pointcloud.PointCloud.closest_point`).
* ``signed_distance(x) -> (Q,)`` [m]: negative inside a solid (Sphere, Capsule, Box), negative
  behind a Plane (opposite its normal); a Line has no inside, its signed distance is the
  (non-negative) distance.
* ``distance(x) -> (Q,)``: ``|signed_distance(x)|``.
* ``normal(x) -> (Q, 3)``: the unit outward normal at the closest point, i.e. the gradient of
  the signed distance (for points off the surface it is ``(x - closest) / |x - closest|`` up to
  the sign of the side; on the surface it is the face normal). For a Line it is the radial
  direction from the segment to ``x``.
* ``frame_at(x) -> (Q, 3, 3)``: an analytic surface frame at the closest point, columns
  (local x, local y, local z) in world coordinates, right-handed (``world = R @ local``), with
  **z = normal(x)**. The local x axis is the tangent projection of the primitive's *primary
  axis* ``a``::

      x = normalize(a - (a . z) z),    y = z cross x

  and, where ``a`` is (numerically) parallel to the normal (a pole), the projection of the
  *secondary axis* ``b`` (perpendicular to ``a``) is used instead:

  ========  =================================  ==========================================
  shape     primary axis a                     secondary axis b (used at the poles)
  ========  =================================  ==========================================
  Plane     ``x_axis`` (default: the world      --- (the frame is constant)
            axis least aligned with n)
  Sphere    ``axis`` (default +z): x points     the world axis least aligned with ``axis``
            along meridians towards the pole    (projected perpendicular to it)
            ``center + radius * axis``
  Line      the segment direction               --- (always perpendicular to the radial z)
            ``(end - start) / |end - start|``
  Capsule   the segment direction: x runs       as for the Sphere, w.r.t. the segment
            along the cylinder, on the caps     direction
            along meridians towards +axis
  Box       the box's local z axis              the box's local x axis (top/bottom faces)
            (side faces: x = local z)
  ========  =================================  ==========================================

  The frame is smooth wherever the normal is, except at the poles of the primary axis, where
  any tangent field on a sphere-like surface must be singular (hairy-ball theorem).

Degenerate queries (the centre of a Sphere, a point on the axis of a Line or Capsule) have
no unique closest point; they get a documented deterministic choice (``axis`` for the Sphere,
the secondary axis for Line and Capsule) instead of NaN.

Primitives are immutable value objects; their parameters are stored as read-only arrays.
``bounded`` says whether the primitive fits in a ball (all but :class:`Plane`) and
``bounding_sphere()`` gives one. These are the analytic boundaries that
:class:`heatfields.wos.Scene` accepts beside point clouds and meshes (thesis Sec. 6.2.3).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_points, as_rng, check_int, check_nonnegative, check_positive
from ..errors import GeometryError, InputError

__all__ = ["Primitive", "Plane", "Sphere", "Line", "Capsule", "Box"]

# numba-kernel type codes (see heatfields.wos._kernels.prim_distance)
_CODE_SPHERE = 0
_CODE_PLANE = 1
_CODE_LINE = 2
_CODE_CAPSULE = 3
_CODE_BOX = 4

_POLE_TOL = 1e-6  # |tangent projection of the primary axis| below this switches to the secondary axis


def _unit(v, name: str) -> np.ndarray:
    a = as_finite_array(v, name, shape=(3,))
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise InputError(f"{name} must be a non-zero 3-vector, got {a.tolist()}")
    return a / n


def _perpendicular(a: np.ndarray) -> np.ndarray:
    """A fixed unit vector perpendicular to the unit vector ``a``: the world axis least
    aligned with ``a``, projected (the convention of ``tangent_frames_from_normals``)."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(a)))] = 1.0
    p = e - (e @ a) * a
    return p / np.linalg.norm(p)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _frames_from_normals(z: np.ndarray, a: np.ndarray, b: np.ndarray | None) -> np.ndarray:
    """Frames ``(Q, 3, 3)`` with columns (x, y, z): x = tangent projection of ``a`` (of ``b``
    where ``a`` is within ``_POLE_TOL`` of the normal), y = z cross x."""
    x = a[None, :] - (z @ a)[:, None] * z
    nx = np.linalg.norm(x, axis=1)
    pole = nx < _POLE_TOL
    if np.any(pole):
        if b is None:  # cannot happen for the shapes that pass b=None (x is always tangent)
            raise GeometryError("internal: a frame's primary axis is parallel to the normal")
        zb = z[pole]
        x[pole] = b[None, :] - (zb @ b)[:, None] * zb
        nx[pole] = np.linalg.norm(x[pole], axis=1)
    x = x / nx[:, None]
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


class Primitive:
    """Base class of the analytic shapes; see the module docstring for the query contract."""

    bounded: bool = True
    _code: int = -1

    # -- subclasses implement _closest_signed(x) -> (closest (Q,3), signed distance (Q,), normal (Q,3))
    def _closest_signed(self, x: np.ndarray):  # pragma: no cover - abstract
        raise NotImplementedError

    def _axes(self) -> tuple[np.ndarray, np.ndarray | None]:  # pragma: no cover - abstract
        raise NotImplementedError

    def closest_point(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points ``(Q, 3)`` [m] and unsigned distances ``(Q,)`` [m]."""
        q = as_points(x, "query points")
        cp, sd, _ = self._closest_signed(q)
        return cp, np.abs(sd)

    def signed_distance(self, x) -> np.ndarray:
        """Signed distance ``(Q,)`` [m]: < 0 inside a solid / behind a plane (see module doc)."""
        q = as_points(x, "query points")
        return self._closest_signed(q)[1]

    def distance(self, x) -> np.ndarray:
        """Unsigned distance to the surface ``(Q,)`` [m]."""
        return np.abs(self.signed_distance(x))

    def normal(self, x) -> np.ndarray:
        """Unit outward normal ``(Q, 3)`` at the closest point (gradient of the signed distance)."""
        q = as_points(x, "query points")
        return self._closest_signed(q)[2]

    def frame_at(self, x) -> np.ndarray:
        """Surface frames ``(Q, 3, 3)`` at the closest points of ``x``: columns (x, y, z) with
        z = :meth:`normal` and x the tangent projection of the primary axis (module doc)."""
        q = as_points(x, "query points")
        z = self._closest_signed(q)[2]
        a, b = self._axes()
        return _frames_from_normals(z, a, b)

    def contains(self, x) -> np.ndarray:
        """``(Q,)`` bool: strictly inside the solid (signed distance < 0)."""
        return self.signed_distance(x) < 0

    def bounding_sphere(self) -> tuple[np.ndarray, float]:  # pragma: no cover - abstract
        """``(center (3,), radius)`` of a ball containing the primitive [m]."""
        raise NotImplementedError

    def _numba_params(self) -> np.ndarray:  # pragma: no cover - abstract
        """Parameters for the compiled distance function, a ``(16,)`` float64 row."""
        raise NotImplementedError


class Sphere(Primitive):
    """Sphere of ``radius`` [m] about ``center`` (3,) [m]; signed distance ``|x - c| - R``.

    ``axis`` (3,) (default +z) orients :meth:`frame_at`: local x points along the meridians
    towards the pole ``c + R axis``. The closest point of the centre itself is taken to be that
    pole.
    """

    _code = _CODE_SPHERE

    def __init__(self, center=(0.0, 0.0, 0.0), radius: float = 1.0, *, axis=(0.0, 0.0, 1.0)):
        self.center = _frozen(as_finite_array(center, "center", shape=(3,)))
        self.radius = check_positive(radius, "radius")
        self.axis = _frozen(_unit(axis, "axis"))
        self._secondary = _frozen(_perpendicular(self.axis))

    def __repr__(self) -> str:
        return f"Sphere(center={self.center.tolist()}, radius={self.radius:g})"

    def _closest_signed(self, x):
        d = x - self.center
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        ok = (r > 0)[:, None]
        u = np.where(ok, d / np.where(ok, r[:, None], 1.0), self.axis)
        return self.center + self.radius * u, r - self.radius, u

    def _axes(self):
        return self.axis, self._secondary

    def bounding_sphere(self):
        return self.center.copy(), self.radius

    def _numba_params(self):
        p = np.zeros(16)
        p[0:3] = self.center
        p[3] = self.radius
        return p


class Plane(Primitive):
    """Infinite plane through ``point`` (3,) [m] with unit ``normal`` (3,); signed distance
    ``n . (x - point)``. Unbounded (``bounded = False``).

    ``x_axis`` (3,) fixes the (constant) :meth:`frame_at` local x axis (projected into the
    plane); by default the world axis least aligned with the normal is projected.
    """

    _code = _CODE_PLANE
    bounded = False

    def __init__(self, point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), *, x_axis=None):
        self.point = _frozen(as_finite_array(point, "point", shape=(3,)))
        self.n = _frozen(_unit(normal, "normal"))
        if x_axis is None:
            xa = _perpendicular(self.n)
        else:
            xa = _unit(x_axis, "x_axis")
            xa = xa - (xa @ self.n) * self.n
            if np.linalg.norm(xa) < 1e-9:
                raise InputError("x_axis must not be parallel to the plane normal")
            xa = xa / np.linalg.norm(xa)
        self.x_axis = _frozen(xa)

    def __repr__(self) -> str:
        return f"Plane(point={self.point.tolist()}, normal={self.n.tolist()})"

    def _closest_signed(self, x):
        sd = (x - self.point) @ self.n
        cp = x - sd[:, None] * self.n
        nrm = np.broadcast_to(self.n, x.shape).copy()
        return cp, sd, nrm

    def _axes(self):
        return self.x_axis, None

    def bounding_sphere(self):
        raise GeometryError("a Plane is unbounded: it has no bounding sphere")

    def _numba_params(self):
        p = np.zeros(16)
        p[0:3] = self.point
        p[3:6] = self.n
        return p


class _SegmentBase(Primitive):
    """Shared geometry of Line and Capsule: the segment ``start -> end`` and a radius."""

    _radius = 0.0

    def _init_segment(self, start, end, *, allow_point: bool = False):
        self.start = _frozen(as_finite_array(start, "start", shape=(3,)))
        self.end = _frozen(as_finite_array(end, "end", shape=(3,)))
        v = self.end - self.start
        L = float(np.linalg.norm(v))
        if L < 1e-12 and not allow_point:
            raise InputError(f"start and end must differ (segment length {L:g} m); use a Sphere for a point")
        self.length = L if L >= 1e-12 else 0.0
        self.direction = _frozen(v / L if L >= 1e-12 else np.array([0.0, 0.0, 1.0]))
        self._secondary = _frozen(_perpendicular(self.direction))

    def _closest_signed(self, x):
        t = np.clip((x - self.start) @ self.direction, 0.0, self.length)
        s = self.start + t[:, None] * self.direction
        d = x - s
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        ok = (r > 0)[:, None]
        u = np.where(ok, d / np.where(ok, r[:, None], 1.0), self._secondary)
        return s + self._radius * u, r - self._radius, u

    def _axes(self):
        return self.direction, self._secondary

    def bounding_sphere(self):
        c = 0.5 * (self.start + self.end)
        return c, 0.5 * self.length + self._radius

    def _numba_params(self):
        p = np.zeros(16)
        p[0:3] = self.start
        p[3:6] = self.direction
        p[6] = self.length
        p[7] = self._radius
        return p


class Line(_SegmentBase):
    """Line segment from ``start`` (3,) to ``end`` (3,) [m]. Its signed distance is the plain
    distance to the segment (a curve has no inside).

    :meth:`normal` is the radial unit vector from the segment to the query; :meth:`frame_at`
    has x = the segment direction, z = that radial vector. A query on the segment gets the
    fixed perpendicular of the direction as its normal.

    As a Dirichlet boundary of Walk on Spheres a segment has zero capacity in 3-D (Brownian
    motion never hits it exactly): the solver then effectively solves on the thin tube of
    radius ``epsilon`` around it, and the result depends (logarithmically) on ``epsilon``.
    Prefer a :class:`Capsule` with the physical radius.
    """

    _code = _CODE_LINE

    def __init__(self, start, end):
        self._init_segment(start, end)

    def __repr__(self) -> str:
        return f"Line(start={self.start.tolist()}, end={self.end.tolist()})"

    def _axes(self):
        return self.direction, None


class Capsule(_SegmentBase):
    """Capsule: all points within ``radius`` [m] of the segment ``start -> end``; signed
    distance ``|x - segment(x)| - radius``. :meth:`frame_at` has x along the segment on the
    cylinder, along meridians towards +direction on the caps.

    The one capsule of heatfields: also the link geometry of :mod:`heatfields.robots` (in link
    coordinates, where ``p0`` / ``p1`` name ``start`` / ``end``). ``radius = 0`` is a bare
    segment (zero volume; its "area" is its length); ``start == end`` with ``radius > 0`` is a
    ball. A point (``start == end`` and ``radius = 0``) raises :class:`GeometryError`.
    """

    _code = _CODE_CAPSULE

    def __init__(self, start, end, radius: float):
        self._init_segment(start, end, allow_point=True)
        self._radius = check_nonnegative(radius, "radius")
        if self._radius == 0 and self.length == 0:
            raise GeometryError("a capsule with radius 0 needs start != end (a point has no surface)")

    @property
    def radius(self) -> float:
        return self._radius

    @property
    def p0(self) -> np.ndarray:
        """Alias of :attr:`start` (link-frame name used by :mod:`heatfields.robots`)."""
        return self.start

    @property
    def p1(self) -> np.ndarray:
        """Alias of :attr:`end`."""
        return self.end

    @property
    def axis(self) -> np.ndarray:
        """Unit segment direction (``+z`` for a ball)."""
        return self.direction

    @property
    def area(self) -> float:
        """Surface area [m^2] ``2 pi r L + 4 pi r^2`` (the length [m] for a bare segment)."""
        if self._radius == 0:
            return self.length
        return 2 * np.pi * self._radius * self.length + 4 * np.pi * self._radius**2

    @property
    def volume(self) -> float:
        """Volume [m^3] ``pi r^2 L + 4/3 pi r^3`` (0 for a segment)."""
        return np.pi * self._radius**2 * self.length + 4.0 / 3.0 * np.pi * self._radius**3

    @property
    def centroid(self) -> np.ndarray:
        return 0.5 * (self.start + self.end)

    def sample_surface(self, n: int, rng=None) -> np.ndarray:
        """``(n, 3)`` points uniform (by area) on the surface (on the segment if ``radius = 0``)."""
        rng = as_rng(rng)
        n = check_int(n, "n", minimum=0)
        if self._radius == 0:
            t = rng.random(n)
            return self.start + t[:, None] * (self.end - self.start)
        r, L = self._radius, self.length
        e3 = self.direction
        tmp = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(e3, tmp)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(e3, e1)
        p_cyl = 2 * np.pi * r * L / self.area
        on_cyl = rng.random(n) < p_cyl
        out = np.empty((n, 3))
        m = int(on_cyl.sum())
        phi = rng.random(m) * 2 * np.pi
        t = rng.random(m) * L
        out[on_cyl] = self.start + t[:, None] * e3 + r * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
        k = n - m
        u = rng.standard_normal((k, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        up = (u @ e3) >= 0  # the two hemispherical caps together form one sphere's area
        out[~on_cyl] = np.where(up[:, None], self.end + r * u, self.start + r * u)
        return out

    def __repr__(self) -> str:
        return f"Capsule(start={self.start.tolist()}, end={self.end.tolist()}, radius={self._radius:g})"


class Box(Primitive):
    """Oriented box: centre (3,) [m], ``half_extents`` (3,) [m] along its local axes, and
    ``rotation`` ``R_world_box`` (3, 3) whose columns are the box axes in world coordinates
    (default identity). Exact signed distance (negative inside).

    :meth:`normal` is the face normal for points inside or on a face (the nearest face; ties on
    edges go to the lower axis index) and ``(x - closest) / |x - closest|`` outside (continuous
    around edges and corners). :meth:`frame_at`: on the four side faces local x = the box's
    local z axis; on the top and bottom faces (normal = +-local z) local x = the box's local x.
    """

    _code = _CODE_BOX

    def __init__(self, center=(0.0, 0.0, 0.0), half_extents=(0.5, 0.5, 0.5), *, rotation=None):
        self.center = _frozen(as_finite_array(center, "center", shape=(3,)))
        he = as_finite_array(half_extents, "half_extents", shape=(3,))
        if np.any(he <= 0):
            raise InputError(f"half_extents must be > 0 [m], got {he.tolist()}")
        self.half_extents = _frozen(he)
        if rotation is None:
            R = np.eye(3)
        else:
            R = as_finite_array(rotation, "rotation", shape=(3, 3))
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
                raise InputError("rotation must be a proper rotation matrix R_world_box (orthonormal, det = +1)")
        self.rotation = _frozen(R)

    def __repr__(self) -> str:
        return f"Box(center={self.center.tolist()}, half_extents={self.half_extents.tolist()})"

    def _closest_signed(self, x):
        R = self.rotation
        loc = (x - self.center) @ R  # local coordinates (Q, 3)
        he = self.half_extents
        q = np.abs(loc) - he
        outside = np.any(q > 0, axis=1)
        # outside: clamp; distance = |max(q, 0)|
        cl = np.clip(loc, -he, he)
        # inside / on the surface: push the coordinate of the nearest face to that face
        face = np.argmax(q, axis=1)
        rows = np.arange(x.shape[0])
        sgn = np.where(loc[rows, face] < 0, -1.0, 1.0)
        inl = loc.copy()
        inl[rows, face] = sgn * he[face]
        cp_loc = np.where(outside[:, None], cl, inl)
        d_out = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        d_in = q[rows, face]  # <= 0
        sd = np.where(outside, d_out, d_in)
        n_face = np.zeros_like(loc)
        n_face[rows, face] = sgn
        diff = loc - cl
        nd = np.linalg.norm(diff, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            n_out = diff / nd[:, None]
        n_loc = np.where((outside & (nd > 0))[:, None], n_out, n_face)
        cp = self.center + cp_loc @ R.T
        return cp, sd, n_loc @ R.T

    def _axes(self):
        return self.rotation[:, 2].copy(), self.rotation[:, 0].copy()

    def bounding_sphere(self):
        return self.center.copy(), float(np.linalg.norm(self.half_extents))

    def _numba_params(self):
        p = np.zeros(16)
        p[0:3] = self.center
        p[3:12] = self.rotation.ravel()  # row-major R_world_box
        p[12:15] = self.half_extents
        return p
