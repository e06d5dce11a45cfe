"""ShapeCloud: a point cloud that also carries a target, named landmarks and its generating parameters."""

from __future__ import annotations

import numpy as np

from ..._validation import as_finite_array, as_points
from ...errors import InputError
from ..pointcloud import PointCloud

__all__ = ["ShapeCloud"]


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
