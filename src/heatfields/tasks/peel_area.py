"""Kinematic peeling benchmark of App. B.2.1 / Fig. B.4: peeled and over-peeled area of ``n``
peels of a tool of width ``w`` on an elongated object.

Two ways to lay out the peels:

* :func:`field_peel_paths` (ours): ``n`` streamlines of the local x-axis of a diffused
  orientation field, started at ``n`` equally spaced angles on a level loop of the field's
  progress near the start keypoint and run to the goal side. They follow the object however
  it bends.
* :func:`axis_symmetric_peel_paths` (the baseline of [28, 22] as the thesis describes it): the
  rotation axis is the line through the two end points; ``n`` half-planes bounded by that
  axis, rotated by ``2 pi / n``, are intersected with the surface, keeping only the
  intersection on the half-plane's side ("one side of the axis"). All intersection points
  count as peeled, even those a robot could not reach (the thesis' generous choice).

:func:`peel_coverage` then marks a surface sample as peeled by a peel when it lies within
``w / 2`` of the peel's path (Euclidean distance), and reports the area peeled at least once
and the area peeled more than once (over-peeled), as fractions of the measured region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import as_finite_array, as_points, check_int, check_positive
from ..errors import GeometryError, InputError
from ..spatial import KDTree

__all__ = ["PeelCoverage", "axis_symmetric_peel_paths", "field_peel_paths", "peel_coverage"]


def _perpendicular_basis(axis: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit ``d0`` = ``reference`` projected normal to ``axis``, ``d1 = axis x d0``."""
    a = axis / np.linalg.norm(axis)
    d0 = reference - np.dot(reference, a) * a
    if float(np.linalg.norm(d0)) < 1e-9 * max(float(np.linalg.norm(reference)), 1e-300):
        raise InputError("the reference direction is parallel to the axis: it cannot fix the angle zero")
    d0 /= np.linalg.norm(d0)
    return d0, np.cross(a, d0)


def axis_symmetric_peel_paths(points, tip0, tip1, n_peels: int, *, theta0: float = 0.0,
                              reference=(1.0, 0.0, 0.0), slab: float | None = None) -> list[np.ndarray]:
    """Plane-intersection peels about the axis through ``tip0`` and ``tip1``.

    Args:
        points: ``(N, 3)`` dense surface samples [m] (the intersection curve is read from them).
        tip0, tip1: ``(3,)`` end points defining the rotation axis [m].
        n_peels: number of half-planes, at angles ``theta0 + 2 pi i / n_peels`` measured from
            ``reference`` projected normal to the axis.
        slab: half-thickness [m] of the slab around each half-plane whose samples are projected
            onto it (default: the mean sample spacing).

    Returns:
        ``n_peels`` arrays ``(m_i, 3)`` of points on the intersection of each half-plane with
        the surface (possibly several disjoint arcs, possibly empty).
    """
    P = as_points(points, "points")
    a0 = as_finite_array(tip0, "tip0", shape=(3,))
    a1 = as_finite_array(tip1, "tip1", shape=(3,))
    n = check_int(n_peels, "n_peels", minimum=1)
    axis = a1 - a0
    if np.linalg.norm(axis) <= 0:
        raise InputError("tip0 and tip1 coincide: no rotation axis")
    d0, d1 = _perpendicular_basis(axis, as_finite_array(reference, "reference", shape=(3,)))
    if slab is None:
        d, _ = KDTree(P).query(P, k=2)
        slab = 0.5 * float(np.mean(d[:, 1]))
    s = check_positive(slab, "slab")
    R = P - a0
    out = []
    for i in range(n):
        th = theta0 + 2.0 * np.pi * i / n
        radial = np.cos(th) * d0 + np.sin(th) * d1  # in the half-plane, away from the axis
        normal = -np.sin(th) * d0 + np.cos(th) * d1
        off = R @ normal
        sel = (np.abs(off) <= s) & (R @ radial > 0.0)
        out.append(P[sel] - off[sel, None] * normal[None, :])
    return out


