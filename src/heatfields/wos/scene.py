"""A :class:`Scene`: boundaries that answer closest-point queries, each carrying Dirichlet data.

Boundaries (thesis Sec. 6.2.3, "combining the closest point queries for each surface"):

* a :class:`~heatfields.geometry.pointcloud.PointCloud` (k-d tree; the step radius accounts
  for the sampling, see :func:`estimate_covering_radius`);
* a primitive of :mod:`heatfields.geometry.primitives` (analytic distance);
* anything else with ``closest_point(x) -> (points (M, 3), dist (M,), ...)`` -- a
  :class:`heatfields.geometry.mesh.Mesh` (exact closest point and face index) or any other
  object (duck-typed).

Dirichlet data per boundary (``Scene.add(shape, data)``):

* per-sample array for a point cloud, per-vertex array for a mesh (anything with ``vertices``
  and ``faces`` whose ``closest_point`` returns the face index: values are interpolated
  barycentrically; anything with ``points``: the nearest point's value);
* a callable ``f(points (M, 3)) -> (M, ...)`` of the closest boundary points;
* the string ``"normals"`` (outward unit normals: a cloud's ``normals``, a mesh's
  ``vertex_normals``, a primitive's analytic :meth:`normal`) or ``"frames"`` (a cloud's
  ``frames``, a primitive's analytic :meth:`frame_at`; evaluated at the walker's final
  position, so a Line or a Box edge gets the normal towards the walker);
* for primitives also a constant (a number, a ``(d,)`` vector, a ``(3, 3)`` rotation).

The value kinds are ``"scalar"`` (per point ``()``), ``"vector"`` (``(d,)``) and
``"rotation"`` (``(3, 3)`` rotation matrices, or ``(4,)`` unit quaternions in scipy's
(x, y, z, w) order when ``kind="rotation"`` is given: a trailing 4 is otherwise ambiguous).
All boundaries of a scene carry the same kind and shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import as_finite_array, check_positive, raise_first
from ..errors import GeometryError, InputError
from ..geometry.pointcloud import PointCloud
from ..geometry.primitives import Primitive

__all__ = ["Scene", "Boundary"]

_KINDS = ("scalar", "vector", "rotation")


def _as_value_array(arr: np.ndarray, kind: str | None, where: str, per_point: bool) -> tuple[str, tuple, np.ndarray]:
    """Infer ``(kind, value_shape, values)`` from an array; ``per_point`` means axis 0 indexes
    the boundary points. Rotations are converted to unit quaternions ``(..., 4)``."""
    vshape = arr.shape[1:] if per_point else arr.shape
    if kind is None:
        if vshape == ():
            kind = "scalar"
        elif vshape == (3, 3):
            kind = "rotation"
        elif len(vshape) == 1 and vshape[0] != 4:
            kind = "vector"
        elif len(vshape) == 1:
            raise InputError(
                f"{where}: data with a trailing size of 4 is ambiguous; pass kind='rotation' for unit quaternions "
                "(x, y, z, w) or kind='vector' for 4-vectors"
            )
        else:
            raise InputError(f"{where}: cannot interpret data of value shape {vshape}; expected (), (d,) or (3, 3)")
    if kind == "scalar" and vshape != ():
        raise InputError(f"{where}: kind='scalar' needs one number per point, got value shape {vshape}")
    if kind == "vector" and len(vshape) != 1:
        raise InputError(f"{where}: kind='vector' needs (d,) per point, got value shape {vshape}")
    if kind == "rotation":
        if vshape not in ((3, 3), (4,)):
            raise InputError(f"{where}: kind='rotation' needs (3, 3) matrices or (4,) quaternions, got {vshape}")
        arr = _to_quaternions(arr, where)
        vshape = (4,)
    return kind, tuple(vshape), arr


def _to_quaternions(arr: np.ndarray, where: str) -> np.ndarray:
    from ..lie.quaternion import quat_from_matrix

    if arr.shape[-2:] == (3, 3):
        try:
            return quat_from_matrix(arr)
        except Exception as exc:  # lie raises InputError for non-rotations
            raise InputError(f"{where}: rotation data are not proper rotation matrices ({exc})") from None
    n = np.linalg.norm(arr, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise InputError(f"{where}: quaternion data contain a zero quaternion")
    return arr / n


@dataclass(eq=False)
class Boundary:
    """One boundary of a :class:`Scene` (built by :meth:`Scene.add`).

    Attributes:
        shape: the geometry (PointCloud, Primitive, Mesh, or any object with closest_point).
        kind: "cloud", "primitive" or "generic".
        data: a ``(N, ...)`` array (values per sample / vertex / point, rotations as
            quaternions), a callable, a string ("normals" / "frames") or a constant array.
        data_mode: "array", "callable", "normals", "frames" or "constant".
        value_kind, value_shape: "scalar" / "vector" / "rotation" and the per-point shape
            (rotations: ``(4,)`` quaternions).
        epsilon: shell width [m] for this boundary, or None (the solver's default).
        covering_radius: "auto" or a radius [m] (point clouds only).
        solid: refuse queries strictly inside (signed distance < 0; primitives only).
        name: label for messages.
        fit_epsilon: shell width [m] on the local surface fits (point clouds), or None (the
            solver's default, see :class:`~heatfields.wos.WalkOnSpheres`).
    """

    shape: Any
    kind: str
    data: Any
    data_mode: str
    value_kind: str
    value_shape: tuple
    epsilon: float | None = None
    covering_radius: Any = "auto"
    solid: bool = False
    name: str = ""
    extra: dict = field(default_factory=dict)
    fit_epsilon: float | None = None

    def bounding_points(self) -> np.ndarray | None:
        """Points ``(K, 3)`` whose bounding box contains the geometry (they set the default centre
        of the scene's ball), or None if unbounded."""
        if self.kind == "cloud":
            return self.shape.points
        if self.kind == "primitive":
            if not self.shape.bounded:
                return None
            c, r = self.shape.bounding_sphere()
            # the corners of the bounding sphere's cube
            return c + r * np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        pts = self.extra.get("points")
        return pts

    def bounding_radius_about(self, c: np.ndarray) -> float:
        """Radius about ``c`` of a ball that contains the geometry [m] (inf if unbounded)."""
        if self.kind == "primitive":
            if not self.shape.bounded:
                return np.inf
            pc, pr = self.shape.bounding_sphere()
            return float(np.linalg.norm(pc - c) + pr)
        pts = self.bounding_points()
        if pts is None:
            return np.inf
        return float(np.sqrt(np.max(np.sum((pts - c) ** 2, axis=1))))


class Scene:
    """A set of Dirichlet boundaries for :class:`~heatfields.wos.WalkOnSpheres`.

    Example::

        scene = Scene().add(cloud, u_on_cloud).add(Plane((0, 0, -0.1)), lambda y: 0 * y[:, 0])

    See the module docstring for the accepted shapes and data.
    """

    def __init__(self):
        self.boundaries: list[Boundary] = []

    def __len__(self) -> int:
        return len(self.boundaries)

    def __repr__(self) -> str:
        kinds = ", ".join(f"{b.name}" for b in self.boundaries)
        vk = self.value_kind or "-"
        return f"Scene({len(self)} boundaries [{kinds}], data={vk}{self.value_shape or ''})"

    @property
    def value_kind(self) -> str | None:
        return self.boundaries[0].value_kind if self.boundaries else None

    @property
    def value_shape(self) -> tuple | None:
        return self.boundaries[0].value_shape if self.boundaries else None

    def add(
        self,
        shape,
        data,
        *,
        kind: str | None = None,
        epsilon: float | None = None,
        covering_radius: Any = "auto",
        solid: bool = False,
        name: str | None = None,
        fit_epsilon: float | None = None,
    ) -> Scene:
        """Add a boundary with Dirichlet ``data``; returns ``self`` (chainable).

        Args:
            shape: PointCloud, primitive, Mesh or any object with ``closest_point``.
            data: see the module docstring.
            kind: "scalar", "vector" or "rotation" (inferred when None; required for
                ``(N, 4)`` quaternions).
            epsilon: shell width [m] for this boundary; default: the solver's ``epsilon``,
                or 2 h for a point cloud and 1e-3 x the scene radius otherwise.
            covering_radius: point clouds only: "auto" (:func:`estimate_covering_radius`) or a
                radius [m] by which the underlying surface may be closer than the nearest
                sample.
            solid: primitives only: the inside is not part of the domain, and queries strictly
                inside raise :class:`~heatfields.errors.GeometryError`.
            name: label (default: the class name and index).
            fit_epsilon: point clouds only: shell width [m] on the local surface fits
                (:mod:`heatfields.wos.surface_fit`; default: the solver's).
        """
        idx = len(self.boundaries)
        label = name or f"{type(shape).__name__}#{idx}"
        if kind is not None and kind not in _KINDS:
            raise InputError(f"kind must be one of {_KINDS} or None, got {kind!r}")
        if epsilon is not None:
            epsilon = check_positive(epsilon, f"epsilon of boundary {label}")
        if fit_epsilon is not None:
            fit_epsilon = check_positive(fit_epsilon, f"fit_epsilon of boundary {label}")
        extra: dict = {}
        if isinstance(shape, PointCloud):
            bkind = "cloud"
            n_pts = shape.n_points
        elif isinstance(shape, Primitive):
            bkind = "primitive"
            n_pts = None
        elif callable(getattr(shape, "closest_point", None)):
            bkind = "generic"
            verts = getattr(shape, "vertices", None)
            faces = getattr(shape, "faces", None)
            pts = getattr(shape, "points", None)
            if verts is not None:
                extra["points"] = np.asarray(verts, dtype=np.float64)
                if faces is not None:
                    extra["faces"] = np.asarray(faces, dtype=np.int64)
            elif pts is not None:
                extra["points"] = np.asarray(pts, dtype=np.float64)
            n_pts = None if "points" not in extra else extra["points"].shape[0]
        else:
            raise InputError(
                f"boundary {label}: {type(shape).__name__} has no closest_point(x) method; give a PointCloud, "
                "a primitive (Plane, Sphere, Line, Capsule, Box), a Mesh or any object with closest_point"
            )
        if solid and bkind != "primitive":
            raise InputError(f"boundary {label}: solid=True is only defined for primitives (they have an inside)")
        if covering_radius != "auto" and bkind != "cloud":
            raise InputError(f"boundary {label}: covering_radius applies to point clouds only")
        if bkind == "cloud" and covering_radius != "auto":
            covering_radius = float(as_finite_array(covering_radius, "covering_radius", shape=()))
            if covering_radius < 0:
                raise InputError(f"covering_radius must be >= 0 [m], got {covering_radius}")

        # ------------------------------------------------------------------ data
        where = f"boundary {label}"
        if isinstance(data, str):
            if data not in ("normals", "frames"):
                raise InputError(f"{where}: data string must be 'normals' or 'frames', got {data!r}")
            if bkind == "cloud":
                arr = np.asarray(shape.normals if data == "normals" else shape.frames)
                vkind, vshape, arr = _as_value_array(arr, "vector" if data == "normals" else "rotation", where, True)
                mode, payload = "array", arr
            elif bkind == "primitive":
                mode, payload = data, None
                vkind, vshape = ("vector", (3,)) if data == "normals" else ("rotation", (4,))
            else:
                attr = "vertex_normals" if data == "normals" else "vertex_frames"
                arr_attr = getattr(shape, attr, None)
                if arr_attr is None or "faces" not in extra:
                    raise InputError(f"{where}: data={data!r} needs a mesh with {attr}; pass an array or callable")
                vkind, vshape, arr = _as_value_array(np.asarray(arr_attr, dtype=np.float64),
                                                     "vector" if data == "normals" else "rotation", where, True)
                mode, payload = "array", arr
            if kind is not None and kind != vkind:
                raise InputError(f"{where}: data={data!r} is {vkind} data, but kind={kind!r} was given")
        elif callable(data):
            probe = self._probe_point(shape, bkind, extra)
            try:
                val = np.asarray(data(probe), dtype=np.float64)
            except Exception as exc:
                raise InputError(
                    f"{where}: the data callable failed on a (1, 3) array of boundary points: {exc}"
                ) from exc
            if val.ndim == 0 or val.shape[0] != 1:
                raise InputError(
                    f"{where}: the data callable must map points (M, 3) to values (M, ...); for one point it returned "
                    f"shape {val.shape}"
                )
            vkind, vshape, _ = _as_value_array(val, kind, where, True)
            mode, payload = "callable", data
        else:
            arr = as_finite_array(data, f"{where} data")
            if bkind == "primitive":
                vkind, vshape, arr = _as_value_array(arr, kind, where, False)
                mode, payload = "constant", arr
            else:
                if n_pts is None:
                    raise InputError(
                        f"{where}: per-point data needs the boundary's points; {type(shape).__name__} has no "
                        "vertices or points attribute -- pass a callable of the boundary points instead"
                    )
                if arr.ndim == 0 or arr.shape[0] != n_pts:
                    raise InputError(
                        f"{where}: data must have one value per point, shape ({n_pts}, ...), got {arr.shape}"
                    )
                vkind, vshape, arr = _as_value_array(arr, kind, where, True)
                mode, payload = "array", np.ascontiguousarray(arr)
        if self.boundaries:
            k0, s0 = self.value_kind, self.value_shape
            if (vkind, vshape) != (k0, s0):
                raise InputError(
                    f"{where}: carries {vkind} data of shape {vshape}, but the scene's boundaries carry {k0} data of "
                    f"shape {s0}; every boundary of a scene needs the same kind"
                )
        self.boundaries.append(
            Boundary(shape=shape, kind=bkind, data=payload, data_mode=mode, value_kind=vkind, value_shape=vshape,
                     epsilon=epsilon, covering_radius=covering_radius, solid=bool(solid), name=label, extra=extra,
                     fit_epsilon=fit_epsilon)
        )
        return self

    @staticmethod
    def _probe_point(shape, bkind: str, extra: dict) -> np.ndarray:
        if bkind == "cloud":
            return np.asarray(shape.points[:1], dtype=np.float64)
        if bkind == "primitive":
            if shape.bounded:
                c, r = shape.bounding_sphere()
                return shape.closest_point(c + np.array([r, 0.31 * r, 0.17 * r]))[0]
            return shape.closest_point(np.ones((1, 3)))[0]
        if "points" in extra:
            return extra["points"][:1].copy()
        out = shape.closest_point(np.zeros((1, 3)))
        return np.asarray(out[0], dtype=np.float64).reshape(1, 3)

    def check_queries(self, x: np.ndarray) -> None:
        """Raise :class:`GeometryError` for queries strictly inside a solid primitive."""
        for b in self.boundaries:
            if b.solid:
                raise_first(b.shape.signed_distance(x) < 0, lambda i, n, b=b: GeometryError(
                    f"{n} query point(s) lie inside the solid boundary {b.name} (e.g. index "
                    f"{i}, {x[i].tolist()}); the field is not defined there. Move the queries or add it with "
                    "solid=False to solve on both sides"
                ))

