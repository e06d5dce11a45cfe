"""Tactile phantoms: stiffness maps with the inclusions of the two silicone phantoms (Sec. 4.4.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..._validation import as_points, check_positive
from ...errors import InputError
from ..mesh import Mesh
from ..pointcloud import PointCloud
from .catalogue import _smoothstep5

__all__ = ["phantom_stiffness", "phantom_inclusions", "Inclusion"]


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
    for sa, sb in segs:
        a, b = np.array(sa), np.array(sb)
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