def field_peel_paths(field, n_peels: int, *, theta0: float = 0.0, reference=(1.0, 0.0, 0.0), start: float = 0.15,
                     end: float = 0.9, step: float | None = None) -> list[np.ndarray]:
    """Peels along x-axis streamlines of an orientation field (ours).

    The start loop is the set of surface points whose progress is within one spacing of
    ``start``; its centroid and the mean x-axis there give a local axis, and the ``n_peels``
    streamlines start at angles ``theta0 + 2 pi i / n_peels`` (from ``reference`` projected
    normal to that axis) on the loop and run until the progress reaches ``end``
    (:func:`~heatfields.fields.streamline.surface_streamline`).

    Returns:
        ``n_peels`` polylines ``(T_i, 3)`` [m].
    """
    from ..fields.streamline import surface_streamline

    n = check_int(n_peels, "n_peels", minimum=1)
    if not 0.0 <= start < end <= 1.0:
        raise InputError(f"need 0 <= start < end <= 1, got start={start}, end={end}")
    prog = field.progress
    P = field.cloud.points
    geo = float(np.max(np.linalg.norm(P - P.mean(axis=0), axis=1))) * 2.0
    band = np.abs(prog - start) <= max(field.cloud.h / geo, 1e-3)
    if band.sum() < 6:
        raise GeometryError(f"only {int(band.sum())} surface points lie on the start loop (progress {start}); "
                            "use a denser cloud or another start value")
    c = P[band].mean(axis=0)
    axis = field.surface_frames[band, :, 0].mean(axis=0)
    if np.linalg.norm(axis) < 1e-6:
        raise GeometryError("the x-axes on the start loop cancel: the loop does not go around the object")
    d0, d1 = _perpendicular_basis(axis, as_finite_array(reference, "reference", shape=(3,)))
    radius = float(np.mean(np.linalg.norm(P[band] - c, axis=1)))
    st = field.cloud.h if step is None else check_positive(step, "step")
    n_max = int(10 * np.ptp(P, axis=0).max() / st) + 10
    paths = []
    for i in range(n):
        th = theta0 + 2.0 * np.pi * i / n
        x0 = c + radius * (np.cos(th) * d0 + np.sin(th) * d1)
        T = surface_streamline(field, x0, step=st, n_steps=n_max, end=end)
        if T.shape[0] > n_max:  # surface_streamline stops early only once the progress reaches `end`
            raise GeometryError(f"peel {i} stalled before progress {end} (after {n_max} steps of {st:g} m)")
        paths.append(T)
    return paths


@dataclass(frozen=True)
class PeelCoverage:
    """Peeled and over-peeled area of a set of peels.

    Attributes:
        peeled: fraction of the measured area covered by at least one peel.
        overpeeled: fraction covered by two or more peels.
        counts: ``(S,)`` number of peels covering each measured sample.
    """

    peeled: float
    overpeeled: float
    counts: np.ndarray


def _densify(T: np.ndarray, spacing: float) -> np.ndarray:
    """Insert points along each segment of a polyline so that gaps are at most ``spacing``."""
    if T.shape[0] < 2:
        return T
    seg = np.diff(T, axis=0)
    k = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / spacing).astype(int))
    parts = [T[i] + np.outer(np.arange(k[i]) / k[i], seg[i]) for i in range(seg.shape[0])]
    return np.concatenate(parts + [T[-1:]])


def peel_coverage(paths, samples, width: float, *, weights=None, region=None, polyline: bool = True) -> PeelCoverage:
    """Peeled / over-peeled area fractions.

    Args:
        paths: list of ``(m_i, 3)`` point sets or polylines, one per peel [m].
        samples: ``(S, 3)`` area-uniform surface samples [m] on which the area is measured.
        width: tool width ``w`` [m]; a sample is peeled by a peel within ``w / 2`` of its path.
        weights: optional ``(S,)`` areas of the samples (default equal).
        region: optional ``(S,)`` bool mask of the measured region (default all).
        polyline: densify each path along its segments (ordered polylines); set False for
            unordered point sets such as plane intersections.
    """
    X = as_points(samples, "samples")
    w = check_positive(width, "width")
    S = X.shape[0]
    wt = np.ones(S) if weights is None else as_finite_array(weights, "weights", shape=(S,))
    mask = np.ones(S, dtype=bool) if region is None else np.asarray(region, dtype=bool)
    if mask.shape != (S,) or not mask.any():
        raise InputError(f"region must be a non-empty ({S},) bool mask")
    counts = np.zeros(S, dtype=np.int64)
    for T in paths:
        T = np.asarray(T, dtype=np.float64).reshape(-1, 3)
        if T.shape[0] == 0:
            continue
        if polyline:
            T = _densify(T, 0.05 * w)
        d, _ = KDTree(T).query(X, k=1)
        counts += (np.asarray(d) <= 0.5 * w).astype(np.int64)
    tot = float(wt[mask].sum())
    return PeelCoverage(float(wt[mask & (counts >= 1)].sum() / tot), float(wt[mask & (counts >= 2)].sum() / tot),
                        counts)
